"""Scaling study: how each phase of each pipeline grows with the number of measurements.

A ladder of simulated problems (`native.simulate`, random walk, about ten measurements per
pose: one odometry and up to `ScalingConfig.observations_per_pose` landmark observations),
from ~10⁴ to ~10⁶ measurements, for the linear and the bearing-range model. The landmark
density and the sensor radius stay fixed while the area grows with the trajectory, so
every rung is the same kind of problem, only bigger.

Each (size, pipeline, method) runs in its own child process (``python -c`` with the task on
stdin and one JSON line back) so that peak memory is that run's alone (``VmHWM`` of the
child) and a run that blows up cannot take the ladder down: the child has an address-space
limit (`ScalingConfig.memory_budget_bytes` plus slack) and a timeout. Inside a child the
pipeline is repeated until `ScalingConfig.min_sample_seconds` have passed (at most
`ScalingConfig.max_repeats` runs) and the medians are kept.

Measured per rung:

- native (linear): load, build (`build_linear_system`), solve (`native.solve`: normal
  equations, factorize, triangular solves), end to end; for bearing-range build is one
  `linearize` at the initial state and solve is `gauss_newton` to convergence;
- GTSAM: load, then `slam_gtsam.solve` with its own split (graph build, linearize,
  ordering, eliminate), end to end;
- peak resident memory of the child and its baseline after imports.

Methods that cannot scale are skipped above a size with the reason: dense ``pinv`` above
`ScalingConfig.pinv_max_cols` columns, NATURAL orderings above
`ScalingConfig.natural_max_measurements`, and any method whose time or memory,
extrapolated from its last two rungs, would exceed the budget (how splu's COLAMD drops
out: it orders for (AᵀA)ᵀ(AᵀA) and its fill grows much faster than the problem).

The log-log slope of each phase is the least-squares fit of ``log t = a + s log n`` over
the rungs it ran on (``slope``), and over its three largest (``slope_top``, less
polluted by fixed overheads at the small end).

JSON document (`ScalingReport.to_json_dict`; seconds, bytes, counts)::

    schema          "slam-xcheck.scaling/1"
    machine         compare.bench.machine.MachineInfo.to_json_dict()
    config          the ScalingConfig fields
    problems[]      {model, target, n_poses, n_landmarks, n_observations, n_measurements,
                     n_rows, n_cols, simulate_seconds}
    runs[]          {model, target, n_measurements, backend, method, status ("ok",
                     "skipped", "failed", "timeout"), reason, phases {name: median s},
                     repeats, peak_rss_bytes, baseline_rss_bytes, factor_nnz, iterations,
                     cost}
    slopes[]        {model, backend, method, phase, slope, slope_top, points}
    targets[]       {name, value, limit, passed, detail}
"""

from __future__ import annotations

import importlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from native.timing import phase_stats

from .machine import (
    DEFAULT_BLAS_THREADS,
    MachineInfo,
    current_rss_bytes,
    machine_info,
    peak_rss_bytes,
    pinned_blas_threads,
    reset_peak_rss,
)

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
                phases = ("ordering", "eliminate") if backend == "gtsam" else ()
                phases += ("solve", "end_to_end", "peak_rss_extra")
                if model != "linear":
                    phases += ("solve_per_iteration",)
                for phase in phases:
                    out += _slope(
                        model, backend, method, phase, self.series_points(model, s, phase)
                    )
        return out

    def targets(self) -> list[dict[str, Any]]:
        """The issue's performance targets, evaluated on the measured ladder."""
        return _targets(self)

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
        return _render(self)

    def plot(self, path: str | Path) -> Path:
        """Write the log-log PNG (time per phase per model, and peak memory)."""
        return _plot(self, Path(path))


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


# --------------------------------------------------------------------------------------
# The ladder
# --------------------------------------------------------------------------------------


def run_scaling(
    config: ScalingConfig | None = None,
    *,
    progress: Progress | None = None,
    workdir: str | Path | None = None,
) -> ScalingReport:
    """Simulate every rung, run every (pipeline, method) in a child, collect the report.

    Parameters
    ----------
    config : ScalingConfig, optional
    progress : callable, optional
        Receives one line per step (the CLI prints them on stderr).
    workdir : path, optional
        Where the rungs' ``.npz`` files are written (a temporary folder by default; each
        file is deleted after its rung).
    """
    config = config or ScalingConfig()
    say = progress or (lambda _line: None)
    with pinned_blas_threads(config.blas_threads) as limit:
        machine = machine_info(limit)
    problems: list[Problem] = []
    runs: list[Run] = []
    with tempfile.TemporaryDirectory(prefix="slam-xcheck-scaling-", dir=workdir) as tmp:
        for model in config.models:
            for target in config.ladder():
                problem, path = _simulate(model, target, config, Path(tmp))
                problems.append(problem)
                say(
                    f"{model} {target:,}: {problem.n_poses:,} poses, {problem.n_landmarks:,} "
                    f"landmarks, {problem.n_measurements:,} measurements "
                    f"(simulated in {problem.simulate_seconds:.1f} s)"
                )
                for backend, method in _series(config, model):
                    run = _run_or_skip(problem, path, backend, method, runs, config)
                    say(f"  {backend} {method}: {_run_summary(run)}")
                    runs.append(run)
                path.unlink(missing_ok=True)
    return ScalingReport(machine, config, tuple(problems), tuple(runs))


def _series(config: ScalingConfig, model: str) -> list[tuple[str, str]]:
    return [("native", m) for m in config.native_methods] + [
        ("gtsam", o) for o in config.gtsam_orderings
    ]


def _simulate(model: str, target: int, config: ScalingConfig, folder: Path) -> tuple[Problem, Path]:
    from native.schema.dataset import save
    from native.simulate import simulate

    t0 = time.perf_counter()
    dataset = simulate(simulation_config(model, target, config))
    if model == "bearing_range" and config.min_range > 0:
        dataset = _drop_short_ranges(dataset, config.min_range)
    seconds = time.perf_counter() - t0
    path = save(dataset, folder / f"{model}_{target}.npz")
    problem = Problem(
        model=model,
        target=target,
        n_poses=dataset.n_poses,
        n_landmarks=dataset.n_landmarks,
        n_observations=dataset.n_observations,
        n_measurements=dataset.n_odometry + dataset.n_observations,
        n_rows=dataset.n_rows,
        n_cols=dataset.n_cols,
        simulate_seconds=seconds,
    )
    return problem, path


def _drop_short_ranges(dataset: Any, min_range: float) -> Any:
    """The dataset without observations whose true range is below ``min_range`` [m]."""
    from native.schema.dataset import from_arrays

    true_range = np.linalg.norm(
        dataset.gt_landmarks[dataset.landmark_idx] - dataset.gt_traj[dataset.pose_idx], axis=1
    )
    arrays = dataset.to_npz_dict()
    arrays["observations"] = arrays["observations"][true_range >= min_range]
    return from_arrays(arrays, dataset.model, name=dataset.name, drop_unobserved=True)


def skip_reason(
    problem: Problem, backend: str, method: str, history: Sequence[Run], config: ScalingConfig
) -> str | None:
    """Why ``backend:method`` should not run on ``problem``, or None.

    ``history`` holds the same series' runs at smaller rungs of the same model, ascending.
    """
    series = f"{backend}:{method}"
    if series == "native:pinv" and problem.model != "linear":
        return (
            "dense pinv inside Gauss-Newton: one O(N³) dense eigendecomposition per iteration; its "
            "growth is shown on the linear ladder"
        )
    if series == "native:pinv" and problem.n_cols > config.pinv_max_cols:
        gb = 6 * 8 * problem.n_cols**2 / 1e9
        return (
            f"dense pinv: N = {problem.n_cols:,} columns needs ~{gb:.1f} GB of N x N matrices "
            f"and an O(N³) SVD (limit N <= {config.pinv_max_cols:,})"
        )
    natural_cap = (
        config.natural_max_measurements
        if problem.model == "linear"
        else config.natural_max_measurements_bearing_range
    )
    if series in NATURAL_METHODS and problem.n_measurements > natural_cap:
        return (
            "NATURAL ordering eliminates every pose before any landmark: the factor fills "
            f"toward n_poses x n_landmarks = {problem.n_poses * problem.n_landmarks:,} entries "
            f"(limit {natural_cap:,} measurements)"
        )
    if not history:
        return None
    last = history[-1]
    if not last.ok:
        return f"not run: {last.status} at {last.target:,} measurements"
    ok = [r for r in history if r.ok]
    ratio = problem.n_measurements / last.n_measurements
    t_last = last.phases.get("end_to_end", 0.0)
    s_time = _local_slope(ok, lambda r: r.phases.get("end_to_end"), default=1.5)
    predicted = t_last * ratio**s_time
    if predicted > config.time_budget_seconds:
        return (
            f"extrapolated {predicted:,.0f} s end to end (t ∝ n^{s_time:.2f} from the last "
            f"rungs, {t_last:.1f} s at {last.n_measurements:,}) > budget "
            f"{config.time_budget_seconds:.0f} s"
        )
    if last.peak_rss_bytes is not None and last.baseline_rss_bytes is not None:
        extra = max(last.peak_rss_bytes - last.baseline_rss_bytes, 1)
        s_mem = _local_slope(
            ok,
            lambda r: (r.peak_rss_bytes or 0) - (r.baseline_rss_bytes or 0) or None,
            default=1.2,
        )
        peak = last.baseline_rss_bytes + extra * ratio**s_mem
        if peak > config.memory_budget_bytes:
            return (
                f"extrapolated peak {peak / 2**30:.1f} GiB (∝ n^{s_mem:.2f}) > budget "
                f"{config.memory_budget_bytes / 2**30:.1f} GiB"
            )
    return None


def _local_slope(ok: Sequence[Run], value: Callable[[Run], float | None], default: float) -> float:
    """Slope from the last two measured rungs, clipped to [1, 3]; ``default`` with one."""
    pts = [(r.n_measurements, value(r)) for r in ok]
    pts = [(n, v) for n, v in pts if v is not None and v > 0]
    if len(pts) < 2:
        return default
    (n1, v1), (n2, v2) = pts[-2], pts[-1]
    return float(np.clip(math.log(v2 / v1) / math.log(n2 / n1), 1.0, 3.0))


def _run_or_skip(
    problem: Problem,
    path: Path,
    backend: str,
    method: str,
    runs: Sequence[Run],
    config: ScalingConfig,
) -> Run:
    base = {
        "model": problem.model,
        "target": problem.target,
        "n_measurements": problem.n_measurements,
        "backend": backend,
        "method": method,
    }
    history = [
        r for r in runs if r.model == problem.model and r.backend == backend and r.method == method
    ]
    reason = skip_reason(problem, backend, method, history, config)
    if reason is None and backend == "native":
        reason = _unavailable(method)
    if reason is not None:
        return Run(**base, status="skipped", reason=reason)
    task = {
        "path": str(path),
        "model": problem.model,
        "backend": backend,
        "method": method,
        "linear_solver": config.gtsam_linear_solver,
        "blas_threads": config.blas_threads,
        "min_sample_seconds": config.min_sample_seconds,
        "max_repeats": config.max_repeats,
        "address_space_bytes": config.memory_budget_bytes + config.address_space_slack_bytes,
    }
    out = run_child(task, config.timeout_seconds)
    return Run(
        **base,
        status=out.get("status", "failed"),
        reason=out.get("reason"),
        phases=out.get("phases", {}),
        repeats=out.get("repeats", 0),
        peak_rss_bytes=out.get("peak_rss_bytes"),
        baseline_rss_bytes=out.get("baseline_rss_bytes"),
        factor_nnz=out.get("factor_nnz"),
        iterations=out.get("iterations"),
        cost=out.get("cost"),
    )


def _unavailable(method: str) -> str | None:
    from native.solvers.registry import METHODS, is_available, method_requirement

    if method not in METHODS:
        return f"unknown native method {method!r}"
    if not is_available(method):
        return f"not installed ({method_requirement(method)})"
    return None


def _run_summary(run: Run) -> str:
    if not run.ok:
        return f"{run.status}: {run.reason}"
    p = run.phases
    parts = [f"{k} {p[k]:.3g} s" for k in ("build", "solve", "end_to_end") if k in p]
    if run.peak_rss_bytes:
        parts.append(f"peak {run.peak_rss_bytes / 2**20:,.0f} MiB")
    if run.factor_nnz:
        parts.append(f"nnz {run.factor_nnz:,}")
    return ", ".join(parts) + f" (x{run.repeats})"


# --------------------------------------------------------------------------------------
# Child processes
# --------------------------------------------------------------------------------------


def run_child(task: Mapping[str, Any], timeout: float) -> dict[str, Any]:
    """Run one measurement task in a fresh Python process; its JSON answer, or a failure.

    The child is this interpreter running `child_main`; it is killed after ``timeout`` s.
    """
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, "-c", "from compare.bench.scaling import child_main; child_main()"]
    try:
        proc = subprocess.run(
            cmd,
            input=json.dumps(dict(task)),
            capture_output=True,
            text=True,
            timeout=timeout,
            env=env,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "reason": f"killed after the {timeout:.0f} s timeout"}
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode == 0 and lines:
        return json.loads(lines[-1])
    err = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    if proc.returncode < 0:
        reason = f"killed by signal {-proc.returncode}"
        if -proc.returncode == 9:
            reason += " (out of memory?)"
    elif any(ln.startswith("Traceback") for ln in err):
        raise RuntimeError(f"scaling child failed unexpectedly: {err[-1]}")
    else:
        reason = err[-1] if err else f"exit code {proc.returncode}"
    return {"status": "failed", "reason": reason}


def child_main() -> None:
    """Entry point of a child: task JSON on stdin, one JSON line on stdout."""
    task = json.loads(sys.stdin.read())
    limit = task.get("address_space_bytes")
    if limit:
        import resource

        _soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        if hard == resource.RLIM_INFINITY or limit < hard:
            resource.setrlimit(resource.RLIMIT_AS, (int(limit), hard))
    try:
        out = _measure_task(task)
    except MemoryError:
        out = {
            "status": "failed",
            "reason": f"out of memory (address-space limit {limit / 2**30:.1f} GiB)",
        }
    except _expected_failures() as exc:  # the method cannot solve this rung: one line
        out = {"status": "failed", "reason": f"{type(exc).__name__}: {' '.join(str(exc).split())}"}
    # anything else is a bug: its traceback goes to stderr and the child exits non-zero
    print(json.dumps(out), flush=True)


def _expected_failures() -> tuple[type[BaseException], ...]:
    """What a rung may legitimately raise: a solver that is missing, refuses the size, or
    finds the system singular; GTSAM's own failure (`slam_gtsam.GtsamError`)."""
    import numpy

    from native.solvers.registry import ProblemTooLarge, SolverUnavailable
    from slam_gtsam import GtsamError

    return (numpy.linalg.LinAlgError, ProblemTooLarge, SolverUnavailable, GtsamError)


def _measure_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Load → build → solve repeatedly; medians, peak RSS."""
    from native.schema.dataset import load

    backend, method, model = task["backend"], task["method"], task["model"]
    path = Path(task["path"])
    with pinned_blas_threads(task.get("blas_threads")):
        pipeline = (
            _native_pipeline(method)
            if backend == "native"
            else _gtsam_pipeline(method, task["linear_solver"], model)
        )
        baseline = current_rss_bytes()
        reset_peak_rss()
        samples: list[dict[str, float]] = []
        extra: dict[str, Any] = {}
        t_start = time.perf_counter()
        while True:
            t0 = time.perf_counter()
            dataset = load(path, model)
            t1 = time.perf_counter()
            phases, extra = pipeline(dataset)
            # end to end = load + the pipeline's own clock (GTSAM's ``total`` stops before
            # the extra elimination slam_gtsam does only to count the factor's non-zeros)
            phases = {"load": t1 - t0, **phases, "end_to_end": t1 - t0 + phases["pipeline"]}
            samples.append(phases)
            del dataset
            elapsed = time.perf_counter() - t_start
            if elapsed >= task["min_sample_seconds"] or len(samples) >= task["max_repeats"]:
                break
        peak = peak_rss_bytes()
    phases = {k: stats.median for k, stats in phase_stats(samples).items()}
    if extra.get("iterations"):
        phases["solve_per_iteration"] = phases["solve"] / extra["iterations"]
    return {
        "status": "ok",
        "phases": phases,
        "repeats": len(samples),
        "peak_rss_bytes": peak,
        "baseline_rss_bytes": baseline,
        **extra,
    }


PipelineStep = Callable[[Any], tuple[dict[str, float], dict[str, Any]]]


def _native_pipeline(method: str) -> PipelineStep:
    from native.course.linear_system import build_linear_system
    from native.solvers.registry import solve, solver_spec

    module = solver_spec(method).module
    if module is not None:  # its library, imported before the baseline as gtsam is
        importlib.import_module(module)

    def run(dataset: Any) -> tuple[dict[str, float], dict[str, Any]]:
        if dataset.model == "linear":
            t0 = time.perf_counter()
            A, b = build_linear_system(dataset)
            t1 = time.perf_counter()
            sol = solve(A, b, method)
            t2 = time.perf_counter()
            phases = {"build": t1 - t0, "solve": t2 - t1, "pipeline": t2 - t0}
            phases.update({f"solver.{k}": float(v) for k, v in sol.timings.items()})
            cost = float(np.sum((A @ sol.x - b) ** 2))
            return phases, {"factor_nnz": sol.factor_nnz, "iterations": 1, "cost": cost}
        from native.course.initialization import initial_state
        from native.course.linearization import linearize
        from native.solvers.gauss_newton import gauss_newton

        t0 = time.perf_counter()
        linearize(dataset, initial_state(dataset))
        t1 = time.perf_counter()
        result = gauss_newton(dataset, method=method)
        t2 = time.perf_counter()
        # the extra linearization is timed for the build column only, not end to end
        phases = {"build": t1 - t0, "solve": t2 - t1, "pipeline": t2 - t1}
        phases.update({f"gn.{k}": float(v) for k, v in result.timings.items()})
        return phases, {
            "factor_nnz": result.factor_nnz,
            "iterations": result.iterations,
            "cost": float(result.cost),
        }

    return run


def _gtsam_pipeline(ordering: str, linear_solver: str, model: str) -> PipelineStep:
    import slam_gtsam

    gcfg = slam_gtsam.GtsamConfig(ordering=ordering, linear_solver=linear_solver).resolved(model)

    def run(dataset: Any) -> tuple[dict[str, float], dict[str, Any]]:
        result = slam_gtsam.solve(dataset, gcfg)
        phases = {k: float(v) for k, v in result.timings.items() if k != "total"}
        phases["solve"] = phases["pipeline"] = float(result.timings["total"])
        return phases, {
            "factor_nnz": result.factor_nnz,
            "iterations": result.iterations,
            "cost": float(result.cost),
        }

    return run


# --------------------------------------------------------------------------------------
# Targets
# --------------------------------------------------------------------------------------

TARGET_MEASUREMENTS = 1_000_000
"""The size the issue's targets speak of (~10⁶ measurements, ~10⁵ poses)."""
TARGET_SECONDS = 10.0
"""Native build + lu_colamd solve at that size [s]."""
TARGET_PEAK_BYTES = 4 * 2**30
"""Peak memory of that run [bytes] (4 GB)."""
TARGET_SLOPE = 1.3
"""Largest acceptable log-log slope of native build and COLAMD solve."""
TARGET_SPEEDUP = 3.0
"""Least end-to-end speed-up of the fastest native method over GTSAM METIS, every rung."""
TARGET_MEMORY_RATIO = 0.5
"""Largest peak memory of that native run as a fraction of GTSAM METIS's, every rung
(peak RSS above each child's baseline after imports)."""


def _targets(report: ScalingReport) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    model = "linear"
    top = max((p.target for p in report.problems if p.model == model), default=None)
    if top is None:
        return _metis_targets(report)
    at_top = {r.series: r for r in report.runs if r.model == model and r.target == top}
    size_note = f"at {top:,} target measurements" + (
        "" if top >= TARGET_MEASUREMENTS else f" (ladder stops below {TARGET_MEASUREMENTS:,})"
    )
    for method in ("lu_colamd", "lu_mmd", "cholmod"):
        run = at_top.get(f"native:{method}")
        if run is None:
            continue
        if run.ok:
            seconds = run.phases.get("build", 0.0) + run.phases.get("solve", 0.0)
            out.append(
                _target(
                    f"native build + {method} solve",
                    seconds,
                    TARGET_SECONDS,
                    f"{size_note}; s",
                )
            )
            out.append(
                _target(
                    f"native {method} peak memory",
                    run.peak_rss_bytes or 0,
                    TARGET_PEAK_BYTES,
                    f"{size_note}; bytes",
                )
            )
        else:
            out.append(
                {
                    "name": f"native build + {method} solve",
                    "value": None,
                    "limit": TARGET_SECONDS,
                    "passed": False,
                    "detail": f"{size_note}: {run.status}: {run.reason}",
                }
            )
    slopes = {(s.backend, s.method, s.phase, s.model): s for s in report.slopes()}
    for key, name in (
        (("native", "*", "build", model), "native build slope"),
        (("native", "lu_colamd", "solve", model), "native lu_colamd solve slope"),
        (("native", "lu_mmd", "solve", model), "native lu_mmd solve slope"),
        (("native", "cholmod", "solve", model), "native cholmod solve slope"),
    ):
        s = slopes.get(key)
        if s is not None:
            value = s.slope_top if s.slope_top is not None else s.slope
            out.append(
                _target(name, value, TARGET_SLOPE, f"top-3-rung fit ({s.points} rungs measured)")
            )
    return out + _metis_targets(report)


def _metis_targets(report: ScalingReport) -> list[dict[str, Any]]:
    """Per rung of every model: the speed-up over GTSAM METIS and the memory ratio."""
    out: list[dict[str, Any]] = []
    for m in report.config.models:
        for p in (p for p in report.problems if p.model == m):
            native_best = _best(report, m, p.target, "native")
            metis = next(
                (
                    r
                    for r in report.runs
                    if r.model == m and r.target == p.target and r.series == "gtsam:metis" and r.ok
                ),
                None,
            )
            if native_best is None or metis is None:
                continue
            ratio = metis.phases["end_to_end"] / native_best.phases["end_to_end"]
            out.append(
                {
                    "name": (
                        f"{m} {p.target:,}: GTSAM METIS / native {native_best.method} end to end"
                    ),
                    "value": ratio,
                    "limit": TARGET_SPEEDUP,
                    "passed": ratio >= TARGET_SPEEDUP,
                    "detail": (
                        f"{metis.phases['end_to_end']:.3g} s vs "
                        f"{native_best.phases['end_to_end']:.3g} s"
                    ),
                }
            )
            native_peak, metis_peak = _above_baseline(native_best), _above_baseline(metis)
            if native_peak is not None and metis_peak:
                out.append(
                    _target(
                        f"{m} {p.target:,}: native {native_best.method} / GTSAM METIS peak memory",
                        native_peak / metis_peak,
                        TARGET_MEMORY_RATIO,
                        f"{native_peak / 2**20:.0f} MiB vs {metis_peak / 2**20:.0f} MiB above "
                        "each child's baseline after imports",
                    )
                )
    return out


def _above_baseline(run: Run) -> int | None:
    """Peak RSS of ``run`` above its child's baseline after imports [bytes], if measured."""
    if run.peak_rss_bytes is None or run.baseline_rss_bytes is None:
        return None
    return max(run.peak_rss_bytes - run.baseline_rss_bytes, 0)


def _target(name: str, value: float, limit: float, detail: str) -> dict[str, Any]:
    return {
        "name": name,
        "value": value,
        "limit": limit,
        "passed": value <= limit,
        "detail": detail,
    }


def _best(report: ScalingReport, model: str, target: int, backend: str) -> Run | None:
    runs = [
        r
        for r in report.runs
        if r.model == model and r.target == target and r.backend == backend and r.ok
    ]
    return min(runs, key=lambda r: r.phases.get("end_to_end", math.inf), default=None)


# --------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------


def _fmt_s(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds >= 100:
        return f"{seconds:.0f}"
    if seconds >= 1:
        return f"{seconds:.2f}"
    if seconds >= 0.01:
        return f"{seconds:.3f}"
    return f"{seconds:.1e}"


_TABLE_PHASES = frozenset(
    {"load", "build", "linearize", "ordering", "solve", "end_to_end", "pipeline", "gn.total"}
)


def _split(phases: Mapping[str, float]) -> str:
    """Where the solve time goes: the solver's own phases not already in the table."""
    parts = [
        f"{k.split('.', 1)[-1]} {_fmt_s(v)}"
        for k, v in phases.items()
        if k not in _TABLE_PHASES and k != "solve_per_iteration"
    ]
    return ", ".join(parts)


def _render(report: ScalingReport) -> str:
    lines = [report.machine.header(), ""]
    for model in report.config.models:
        problems = [p for p in report.problems if p.model == model]
        if not problems:
            continue
        lines.append(f"{model}: times [s] (median), peak RSS [MiB]")
        for p in problems:
            lines.append(
                f"  {p.target:>9,}: {p.n_poses:,} poses, {p.n_landmarks:,} landmarks, "
                f"{p.n_measurements:,} measurements, A {p.n_rows:,} x {p.n_cols:,}"
            )
            cols = ("load", "build", "linear.", "order.", "solve", "e2e", "peak")
            header = f"    {'series':<18} " + " ".join(f"{c:>7}" for c in cols)
            header += f" {'nnz':>11} {'it':>3}  split of solve"
            lines.append(header)
            for r in (r for r in report.runs if r.model == model and r.target == p.target):
                if not r.ok:
                    lines.append(f"    {r.series:<18} {r.status}: {r.reason}")
                    continue
                ph = r.phases
                peak = f"{r.peak_rss_bytes / 2**20:,.0f}" if r.peak_rss_bytes else "-"
                lines.append(
                    f"    {r.series:<18} {_fmt_s(ph.get('load')):>7} {_fmt_s(ph.get('build')):>7} "
                    f"{_fmt_s(ph.get('linearize')):>7} {_fmt_s(ph.get('ordering')):>7} "
                    f"{_fmt_s(ph.get('solve')):>7} {_fmt_s(ph.get('end_to_end')):>7} {peak:>7} "
                    f"{(f'{r.factor_nnz:,}' if r.factor_nnz else '-'):>11} "
                    f"{(r.iterations if r.iterations is not None else '-')!s:>3}  {_split(ph)}"
                )
        lines.append("")
    slopes = report.slopes()
    if slopes:
        lines.append("log-log slopes (t ∝ n^s; all rungs / three largest):")
        for s in slopes:
            top = f"{s.slope_top:.2f}" if s.slope_top is not None else "-"
            lines.append(
                f"  {s.model:<13} {s.backend}:{s.method:<10} {s.phase:<11} "
                f"{s.slope:5.2f} / {top:>5}  ({s.points} rungs)"
            )
        lines.append("")
    targets = report.targets()
    if targets:
        lines.append("targets:")
        for t in targets:
            mark = "PASS" if t["passed"] else "MISS"
            value = t["value"]
            if value is None:
                shown = "-"
            elif "bytes" in t["detail"]:
                shown = f"{value / 2**30:.2f} GiB (limit {t['limit'] / 2**30:.0f} GiB)"
            else:
                shown = f"{value:.3g} (limit {t['limit']:.3g})"
            lines.append(f"  [{mark}] {t['name']}: {shown}; {t['detail']}")
    return "\n".join(lines).rstrip() + "\n"


def _plot(report: ScalingReport, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = [m for m in report.config.models if any(p.model == m for p in report.problems)]
    fig, axes = plt.subplots(1, len(models) + 1, figsize=(6.5 * (len(models) + 1), 5.5))
    axes = np.atleast_1d(axes)
    for ax, model in zip(axes, models, strict=False):
        for backend, phase, style in (
            ("native", "build", "k--"),
            ("gtsam", "build", "r--"),
            ("gtsam", "linearize", "r:"),
        ):
            pts = report.pooled_points(model, backend, phase)
            if pts:
                n, t = zip(*pts, strict=True)
                ax.loglog(n, t, style, marker="s", ms=4, label=f"{backend} {phase}")
        for s in sorted({r.series for r in report.runs if r.model == model and r.ok}):
            pts = report.series_points(model, s, "solve")
            if pts:
                n, t = zip(*pts, strict=True)
                ax.loglog(
                    n,
                    t,
                    "-" if s.startswith("native") else "-.",
                    marker="o",
                    ms=4,
                    label=f"{s} solve",
                )
        ax.set_title(f"{model}: time per phase")
        ax.set_xlabel("measurements")
        ax.set_ylabel("seconds (median)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax = axes[-1]
    for model in models:
        for s in sorted({r.series for r in report.runs if r.model == model and r.ok}):
            pts = report.series_points(model, s, "peak_rss")
            if pts:
                n, m = zip(*pts, strict=True)
                ax.loglog(
                    n,
                    np.asarray(m) / 2**30,
                    "-" if model == "linear" else "--",
                    marker=".",
                    label=f"{model} {s}",
                )
    ax.set_title("peak RSS of each child")
    ax.set_xlabel("measurements")
    ax.set_ylabel("GiB")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
