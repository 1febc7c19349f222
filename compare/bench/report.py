"""The bench's configuration and results, and their JSON document.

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

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from native.timing import TimingStats

from .machine import DEFAULT_BLAS_THREADS, MachineInfo
from .render import render

SCHEMA = "slam-xcheck.bench/1"
"""Version tag of the JSON document."""

FASTEST = "fastest"
"""End-to-end selector: the method (or configuration) with the smallest median solve time;
``fastest:METIS`` restricts GTSAM's choice to one ordering."""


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
                out.extend(f"  {m.method:<{width}}  {m.time.mean:.6f}" for m in measured if m.time)
                out.append("")
        return "\n".join(out).rstrip() + "\n"

    def text(self) -> str:
        """Everything as plain text: header, per-dataset tables, fill-in, end to end."""
        return render(self, markdown=False)

    def markdown(self) -> str:
        """Everything as Markdown (tables and the fill-in explanation)."""
        return render(self, markdown=True)


def _json_float(v: float | None) -> float | None:
    if v is None:
        return None
    return float(v) if np.isfinite(v) else None
