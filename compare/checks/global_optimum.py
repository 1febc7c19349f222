"""The ``global`` row of a pose-graph comparison: the certificate of native's optimum.

Both backends start from the same point; when that point lies in the basin of a local
minimum, both converge to it and agree. The row asks `compare.certify` whether the common
optimum is the global one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from native.pose_graph.factors import Convention
from native.schema.pose_graph import PoseGraph, PoseGraphEstimate

if TYPE_CHECKING:
    from ..certify.run import CertifyReport
    from .pose_graph import PoseGraphCheck


def global_check(
    graph: PoseGraph, runs: Sequence[PoseGraphEstimate], convention: Convention
) -> tuple[PoseGraphCheck, CertifyReport | None]:
    """The ``global`` row: is the first converged native run the global optimum?

    `compare.certify.certify_estimate` on it: ``lambda_min`` of its own certificate (its
    relaxed basin's) against ``-eta`` (judged: a local minimum both backends agree on fails
    here, with the lower chi2 the escape found). Not applicable (bearing-range factors) or
    no converged run: a row shown, not judged, saying why. Returns the row and the
    certificate's report (None where there is none).
    """
    from ..certify import not_applicable
    from ..certify.report import verdict_line
    from ..certify.run import CertifyConfig, certify_estimate
    from .pose_graph import PoseGraphCheck

    reason = not_applicable(graph)
    run = next((r for r in runs if r.converged), None)
    if reason is not None or run is None:
        why = reason if reason is not None else "no native run converged"
        return PoseGraphCheck("certificate", "global", math.nan, math.nan, True, why, False), None
    report = certify_estimate(
        graph, run.poses, run.landmarks, CertifyConfig(convention=convention), label=run.label
    )
    c = report.certificate  # the estimate's own: negative lambda_min where it is refused
    passed = report.exit_code == 0
    row = PoseGraphCheck(run.label, "global", c.lambda_min, c.eta, passed, verdict_line(report))
    return row, report


def append_global(
    graph: PoseGraph,
    runs: Sequence[PoseGraphEstimate],
    convention: Convention,
    timings: dict[str, float],
    checks: list[PoseGraphCheck],
    certify: bool | None,
    own: bool,
) -> CertifyReport | None:
    """Append the ``global`` row to ``checks`` when asked (``certify``; None: when native's
    side is its own, ``own``), its seconds to ``timings['certificate']``; its report."""
    if not (own if certify is None else certify):
        return None
    t0 = time.perf_counter()
    row, report = global_check(graph, runs, convention)
    timings["certificate"] = time.perf_counter() - t0
    checks.append(row)
    return report
