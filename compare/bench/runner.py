"""The course's timing tables, for native and GTSAM side by side on any dataset.

For every dataset `run_bench` measures, with BLAS pinned to one thread (see
`compare.bench.machine`), each phase ``repeats`` times after ``warmup`` untimed runs:

- ``load``: `native.load` of the file (the same loader feeds both pipelines);
- native build: `native.build_linear_system` (linear model) or `native.linearize` at the
  course's initial state (bearing-range);
- native solve: each method of `native.solve` on that system (linear model), or
  `native.solvers.gauss_newton` to convergence with that method per step (bearing-range);
- GTSAM: `slam_gtsam.solve` for each configuration of `slam_gtsam.configurations`
  (ordering × linear solver, the ``direct`` solves for the linear model; optimizer ×
  ordering × linear solver for bearing-range), timed by its own ``total`` with its phase
  split (graph build, linearize, ordering, eliminate or optimize). ``total`` ends before
  the extra elimination that `slam_gtsam.solve` runs after an iterative optimizer only to
  count the factor's non-zeros, which is not GTSAM's work;
- end to end, interleaved in one process so both see the same machine state: native
  load → build → solve against GTSAM load → graph build → linearize → optimize, and their
  ratio.

It also tabulates the fill-in: the non-zeros of the triangular factor per method and
ordering, against ``nnz(triu(AᵀA))``, the least any Cholesky-type factor can have.

Why splu's COLAMD fills so much::

    splu(AᵀA, permc_spec='COLAMD') runs COLAMD on the columns of its argument, i.e. it
    orders for the Cholesky factor of (AᵀA)ᵀ(AᵀA), not of the symmetric AᵀA. On the course's
    2d_linear this gives nnz(U) = 420k against 166k for NATURAL and 119k for
    'MMD_AT_PLUS_A' (minimum degree on AᵀA + (AᵀA)ᵀ, made for symmetric matrices). That
    extra fill, not "reordering overhead", is why the course's lu_colamd was slower than lu.

The configuration, the results and their JSON document are `compare.bench.report`.
"""

from __future__ import annotations

import functools
import gc
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse

from native.course.linear_system import build_linear_system
from native.schema.dataset import Dataset, load
from native.solvers.registry import (
    SOLVERS,
    ProblemTooLarge,
    SolverUnavailable,
    available_methods,
    solve,
)
from native.timing import TimingStats, measure, phase_stats, time_call

from .machine import machine_info, pinned_blas_threads
from .render import ordering_notes
from .report import FASTEST, BenchConfig, BenchReport, DatasetBench, EndToEnd, MethodBench

Progress = Callable[[str], None]
"""Receives one line of progress text (the CLI prints it on stderr)."""

NATIVE_ORDERINGS: dict[str, str] = {name: spec.ordering for name, spec in SOLVERS.items()}
"""What decides the elimination order of each native method (for the fill-in table), read
from the registry (`native.solvers.registry.SolverSpec.ordering`)."""

NATIVE_FACTORS: dict[str, str] = {
    name: spec.factor for name, spec in SOLVERS.items() if spec.factor is not None
}
"""Which triangular factor each native method keeps (``U`` of LU, ``R`` of QR, ``L`` of
Cholesky), from the registry; ``default`` and ``pinv`` keep none."""


# --------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------


def run_bench(
    datasets: Sequence[str | Path | Dataset],
    config: BenchConfig | None = None,
    *,
    progress: Progress | None = None,
) -> BenchReport:
    """Measure every dataset (see the module docstring for what and how).

    Parameters
    ----------
    datasets : sequence of path or Dataset
        Files (loaded with ``config.model``) or loaded datasets; a `Dataset` without a
        ``path`` has no ``load`` phase and its end-to-end times start at the build.
    config : BenchConfig, optional
    progress : callable, optional
        Receives one line per step (the CLI prints them on stderr).

    Returns
    -------
    BenchReport
    """
    config = config or BenchConfig()
    say = progress or (lambda _line: None)
    with pinned_blas_threads(config.blas_threads) as limit:
        machine = machine_info(limit)
        results = tuple(_bench_one(item, config, say) for item in datasets)
    return BenchReport(machine=machine, config=config, datasets=results)


def _bench_one(item: str | Path | Dataset, config: BenchConfig, say: Progress) -> DatasetBench:
    phases: dict[str, TimingStats] = {}
    if isinstance(item, Dataset):
        dataset, path = item, item.path
    else:
        path = Path(item)
        dataset = load(path, config.model)
    if path is not None:
        say(f"{dataset.name}: load x{config.repeats}")
        phases["load"], _ = measure(lambda: load(path, dataset.model), config.repeats, 0)
    say(f"{dataset.summary()}")
    build = _native_builder(dataset)
    say(f"{dataset.name}: native build x{config.repeats}")
    phases["native_build"], (A, b) = measure(build, config.repeats, config.warmup)
    sizes = _sizes(dataset, A)
    notes: list[str] = []

    methods = config.methods if config.methods is not None else available_methods()
    native_rows = []
    for method in methods:
        say(f"{dataset.name}: native {method} x{config.repeats}")
        row = _bench_native(dataset, A, b, method, config)
        if row.skipped:
            notes.append(f"native {method} skipped: {row.skipped}")
            say(f"  skipped: {row.skipped}")
        native_rows.append(row)

    gtsam_rows, gtsam_configs = _bench_gtsam(dataset, config, say, notes)
    gtsam_phases = _gtsam_dataset_phases(gtsam_rows)
    phases.update(gtsam_phases)

    end_to_end = _end_to_end(dataset, path, native_rows, gtsam_rows, gtsam_configs, config, say)
    notes.extend(ordering_notes(native_rows))
    if dataset.model == "bearing_range" and gtsam_rows:
        notes.append(
            "GTSAM's bearing-range factor counts the held heading θ too (Pose2: 3 unknowns "
            "per pose against native's 2), so its nnz is not directly comparable"
        )
    return DatasetBench(
        name=dataset.name,
        path=str(path) if path is not None else None,
        model=dataset.model,
        sizes=sizes,
        phases=phases,
        native=tuple(native_rows),
        gtsam=tuple(gtsam_rows),
        end_to_end=end_to_end,
        notes=tuple(notes),
    )


def _native_builder(dataset: Dataset) -> Callable[[], tuple[Any, np.ndarray]]:
    """The native system assembly to time: the linear system, or one linearization."""
    if dataset.model == "linear":
        return lambda: build_linear_system(dataset)
    from native.course.initialization import initial_state
    from native.course.linearization import linearize

    x0 = initial_state(dataset)
    return lambda: linearize(dataset, x0)


def _sizes(dataset: Dataset, A: Any) -> dict[str, int]:
    A = scipy.sparse.csr_array(A)
    information = scipy.sparse.triu(scipy.sparse.csr_matrix(A.T @ A))
    return {
        "n_poses": dataset.n_poses,
        "n_landmarks": dataset.n_landmarks,
        "n_observations": dataset.n_observations,
        "n_measurements": dataset.n_odometry + dataset.n_observations,
        "n_rows": int(A.shape[0]),
        "n_cols": int(A.shape[1]),
        "nnz_A": int(A.nnz),
        "nnz_information": int(information.nnz),
    }


def _bench_native(
    dataset: Dataset, A: Any, b: np.ndarray, method: str, config: BenchConfig
) -> MethodBench:
    ordering = NATIVE_ORDERINGS.get(method, "-")
    if dataset.model == "linear":
        run: Callable[[], Any] = lambda: solve(A, b, method)  # noqa: E731
    else:
        from native.solvers.gauss_newton import gauss_newton

        run = lambda: gauss_newton(dataset, method=method)  # noqa: E731
    timings: list[Mapping[str, float]] = []

    def timed() -> Any:
        value = run()
        timings.append(dict(value.timings))
        return value

    try:
        stats, value = measure(timed, config.repeats, config.warmup)
    except (SolverUnavailable, ProblemTooLarge) as exc:
        return MethodBench("native", method, ordering, skipped=str(exc))
    timings = timings[config.warmup :]
    if dataset.model == "linear":
        x = value.x
        cost = float(np.sum((A @ x - b) ** 2))
        factor, nnz, iterations = value.factor_name, value.factor_nnz, 1
    else:
        cost, iterations, nnz = value.cost, value.iterations, value.factor_nnz
        factor = NATIVE_FACTORS.get(method) if nnz is not None else None
    return MethodBench(
        "native",
        method,
        ordering,
        time=stats,
        phases=phase_stats(timings),
        factor=factor,
        factor_nnz=nnz,
        iterations=iterations,
        cost=cost,
    )


# --------------------------------------------------------------------------------------
# GTSAM
# --------------------------------------------------------------------------------------


def gtsam_label(gtsam_config: Any) -> str:
    """A GTSAM configuration's display label (its ``label`` if it has one)."""
    label = getattr(gtsam_config, "label", None)
    if label:
        return str(label)
    parts = [
        getattr(gtsam_config, name, None) for name in ("optimizer", "ordering", "linear_solver")
    ]
    return "/".join(str(p) for p in parts if p)


def _select_gtsam(configs: Sequence[Any], wanted: tuple[str, ...] | None) -> list[Any]:
    if wanted is None:
        return list(configs)
    keys = [w.lower() for w in wanted]
    return [c for c in configs if any(k in gtsam_label(c).lower() for k in keys)]


def _bench_gtsam(
    dataset: Dataset, config: BenchConfig, say: Progress, notes: list[str]
) -> tuple[list[MethodBench], list[Any]]:
    try:
        import slam_gtsam
    except ImportError as exc:
        notes.append(f"GTSAM not measured: {exc}")
        return [], []
    if not hasattr(slam_gtsam, "configurations"):
        notes.append("GTSAM not measured: slam_gtsam has no configurations()")
        return [], []
    configs = _select_gtsam(
        _default_gtsam(slam_gtsam.configurations(dataset.model), dataset.model, config),
        config.gtsam_configs,
    )
    if config.gtsam_configs is not None and not configs:
        notes.append(f"no GTSAM configuration matches {', '.join(config.gtsam_configs)}")
    rows = []
    for gcfg in configs:
        label = gtsam_label(gcfg)
        say(f"{dataset.name}: GTSAM {label} x{config.repeats}")
        try:
            for _ in range(config.warmup):
                slam_gtsam.solve(dataset, gcfg)
            results = [
                time_call(functools.partial(slam_gtsam.solve, dataset, gcfg))[1]
                for _ in range(config.repeats)
            ]
        except (RuntimeError, ValueError) as exc:  # GtsamError, DatasetError
            reason = " ".join(str(exc).split()) or type(exc).__name__
            notes.append(f"GTSAM {label} failed: {reason}")
            rows.append(MethodBench("gtsam", label, _gtsam_ordering(gcfg), skipped=reason))
            continue
        timings = [dict(r.timings) for r in results]
        result = results[-1]
        rows.append(
            MethodBench(
                "gtsam",
                label,
                _gtsam_ordering(gcfg),
                # slam_gtsam's own total: after it, solve() re-eliminates once to count the
                # factor's non-zeros for iterative optimizers, which is not GTSAM's work.
                time=TimingStats.of(t["total"] for t in timings),
                phases=phase_stats(timings),
                factor=_gtsam_factor(gcfg),
                factor_nnz=result.factor_nnz,
                iterations=result.iterations,
                cost=result.cost,
            )
        )
    return rows, configs


def _default_gtsam(configs: Sequence[Any], model: str, config: BenchConfig) -> list[Any]:
    """Without a selection: for the linear model the direct solves only (ordering × linear
    solver; the iterative optimizers only repeat them), for bearing-range every optimizer."""
    if config.gtsam_configs is not None or model != "linear":
        return list(configs)
    return [c for c in configs if getattr(c, "optimizer", None) == "direct"]


def _gtsam_ordering(gcfg: Any) -> str:
    return str(getattr(gcfg, "ordering", "-")).upper()


def _gtsam_factor(gcfg: Any) -> str:
    """GTSAM's conditionals hold ``[R S]`` blocks: upper triangular whether they come from
    Cholesky or QR."""
    return "R"


def _gtsam_dataset_phases(rows: Sequence[MethodBench]) -> dict[str, TimingStats]:
    """Graph build and linearize times: pooled over every GTSAM configuration measured."""
    out = {}
    for phase in ("build", "linearize"):
        samples = [s for r in rows if phase in r.phases for s in r.phases[phase].samples]
        if samples:
            out[f"gtsam_{phase}"] = TimingStats.of(samples)
    return out


# --------------------------------------------------------------------------------------
# End to end
# --------------------------------------------------------------------------------------


def _fastest(rows: Sequence[MethodBench], ordering: str | None = None) -> MethodBench | None:
    measured = [r for r in rows if r.time is not None]
    if ordering is not None:
        measured = [r for r in measured if r.ordering.upper() == ordering.upper()]
    return min(measured, key=lambda r: r.time.median, default=None)  # type: ignore[union-attr]


def _resolve(selectors: Sequence[str], rows: Sequence[MethodBench]) -> list[str]:
    chosen: list[str] = []
    for sel in selectors:
        if sel == FASTEST or sel.startswith(FASTEST + ":"):
            ordering = sel.split(":", 1)[1] if ":" in sel else None
            row = _fastest(rows, ordering)
            name = row.method if row is not None else None
        else:
            name = next((r.method for r in rows if r.method == sel and r.time is not None), None)
        if name is not None and name not in chosen:
            chosen.append(name)
    return chosen


def _end_to_end(
    dataset: Dataset,
    path: Path | None,
    native_rows: Sequence[MethodBench],
    gtsam_rows: Sequence[MethodBench],
    gtsam_configs: Sequence[Any],
    config: BenchConfig,
    say: Progress,
) -> tuple[EndToEnd, ...]:
    model = dataset.model
    get = (lambda: load(path, model)) if path is not None else (lambda: dataset)

    def native_run(method: str) -> Callable[[], Any]:
        if model == "linear":
            return lambda: solve(*build_linear_system(get()), method)
        from native.solvers.gauss_newton import gauss_newton

        return lambda: gauss_newton(get(), method=method)

    def gtsam_run(gcfg: Any) -> Callable[[], float]:
        import slam_gtsam

        def run() -> float:
            t0 = time.perf_counter()
            ds = get()
            t_load = time.perf_counter() - t0
            # slam_gtsam's total covers graph build -> linearize -> optimize; it stops before
            # the extra elimination that only counts non-zeros.
            return t_load + slam_gtsam.solve(ds, gcfg).timings["total"]

        return run

    def native_timed(fn: Callable[[], Any]) -> Callable[[], float]:
        def run() -> float:
            seconds, _ = time_call(fn)
            return seconds

        return run

    runs: list[tuple[str, str, Callable[[], float]]] = [
        ("native", m, native_timed(native_run(m)))
        for m in _resolve(config.end_to_end_native, native_rows)
    ]
    by_label = {gtsam_label(c): c for c in gtsam_configs}
    runs += [
        ("gtsam", label, gtsam_run(by_label[label]))
        for label in _resolve(config.end_to_end_gtsam, gtsam_rows)
    ]
    if not runs:
        return ()
    say(f"{dataset.name}: end to end ({', '.join(f'{b} {m}' for b, m, _ in runs)}) interleaved")
    for _ in range(config.warmup):
        for _b, _m, fn in runs:
            fn()
    samples: list[list[float]] = [[] for _ in runs]
    for _ in range(config.repeats):
        for k, (_b, _m, fn) in enumerate(runs):
            gc.collect()
            samples[k].append(fn())
    return tuple(
        EndToEnd(backend, method, TimingStats.of(s))
        for (backend, method, _fn), s in zip(runs, samples, strict=True)
    )


def stderr_progress(start: float | None = None) -> Progress:
    """A `Progress` that prints ``[  12.3 s] line`` on stderr."""
    t0 = time.perf_counter() if start is None else start

    def say(line: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {line}", file=sys.stderr, flush=True)

    return say
