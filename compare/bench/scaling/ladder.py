"""The ladder: simulate each rung, decide what runs on it (or why not), run it in a child."""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..machine import machine_info, pinned_blas_threads
from .child import run_child
from .model import (
    NATURAL_METHODS,
    Problem,
    Progress,
    Run,
    ScalingConfig,
    ScalingReport,
    simulation_config,
)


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
    pts = [(r.n_measurements, v) for r in ok if (v := value(r)) is not None and v > 0]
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
    base: dict[str, Any] = {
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
