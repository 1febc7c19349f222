"""The scaling study's configuration, its measured records and its report."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..machine import DEFAULT_BLAS_THREADS, MachineInfo
from .render import plot_report, render_text
from .targets import report_targets

SCHEMA = "slam-xcheck.scaling/1"
"""Version tag of the JSON document."""

DEFAULT_SIZES: tuple[int, ...] = (10_000, 30_000, 100_000, 300_000, 1_000_000)
"""Target measurement counts of the ladder: half-decades from 10⁴ to 10⁶."""

DEFAULT_NATIVE_METHODS: tuple[str, ...] = (
    "lu_colamd",
    "lu_mmd",
    "cholmod",
    "qr_colamd",
    "lu",
    "qr",
    "pinv",
)
"""Native methods on the ladder: the course's COLAMD LU, the symmetric orderings, QR, and
the ones that cannot scale (NATURAL, dense), which drop out with a reason."""

DEFAULT_GTSAM_ORDERINGS: tuple[str, ...] = ("colamd", "metis", "natural")
"""GTSAM orderings on the ladder (multifrontal Cholesky; ``direct`` for the linear model,
Gauss-Newton for bearing-range)."""

NATURAL_METHODS: frozenset[str] = frozenset({"native:lu", "native:qr", "gtsam:natural"})
"""Series that eliminate in the natural order (poses, then landmarks)."""

Progress = Callable[[str], None]
"""Receives one line of progress text."""


@dataclass(frozen=True)
class ScalingConfig:
    """The ladder: sizes, methods, budgets."""

    sizes: tuple[int, ...] = DEFAULT_SIZES
    """Target measurement counts (odometry + observations) per rung."""
    max_measurements: int | None = None
    """Drop rungs above this (``--max-measurements``)."""
    models: tuple[str, ...] = ("linear", "bearing_range")
    """Measurement models, each its own ladder."""
    native_methods: tuple[str, ...] = DEFAULT_NATIVE_METHODS
    """Native methods (`native.solve` names); unavailable ones are reported as skipped."""
    gtsam_orderings: tuple[str, ...] = DEFAULT_GTSAM_ORDERINGS
    """GTSAM orderings."""
    gtsam_linear_solver: str = "multifrontal_cholesky"
    """GTSAM linear solver (its default)."""
    observations_per_pose: int = 9
    """Nearest landmarks observed from each pose (`SimulationConfig.max_observations_per_pose`):
    about ten measurements per pose with the odometry."""
    landmarks_per_pose: float = 0.1
    """Landmarks per pose (the course's ``2d_linear`` has 0.1)."""
    landmark_density: float = 1.0
    """Landmarks per m²; with the 2 m sensor radius ~12 are in range of a pose, so the
    9-observation cap binds almost everywhere."""
    seed: int = 0
    """Simulation seed (the same for every rung)."""
    blas_threads: int | None = DEFAULT_BLAS_THREADS
    """BLAS/OpenMP thread limit in every child (see `compare.bench.machine`)."""
    time_budget_seconds: float = 300.0
    """Skip a method at a rung when its extrapolated end-to-end time exceeds this [s]."""
    timeout_seconds: float = 900.0
    """Kill a child after this long [s] (a backstop: extrapolation should skip first)."""
    memory_budget_bytes: int = 8 * 2**30
    """Skip a method when its extrapolated peak exceeds this [bytes]; children get an
    address-space limit of this plus `address_space_slack_bytes`. 8 GiB: a third of this
    24 GiB machine, which others share."""
    address_space_slack_bytes: int = 4 * 2**30
    """Virtual memory a child reserves beyond what it touches (thread stacks, malloc
    arenas, BLAS buffers, shared libraries)."""
    pinv_max_cols: int = 2_500
    """Largest N for dense ``pinv`` (N x N SVD: O(N³); 2d_linear's N = 2,200 takes ~5 s)."""
    natural_max_measurements: int = 30_000
    """Largest rung for NATURAL orderings: eliminating every pose before any landmark fills
    the factor toward n_poses x n_landmarks entries (linear model: measured 1.3M nnz, 2 s
    for SuperLU and 6 s for SPQR at 30k; t ∝ n^3)."""
    natural_max_measurements_bearing_range: int = 10_000
    """The same for bearing-range, where Gauss-Newton factorizes ~7 times: at 30k NATURAL
    took 56 s (SuperLU) and 71 s (GTSAM)."""
    min_range: float = 0.3
    """Bearing-range only: observations whose true range is below this [m] are dropped. A
    landmark a few cm from the robot has a bearing Jacobian ~1/range that makes Gauss-Newton
    overshoot near the optimum (measured on a 30k rung of an earlier simulator version: GN's
    7th step raised the cost by 0.3%), which turns a scaling study into a study of one bad
    observation; ~4% of the observations go."""
    min_sample_seconds: float = 1.0
    """A child repeats its pipeline until this much time has passed..."""
    max_repeats: int = 5
    """...or this many runs; medians are reported."""

    def ladder(self) -> tuple[int, ...]:
        """The rungs to run, ascending."""
        sizes = sorted(set(int(s) for s in self.sizes))
        if self.max_measurements is not None:
            sizes = [s for s in sizes if s <= self.max_measurements]
        return tuple(sizes)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def simulation_config(model: str, target: int, config: ScalingConfig) -> Any:
    """The `native.simulate.SimulationConfig` of one rung.

    ``n_poses = target / (1 + observations_per_pose)``; landmarks ``landmarks_per_pose``
    per pose; a 2:1 area holding them at ``landmark_density``.
    """
    from native.simulate import SimulationConfig

    n_poses = max(2, round(target / (1 + config.observations_per_pose)))
    n_landmarks = max(4, round(config.landmarks_per_pose * n_poses))
    height = math.sqrt(n_landmarks / config.landmark_density / 2.0)
    return SimulationConfig(
        model=model,  # type: ignore[arg-type]
        n_poses=n_poses,
        n_landmarks=n_landmarks,
        area=(2.0 * height, height),
        max_observations_per_pose=config.observations_per_pose,
        seed=config.seed,
        name=f"{model}_{target}",
    )


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Problem:
    """One simulated rung."""

    model: str
    """Measurement model."""
    target: int
    """Target measurement count of the rung."""
    n_poses: int
    """Robot positions."""
    n_landmarks: int
    """Landmarks."""
    n_observations: int
    """Landmark observations."""
    n_measurements: int
    """Odometry + observations (the x axis)."""
    n_rows: int
    """Rows of A."""
    n_cols: int
    """Columns of A."""
    simulate_seconds: float
    """Time to simulate it [s] (not part of any pipeline)."""


@dataclass(frozen=True)
class Run:
    """One (rung, pipeline, method) child."""

    model: str
    """Measurement model."""
    target: int
    """Rung."""
    n_measurements: int
    """Actual measurement count."""
    backend: str
    """``native`` or ``gtsam``."""
    method: str
    """Native method, or GTSAM ordering."""
    status: str
    """``ok``, ``skipped``, ``failed`` or ``timeout``."""
    reason: str | None = None
    """Why it was skipped or failed."""
    phases: dict[str, float] = field(default_factory=dict)
    """Median seconds per phase (``load``, ``build``, ``solve``, ``end_to_end``, and each
    solver's own split)."""
    repeats: int = 0
    """Pipeline runs the medians are over."""
    peak_rss_bytes: int | None = None
    """Peak resident memory of the child [bytes]."""
    baseline_rss_bytes: int | None = None
    """Resident memory of the child after imports, before loading [bytes]."""
    factor_nnz: int | None = None
    """Non-zeros of the factor, when the solver reports it."""
    iterations: int | None = None
    """Linear solves (Gauss-Newton iterations)."""
    cost: float | None = None
    """Final cost (sanity: equal across methods at a rung)."""

    @property
    def series(self) -> str:
        """``backend:method``."""
        return f"{self.backend}:{self.method}"

    @property
    def ok(self) -> bool:
        """Whether it was measured."""
        return self.status == "ok"


@dataclass(frozen=True)
class Slope:
    """Log-log growth of one phase of one series."""

    model: str
    """Measurement model."""
    backend: str
    """``native`` or ``gtsam``."""
    method: str
    """Method or ordering; ``*`` for phases pooled over methods (build, linearize)."""
    phase: str
    """Phase name, or ``peak_rss_extra`` (peak minus the child's baseline after imports,
    which would flatten the slope at the small end)."""
    slope: float
    """Least-squares ``s`` in ``t ∝ n^s`` over all rungs measured."""
    slope_top: float | None
    """The same over the three largest rungs (None with fewer than three)."""
    points: int
    """Rungs in the fit."""


def fit_slope(n: Sequence[float], t: Sequence[float]) -> float:
    """Least-squares slope of ``log t`` against ``log n`` (at least two points).

    >>> round(fit_slope([1e4, 1e5, 1e6], [0.01, 0.1, 1.0]), 6)
    1.0
    """
    x = np.log(np.asarray(n, dtype=float))
    y = np.log(np.asarray(t, dtype=float))
    if x.size < 2:
        raise ValueError("a slope needs at least two points")
    slope, _ = np.polyfit(x, y, 1)
    return float(slope)


@dataclass(frozen=True)
class ScalingReport:
    """Everything `run_scaling` measured."""

    machine: MachineInfo
    """Where it ran (the parent's view; children pin the same threads)."""
    config: ScalingConfig
    """What was asked."""
    problems: tuple[Problem, ...]
    """Each rung's sizes."""
    runs: tuple[Run, ...]
    """Each child, including skipped ones."""

    def series_points(self, model: str, series: str, phase: str) -> list[tuple[int, float]]:
        """``(n_measurements, value)`` of one phase of one series, ascending, OK runs only."""
        pts = []
        for r in self.runs:
            if r.model != model or r.series != series or not r.ok:
                continue
            value: float | None
            if phase == "peak_rss":
                value = r.peak_rss_bytes
            elif phase == "peak_rss_extra":  # what the run itself added to the baseline
                value = (r.peak_rss_bytes or 0) - (r.baseline_rss_bytes or 0)
            else:
                value = r.phases.get(phase)
            if value is not None and value > 0:
                pts.append((r.n_measurements, float(value)))
        return sorted(pts)

    def pooled_points(self, model: str, backend: str, phase: str) -> list[tuple[int, float]]:
        """A phase shared by every method of a backend (build, linearize): the median over
        the methods at each rung."""
        by_n: dict[int, list[float]] = {}
        for r in self.runs:
            if r.model == model and r.backend == backend and r.ok and r.phases.get(phase):
                by_n.setdefault(r.n_measurements, []).append(r.phases[phase])
        return sorted((n, float(np.median(v))) for n, v in by_n.items())

    def slopes(self) -> list[Slope]:
        """Slopes of the phases that matter, per model and series."""
        out = []
        for model in self.config.models:
            for backend, phases in (("native", ("build",)), ("gtsam", ("build", "linearize"))):
                for phase in phases:
                    out += _slope(
                        model, backend, "*", phase, self.pooled_points(model, backend, phase)
                    )
            series = sorted({r.series for r in self.runs if r.model == model and r.ok})
            for s in series:
                backend, method = s.split(":", 1)
                run_phases: tuple[str, ...] = (
                    ("ordering", "eliminate") if backend == "gtsam" else ()
                )
                run_phases += ("solve", "end_to_end", "peak_rss_extra")
                if model != "linear":
                    run_phases += ("solve_per_iteration",)
                for phase in run_phases:
                    out += _slope(
                        model, backend, method, phase, self.series_points(model, s, phase)
                    )
        return out

    def targets(self) -> list[dict[str, Any]]:
        """The issue's performance targets, evaluated on the measured ladder."""
        return report_targets(self)

    def to_json_dict(self) -> dict[str, Any]:
        """The documented JSON document (see the module docstring)."""
        return {
            "schema": SCHEMA,
            "machine": self.machine.to_json_dict(),
            "config": self.config.to_json_dict(),
            "problems": [asdict(p) for p in self.problems],
            "runs": [_run_json(r) for r in self.runs],
            "slopes": [asdict(s) for s in self.slopes()],
            "targets": self.targets(),
        }

    def text(self) -> str:
        """Tables: per model, per rung, per series; slopes; targets; skip reasons."""
        return render_text(self)

    def plot(self, path: str | Path) -> Path:
        """Write the log-log PNG (time per phase per model, and peak memory)."""
        return plot_report(self, Path(path))


def _slope(
    model: str, backend: str, method: str, phase: str, pts: list[tuple[int, float]]
) -> list[Slope]:
    if len(pts) < 2:
        return []
    n, t = zip(*pts, strict=True)
    top = fit_slope(n[-3:], t[-3:]) if len(pts) >= 3 else None
    return [Slope(model, backend, method, phase, fit_slope(n, t), top, len(pts))]


def _run_json(r: Run) -> dict[str, Any]:
    out = asdict(r)
    if out["cost"] is not None and not math.isfinite(out["cost"]):
        out["cost"] = None
    return out
