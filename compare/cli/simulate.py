"""``slam-xcheck simulate OUT.npz ...``: draw a dataset with `native.simulate` and save it.

Flags map one to one onto `native.simulate.SimulationConfig` fields, with the same
defaults; ``--project NAME`` starts from one of the committed datasets' configs instead
(flags given explicitly still override it).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from native.schema.dataset import MODELS, save
from native.simulate import PROJECT_DATASETS, TRAJECTORIES, SimulationConfig, simulate

from . import EXIT_OK, UsageError

_DEFAULTS = SimulationConfig()

_FIELDS: dict[str, str] = {
    "model": "model",
    "trajectory": "trajectory",
    "poses": "n_poses",
    "landmarks": "n_landmarks",
    "area": "area",
    "step": "step_length",
    "turn_sigma": "turn_sigma",
    "radius": "sensor_radius",
    "min_range": "min_range",
    "max_obs_per_pose": "max_observations_per_pose",
    "sigma_odom": "sigma_odom",
    "sigma_landmark": "sigma_landmark",
    "seed": "seed",
    "name": "name",
}
"""Argument dest -> SimulationConfig field."""


def _flat(sigma: tuple[tuple[float, float], tuple[float, float]]) -> str:
    return " ".join(f"{v:g}" for row in sigma for v in row)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``slam-xcheck simulate`` (defaults are `SimulationConfig`'s)."""
    d = _DEFAULTS
    parser.add_argument("out", type=Path, metavar="OUT.npz", help="file to write")
    parser.add_argument(
        "--project",
        choices=sorted(PROJECT_DATASETS),
        help="start from the config of a committed dataset in data/ (other flags override)",
    )
    parser.add_argument("--model", choices=MODELS, help=f"measurement model (default {d.model})")
    parser.add_argument(
        "--trajectory", choices=TRAJECTORIES, help=f"trajectory shape (default {d.trajectory})"
    )
    parser.add_argument("--poses", type=int, metavar="N", help=f"poses (default {d.n_poses})")
    parser.add_argument(
        "--landmarks", type=int, metavar="L", help=f"landmarks (default {d.n_landmarks})"
    )
    parser.add_argument(
        "--area",
        type=float,
        nargs=2,
        metavar=("W", "H"),
        help=f"area width and height [m] (default {d.area[0]:g} {d.area[1]:g})",
    )
    parser.add_argument(
        "--step", type=float, metavar="M", help=f"step length [m] (default {d.step_length:g})"
    )
    parser.add_argument(
        "--turn-sigma",
        type=float,
        metavar="RAD",
        help=f"random-walk heading change per step, std [rad] (default {d.turn_sigma:g})",
    )
    parser.add_argument(
        "--radius",
        type=float,
        metavar="M",
        help=f"sensor radius [m] (default {d.sensor_radius:g})",
    )
    parser.add_argument(
        "--min-range",
        type=float,
        metavar="M",
        help=f"blind zone: nearer landmarks are not observed [m] (default {d.min_range:g})",
    )
    parser.add_argument(
        "--max-obs-per-pose",
        type=int,
        metavar="K",
        help="keep each pose's nearest K landmarks only (default: all in range)",
    )
    parser.add_argument(
        "--sigma-odom",
        type=float,
        nargs=4,
        metavar=("A", "B", "C", "D"),
        help=f"odometry covariance [[A, B], [C, D]] [m^2] (default {_flat(d.sigma_odom)})",
    )
    parser.add_argument(
        "--sigma-landmark",
        type=float,
        nargs=4,
        metavar=("A", "B", "C", "D"),
        help="landmark covariance [[A, B], [C, D]]; (bearing, range) for bearing_range "
        f"(default {_flat(d.sigma_landmark)}). Write negative entries in decimal notation "
        "(-0.00004): argparse reads -4e-05 as an option",
    )
    parser.add_argument("--seed", type=int, help=f"random seed (default {d.seed})")
    parser.add_argument("--name", help="dataset name (default: the file stem)")


def config_from_args(args: argparse.Namespace) -> SimulationConfig:
    """The `SimulationConfig` the flags describe; `UsageError` for invalid values."""
    base = PROJECT_DATASETS[args.project] if args.project else _DEFAULTS
    changes = {
        field: getattr(args, dest)
        for dest, field in _FIELDS.items()
        if getattr(args, dest) is not None
    }
    changes.setdefault("name", args.out.stem)
    try:
        return dataclasses.replace(base, **changes)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def run(args: argparse.Namespace) -> int:
    """Simulate, save, print the dataset's summary line."""
    config = config_from_args(args)
    if args.out.suffix != ".npz":
        raise UsageError(f"output {args.out} must end in .npz")
    if not args.out.parent.is_dir():
        raise UsageError(f"output folder {args.out.parent} does not exist")
    try:
        dataset = simulate(config)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    path = save(dataset, args.out)
    print(f"{dataset.summary()} -> {path}")
    return EXIT_OK
