"""One measurement task in a fresh Python process: task JSON on stdin, one JSON line back."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np

from native.timing import phase_stats

from ..machine import (
    current_rss_bytes,
    peak_rss_bytes,
    pinned_blas_threads,
    reset_peak_rss,
)


def run_child(task: Mapping[str, Any], timeout: float) -> dict[str, Any]:
    """Run one measurement task in a fresh Python process; its JSON answer, or a failure.

    The child is this interpreter running `child_main`; it is killed after ``timeout`` s.
    """
    root = str(Path(__file__).resolve().parents[3])
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    cmd = [sys.executable, "-c", "from compare.bench.scaling.child import child_main; child_main()"]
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

    # the task's strings, checked by GtsamConfig itself
    fields: dict[str, Any] = {"ordering": ordering, "linear_solver": linear_solver}
    gcfg = slam_gtsam.GtsamConfig(**fields).resolved(cast(Any, model))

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
