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

JSON document (`BenchReport.to_json_dict`; every time in seconds, every size a count)::

    schema              "slam-xcheck.bench/1"
    machine             compare.bench.machine.MachineInfo.to_json_dict(): cpu_model, logical_cores,
                        usable_cores, memory_total_bytes, load_average, platform, python,
                        versions {dist: version|null}, blas [{library, blas, path, threads,
                        source}], blas_thread_limit, environment {var: value}
    config              repeats, warmup, methods, gtsam_configs, model, blas_threads
    datasets[]          one per input:
      name, path, model, n_poses, n_landmarks, n_observations, n_measurements
                        (odometry + observations), n_rows (M), n_cols (N), nnz_A,
                        nnz_information (nnz of triu(AᵀA): the fill-in baseline)
      phases            {load, native_build}: stats (see below)
      native[]          one per native method:
        backend "native", method, ordering (what orders the factor), factor ("U" of LU,
        "R" of QR, "L" of Cholesky, null), factor_nnz, time (stats of the whole solve),
        phases {name: stats} (native: normal_equations, factorize, solve; bearing-range:
        the Gauss-Newton timings), iterations, cost, skipped (null, or why not measured)
      gtsam[]           same fields, one per GTSAM configuration; phases are slam_gtsam's
                        (build, linearize, ordering, eliminate, total, ...); ordering and
                        method as slam_gtsam labels them
      fill_in[]         {backend, method, ordering, factor, factor_nnz, fill_ratio
                        (factor_nnz / nnz_information), configurations (every method or
                        GTSAM configuration with this ordering and factor size)}
      end_to_end[]      {backend, method, time: stats}: load → build → solve
      ratios[]          {native, gtsam, ratio}: GTSAM's median end-to-end time over
                        native's (>1: native is faster)
      notes[]           remarks (skipped methods, the COLAMD explanation with its numbers)

    stats = {median, min, max, mean, repeats, samples[]}
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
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

from .machine import DEFAULT_BLAS_THREADS, MachineInfo, machine_info, pinned_blas_threads

SCHEMA = "slam-xcheck.bench/1"
"""Version tag of the JSON document."""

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

FASTEST = "fastest"
"""End-to-end selector: the method (or configuration) with the smallest median solve time;
``fastest:METIS`` restricts GTSAM's choice to one ordering."""


# --------------------------------------------------------------------------------------
# Configuration and results
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BenchConfig:
    """What `run_bench` measures and how often."""

    repeats: int = 5
    """Timed runs of everything (the course used 5-10); stats are over these."""
    warmup: int = 1
    """Untimed runs before the timed ones (first calls pay for lazy imports and caches)."""
    methods: tuple[str, ...] | None = None
    """Native methods to time; None: every available one (`native.available_methods`)."""
    gtsam_configs: tuple[str, ...] | None = None
    """GTSAM configuration labels to time (as `slam_gtsam.configurations` names them, or a
    substring such as ``metis``); None: every configuration for the dataset's model."""
    model: str | None = None
    """Measurement model for files that do not say (``--model``); None: from the file."""
    blas_threads: int | None = DEFAULT_BLAS_THREADS
    """BLAS/OpenMP thread limit while timing (see `compare.bench.machine.DEFAULT_BLAS_THREADS`);
    None leaves the libraries' defaults."""
    end_to_end_native: tuple[str, ...] = (FASTEST, "lu_colamd")
    """Native methods timed end to end (``fastest`` = least median solve time)."""
    end_to_end_gtsam: tuple[str, ...] = (FASTEST, "fastest:METIS")
    """GTSAM configurations timed end to end (``fastest``, ``fastest:<ORDERING>`` or a
    label)."""

    def __post_init__(self) -> None:
        if self.repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {self.repeats}")
        if self.warmup < 0:
            raise ValueError(f"warmup must be >= 0, got {self.warmup}")

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "repeats": self.repeats,
            "warmup": self.warmup,
            "methods": list(self.methods) if self.methods is not None else None,
            "gtsam_configs": list(self.gtsam_configs) if self.gtsam_configs is not None else None,
            "model": self.model,
            "blas_threads": self.blas_threads,
            "end_to_end_native": list(self.end_to_end_native),
            "end_to_end_gtsam": list(self.end_to_end_gtsam),
        }


@dataclass(frozen=True)
class MethodBench:
    """Timings and fill-in of one method (native) or configuration (GTSAM) on one dataset."""

    backend: str
    """``native`` or ``gtsam``."""
    method: str
    """Native method name, or the GTSAM configuration label."""
    ordering: str
    """What decides the elimination order (``SuperLU COLAMD ...``, ``METIS``)."""
    time: TimingStats | None = None
    """Whole solve per repeat; None when skipped."""
    phases: dict[str, TimingStats] = field(default_factory=dict)
    """The solver's own phase split per repeat."""
    factor: str | None = None
    """``U`` (LU), ``R`` (QR), ``L`` (Cholesky), or None (no factor: default, pinv)."""
    factor_nnz: int | None = None
    """Non-zeros of the factor."""
    iterations: int | None = None
    """Linear solves per run (1 for a direct solve; Gauss-Newton iterations otherwise)."""
    cost: float | None = None
    """Final cost Σ‖whitened residual‖² (a sanity check: all methods should agree)."""
    skipped: str | None = None
    """Why the method was not measured, or None."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (see the module docstring)."""
        return {
            "backend": self.backend,
            "method": self.method,
            "ordering": self.ordering,
            "factor": self.factor,
            "factor_nnz": self.factor_nnz,
            "time": self.time.to_json_dict() if self.time is not None else None,
            "phases": {k: v.to_json_dict() for k, v in self.phases.items()},
            "iterations": self.iterations,
            "cost": _json_float(self.cost),
            "skipped": self.skipped,
        }


@dataclass(frozen=True)
class EndToEnd:
    """Load → build → solve, timed as one call."""

    backend: str
    """``native`` or ``gtsam``."""
    method: str
    """Method or configuration label."""
    time: TimingStats
    """Whole pipeline per repeat."""

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {"backend": self.backend, "method": self.method, "time": self.time.to_json_dict()}


@dataclass(frozen=True)
class DatasetBench:
    """Everything measured on one dataset."""

    name: str
    """Dataset name (file stem)."""
    path: str | None
    """File it was loaded from."""
    model: str
    """Measurement model."""
    sizes: dict[str, int]
    """n_poses, n_landmarks, n_observations, n_measurements, n_rows, n_cols, nnz_A,
    nnz_information."""
    phases: dict[str, TimingStats]
    """``load`` and ``native_build``."""
    native: tuple[MethodBench, ...]
    """One per native method."""
    gtsam: tuple[MethodBench, ...]
    """One per GTSAM configuration."""
    end_to_end: tuple[EndToEnd, ...] = ()
    """Whole pipelines, interleaved."""
    notes: tuple[str, ...] = ()
    """Remarks for the reader."""

    def fill_in(self) -> list[dict[str, Any]]:
        """Rows of the fill-in table: every native method with a factor, and one row per
        GTSAM ordering and factor size (its optimizers and linear solvers give the same
        factor pattern, listed under ``configurations``)."""
        base = self.sizes.get("nnz_information") or 0
        rows: list[dict[str, Any]] = []
        seen: dict[tuple[str, str, int], dict[str, Any]] = {}
        for m in (*self.native, *self.gtsam):
            if m.factor_nnz is None:
                continue
            key = (m.backend, m.ordering, m.factor_nnz)
            if m.backend == "gtsam" and key in seen:
                seen[key]["configurations"].append(m.method)
                continue
            row = {
                "backend": m.backend,
                "method": m.method,
                "ordering": m.ordering,
                "factor": m.factor,
                "factor_nnz": m.factor_nnz,
                "fill_ratio": m.factor_nnz / base if base else None,
                "configurations": [m.method],
            }
            seen[key] = row
            rows.append(row)
        return rows

    def ratios(self) -> list[dict[str, Any]]:
        """GTSAM end-to-end median over native's, for every (native, GTSAM) pair."""
        native = [e for e in self.end_to_end if e.backend == "native"]
        gtsam = [e for e in self.end_to_end if e.backend == "gtsam"]
        return [
            {"native": n.method, "gtsam": g.method, "ratio": g.time.median / n.time.median}
            for n in native
            for g in gtsam
        ]

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (see the module docstring)."""
        return {
            "name": self.name,
            "path": self.path,
            "model": self.model,
            **self.sizes,
            "phases": {k: v.to_json_dict() for k, v in self.phases.items()},
            "native": [m.to_json_dict() for m in self.native],
            "gtsam": [m.to_json_dict() for m in self.gtsam],
            "fill_in": self.fill_in(),
            "end_to_end": [e.to_json_dict() for e in self.end_to_end],
            "ratios": self.ratios(),
            "notes": list(self.notes),
        }


@dataclass(frozen=True)
class BenchReport:
    """The result of `run_bench`: machine header, config, one `DatasetBench` per input."""

    machine: MachineInfo
    """Where and with what it ran."""
    config: BenchConfig
    """What was asked."""
    datasets: tuple[DatasetBench, ...]
    """Per dataset."""

    def to_json_dict(self) -> dict[str, Any]:
        """The documented JSON document (see the module docstring)."""
        return {
            "schema": SCHEMA,
            "machine": self.machine.to_json_dict(),
            "config": self.config.to_json_dict(),
            "datasets": [d.to_json_dict() for d in self.datasets],
        }

    def course_table(self) -> str:
        """The course's format: per dataset and backend, method and average time."""
        out = []
        for d in self.datasets:
            for backend, rows in (("native", d.native), ("GTSAM", d.gtsam)):
                measured = [m for m in rows if m.time is not None]
                if not measured:
                    continue
                width = max(len(m.method) for m in measured)
                out.append(f"{d.name}: {backend} (average of {self.config.repeats} runs)")
                out.append(f"  {'method':<{width}}  average time [s]")
                out.extend(f"  {m.method:<{width}}  {m.time.mean:.6f}" for m in measured)
                out.append("")
        return "\n".join(out).rstrip() + "\n"

    def text(self) -> str:
        """Everything as plain text: header, per-dataset tables, fill-in, end to end."""
        return _render(self, markdown=False)

    def markdown(self) -> str:
        """Everything as Markdown (tables and the fill-in explanation)."""
        return _render(self, markdown=True)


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
    notes.extend(_ordering_notes(native_rows))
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
                time_call(lambda gcfg=gcfg: slam_gtsam.solve(dataset, gcfg))[1]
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


# --------------------------------------------------------------------------------------
# Explanations and rendering
# --------------------------------------------------------------------------------------


_SUPERLU_ORDERING = {"lu": "NATURAL", "lu_mmd": "MMD_AT_PLUS_A"}

CLEARLY_FASTER = 0.8
"""The ordering note blames COLAMD's fill for a slowdown only when another SuperLU ordering
is at least 20% faster: repeat-to-repeat noise on this shared VM is ~5-10%."""


def _ordering_notes(rows: Sequence[MethodBench]) -> list[str]:
    """The COLAMD explanation, with this dataset's numbers when they were measured."""
    by = {r.method: r for r in rows if r.factor_nnz is not None and r.time is not None}
    colamd = by.get("lu_colamd")
    if colamd is None:
        return []
    assert colamd.factor_nnz is not None
    assert colamd.time is not None
    others = [by[m] for m in ("lu", "lu_mmd") if m in by]
    parts = [f"{colamd.factor_nnz:,} with COLAMD"]
    parts += [f"{r.factor_nnz:,} with {_SUPERLU_ORDERING[r.method]}" for r in others]
    text = (
        "splu(AᵀA, permc_spec='COLAMD') orders the columns for (AᵀA)ᵀ(AᵀA), not for the "
        f"symmetric AᵀA: nnz(U) = {' vs '.join(parts)}."
    )
    least = min(others, key=lambda r: r.factor_nnz or 0, default=None)
    if least is not None and least.factor_nnz:
        ratio = colamd.factor_nnz / least.factor_nnz
        text += f" COLAMD's U holds {ratio:.2f}x the non-zeros of {least.method}'s."
        faster = [
            r
            for r in others
            if r.time is not None and r.time.median < CLEARLY_FASTER * colamd.time.median
        ]
        if faster and ratio >= 1.5:
            best = min(faster, key=lambda r: r.time.median)  # type: ignore[union-attr]
            assert best.time is not None
            text += (
                " That fill and its flops, not reordering overhead, are why lu_colamd "
                f"({_fmt_s(colamd.time.median)}) is slower than {best.method} "
                f"({_fmt_s(best.time.median)}) here."
            )
        elif ratio >= 1.5:
            text += (
                f" lu_colamd ({_fmt_s(colamd.time.median)}) is still the fastest SuperLU "
                "ordering here: at this size computing the better ordering costs more than "
                "the fill it saves."
            )
    text += (
        " MMD_AT_PLUS_A (lu_mmd) and CHOLMOD's AMD/METIS order for AᵀA itself; SPQR's COLAMD "
        "orders the columns of A, which is right for QR."
    )
    return [text]


def _fmt_s(seconds: float) -> str:
    if seconds >= 100:
        return f"{seconds:.0f} s"
    if seconds >= 1:
        return f"{seconds:.2f} s"
    return f"{seconds * 1e3:.1f} ms"


def _fmt_n(n: int | None) -> str:
    return "-" if n is None else f"{n:,}"


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], markdown: bool) -> list[str]:
    if markdown:
        lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return lines
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return [fmt.format(*headers).rstrip()] + [fmt.format(*r).rstrip() for r in rows]


def _method_rows(rows: Sequence[MethodBench]) -> list[list[str]]:
    out = []
    for m in rows:
        if m.time is None:
            out.append([m.method, "skipped", "", "", "", "", "", m.skipped or ""])
            continue
        phases = ", ".join(
            f"{k} {_fmt_s(v.median)}" for k, v in m.phases.items() if k not in ("total",)
        )
        out.append(
            [
                m.method,
                _fmt_s(m.time.median),
                _fmt_s(m.time.min),
                _fmt_s(m.time.max),
                _fmt_s(m.time.mean),
                _fmt_n(m.factor_nnz),
                "-" if m.iterations is None else str(m.iterations),
                phases,
            ]
        )
    return out


def _render(report: BenchReport, *, markdown: bool) -> str:
    h = (lambda level, s: f"{'#' * level} {s}") if markdown else (lambda _level, s: s)
    lines: list[str] = []
    if markdown:
        lines += [h(2, "Benchmark"), "", "```text", *report.machine.header_lines(), "```", ""]
    else:
        lines += [report.machine.header(), ""]
    headers = ["method", "median", "min", "max", "mean", "nnz factor", "iter", "phases (median)"]
    for d in report.datasets:
        s = d.sizes
        lines.append(
            h(3, f"{d.name}") + f" ({d.model}: {s['n_poses']} poses, {s['n_landmarks']} landmarks, "
            f"{s['n_measurements']:,} measurements; A {s['n_rows']:,} x {s['n_cols']:,}, "
            f"nnz(A) {s['nnz_A']:,}; {report.config.repeats} repeats)"
        )
        if markdown:
            lines.append("")
        build = ", ".join(
            f"{k} {_fmt_s(v.median)} [{_fmt_s(v.min)}, {_fmt_s(v.max)}]"
            for k, v in d.phases.items()
        )
        lines.append(f"build phases (median [min, max]): {build}")
        lines.append("")
        for title, rows in (("native solvers", d.native), ("GTSAM configurations", d.gtsam)):
            if not rows:
                continue
            lines.append(h(4, title) if markdown else f"{title}:")
            if markdown:
                lines.append("")
            lines += _table(headers, _method_rows(rows), markdown)
            lines.append("")
        fill = d.fill_in()
        if fill:
            lines.append(h(4, "fill-in") if markdown else "fill-in (nnz of the triangular factor):")
            if markdown:
                lines.append("")
            base = s["nnz_information"]
            lines += _table(
                ["backend", "method", "ordering", "factor", "nnz", "vs nnz(triu(AᵀA))"],
                [
                    [
                        r["backend"],
                        r["method"]
                        + (
                            f" (and {len(r['configurations']) - 1} more)"
                            if len(r["configurations"]) > 1
                            else ""
                        ),
                        r["ordering"],
                        r["factor"] or "-",
                        _fmt_n(r["factor_nnz"]),
                        f"{r['fill_ratio']:.2f}x" if r["fill_ratio"] is not None else "-",
                    ]
                    for r in fill
                ],
                markdown,
            )
            if markdown:
                lines.append("")
            lines.append(f"(nnz(triu(AᵀA)) = {base:,}: the least a Cholesky-type factor can hold)")
            lines.append("")
        if d.end_to_end:
            lines.append(h(4, "end to end") if markdown else "end to end (load -> build -> solve):")
            if markdown:
                lines.append("")
            lines += _table(
                ["backend", "method", "median", "min", "max"],
                [
                    [
                        e.backend,
                        e.method,
                        _fmt_s(e.time.median),
                        _fmt_s(e.time.min),
                        _fmt_s(e.time.max),
                    ]
                    for e in d.end_to_end
                ],
                markdown,
            )
            if markdown:
                lines.append("")
            bullet = "- " if markdown else ""
            lines += [
                f"{bullet}GTSAM {r['gtsam']} / native {r['native']}: {r['ratio']:.1f}x"
                for r in d.ratios()
            ]
            lines.append("")
        for note in d.notes:
            lines.append(f"{'- ' if markdown else ''}note: {note}")
        if d.notes:
            lines.append("")
    if markdown:
        lines += [h(3, "Course format"), "", "```text", report.course_table().rstrip(), "```"]
    else:
        lines += ["course format:", report.course_table()]
    return "\n".join(lines).rstrip() + "\n"


def _json_float(v: float | None) -> float | None:
    if v is None:
        return None
    return float(v) if np.isfinite(v) else None


def stderr_progress(start: float | None = None) -> Progress:
    """A `Progress` that prints ``[  12.3 s] line`` on stderr."""
    t0 = time.perf_counter() if start is None else start

    def say(line: str) -> None:
        print(f"[{time.perf_counter() - t0:7.1f} s] {line}", file=sys.stderr, flush=True)

    return say
