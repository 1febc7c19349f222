"""The issue's limits, checked against a `ScalingReport`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .model import Run, ScalingReport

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


def report_targets(report: ScalingReport) -> list[dict[str, Any]]:
    """Every target of the ladder with its value, limit and verdict (`ScalingReport.targets`)."""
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
