"""The project's own simulated datasets (`PROJECT_DATASETS`, committed to ``data/``): writing
them (`regenerate`), checking that they regenerate bit for bit (`verify`, by how many ULP each
key differs: `ulp_difference`), and the command line ``python -m native.simulate``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from ..schema.dataset import save
from .simulation import SimulationConfig, simulate

PROJECT_DATASETS: Mapping[str, SimulationConfig] = {
    "sim_linear": SimulationConfig(
        name="sim_linear",
        model="linear",
        trajectory="random_walk",
        n_poses=300,
        n_landmarks=40,
        area=(6.0, 4.0),
        step_length=0.1,
        turn_sigma=0.25,
        sensor_radius=1.5,
        sigma_odom=((4e-4, 1.5e-4), (1.5e-4, 1e-4)),
        sigma_landmark=((0.01, -0.006), (-0.006, 0.02)),
        min_range=0.0,
        seed=3,
    ),
    "sim_linear_loop": SimulationConfig(
        name="sim_linear_loop",
        model="linear",
        trajectory="loop",
        n_poses=250,
        n_landmarks=50,
        area=(6.0, 4.0),
        step_length=0.1,
        sensor_radius=1.3,
        sigma_odom=((2.5e-4, -1e-4), (-1e-4, 1e-4)),
        sigma_landmark=((4e-3, 2.4e-3), (2.4e-3, 9e-3)),
        min_range=0.0,
        seed=1,
    ),
    "sim_bearing_range": SimulationConfig(
        name="sim_bearing_range",
        model="bearing_range",
        trajectory="random_walk",
        n_poses=150,
        n_landmarks=20,
        area=(10.0, 5.0),
        step_length=0.12,
        turn_sigma=0.25,
        sensor_radius=3.5,
        sigma_odom=((1e-4, -4e-5), (-4e-5, 4e-5)),
        sigma_landmark=((0.0025, 0.0012), (0.0012, 0.0064)),
        min_range=0.0,
        seed=3,
    ),
}
"""The datasets committed to ``data/`` (file ``data/<name>.npz``), by name. See
``data/README.md`` for why each covariance is what it is."""


def regenerate(directory: str | Path, names: Sequence[str] | None = None) -> list[Path]:
    """Write `PROJECT_DATASETS` (all, or ``names``) to ``directory/<name>.npz``.

    Returns
    -------
    list of Path
        The files written.
    """
    chosen = _chosen(names)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    return [save(simulate(PROJECT_DATASETS[n]), directory / f"{n}.npz") for n in chosen]


def _chosen(names: Sequence[str] | None) -> list[str]:
    chosen = list(PROJECT_DATASETS) if names is None else list(names)
    unknown = [n for n in chosen if n not in PROJECT_DATASETS]
    if unknown:
        raise ValueError(
            f"unknown project dataset(s) {', '.join(unknown)}; known: {', '.join(PROJECT_DATASETS)}"
        )
    return chosen


REGENERATION_MAX_ULP = 4
"""Largest difference, in units in the last place, between a float of a committed dataset
and the same float regenerated on another machine (measured: 1 ULP between AVX-512 and
AVX2 builds of numpy's ``arctan2``; 4 leaves room for a chain of such functions)."""


def ulp_difference(actual: np.ndarray, expected: np.ndarray) -> int:
    """Largest distance between matching floats, in units in the last place of ``expected``.

    Parameters
    ----------
    actual, expected : ndarray of float64, the same shape

    Returns
    -------
    int
        0 for bit-identical arrays; a huge number when a sign or a non-finite value differs.
    """
    x = np.ascontiguousarray(actual, dtype=np.float64)
    y = np.ascontiguousarray(expected, dtype=np.float64)
    if x.shape != y.shape:
        raise ValueError(f"shapes differ: {x.shape} and {y.shape}")
    if not np.array_equal(np.isfinite(x), np.isfinite(y)) or np.any(
        (np.signbit(x) != np.signbit(y)) & (x != y)
    ):
        return 2**63 - 1
    # Same sign: the magnitudes' bit patterns are ordered like the floats themselves.
    a = np.abs(x).view(np.int64)
    b = np.abs(y).view(np.int64)
    finite = np.isfinite(x)
    return int(np.max(np.abs(a[finite] - b[finite]), initial=0))


def dataset_differences(
    actual: Mapping[str, np.ndarray], expected: Mapping[str, np.ndarray]
) -> dict[str, str]:
    """Per key, how ``actual`` differs from ``expected`` (empty: bit-identical).

    Values are one-line descriptions: ``"missing"``, ``"shape (3, 2) != (4, 2)"``,
    ``"3 ULP"`` (floats), ``"differs"`` (anything else).
    """
    out: dict[str, str] = {}
    for key in sorted(set(actual) | set(expected)):
        if key not in actual or key not in expected:
            out[key] = "missing" if key not in actual else "unexpected"
            continue
        a, b = np.asarray(actual[key]), np.asarray(expected[key])
        if a.shape != b.shape or a.dtype != b.dtype:
            out[key] = f"shape {a.shape} {a.dtype} != {b.shape} {b.dtype}"
        elif a.dtype.kind == "f":
            ulp = ulp_difference(a, b)
            if ulp:
                out[key] = f"{ulp} ULP"
        elif not np.array_equal(a, b):
            out[key] = "differs"
    return out


def verify(directory: str | Path, names: Sequence[str] | None = None) -> dict[str, dict[str, str]]:
    """Regenerate `PROJECT_DATASETS` (all, or ``names``) in memory and compare them bit for
    bit with ``directory/<name>.npz``: per dataset, `dataset_differences` (empty: identical)."""
    chosen = _chosen(names)
    out = {}
    for name in chosen:
        with np.load(Path(directory) / f"{name}.npz", allow_pickle=False) as npz:
            committed = {k: npz[k] for k in npz.files}
        out[name] = dataset_differences(simulate(PROJECT_DATASETS[name]).to_npz_dict(), committed)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m native.simulate (--regenerate DIR | --verify DIR) [NAME ...]``.

    ``--verify`` exits 0 when every file regenerates bit for bit, 1 otherwise (printing by
    how many ULP each key differs), 2 for a missing file or an unknown name.
    """
    parser = argparse.ArgumentParser(
        prog="python -m native.simulate",
        description="Regenerate the project's simulated datasets (data/), or check that "
        "they regenerate bit for bit on this machine (a maintenance check: across CPU kinds "
        f"floats may differ by up to {REGENERATION_MAX_ULP} ULP, see native.simulate).",
    )
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--regenerate", metavar="DIR", type=Path, help="write the files to DIR")
    mode.add_argument("--verify", metavar="DIR", type=Path, help="compare with DIR's files")
    parser.add_argument("names", nargs="*", help="datasets (default: all)")
    args = parser.parse_args(argv)
    try:
        if args.verify is not None:
            report = verify(args.verify, args.names or None)
        else:
            paths = regenerate(args.regenerate, args.names or None)
    except (ValueError, OSError) as exc:
        parser.error(" ".join(str(exc).split()))
    if args.verify is None:
        for path in paths:
            print(f"wrote {path}")
        return 0
    for name, differences in report.items():
        detail = ", ".join(f"{k}: {v}" for k, v in differences.items())
        print(f"{name}: {'bit-identical' if not differences else 'differs (' + detail + ')'}")
    return 0 if not any(report.values()) else 1
