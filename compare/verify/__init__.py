"""Validate any solver's output: an estimate judged against GTSAM's optimum of the problem.

`verify_files` reads a PROBLEM (anything ``solve`` reads) and an ESTIMATE (a pose-graph
estimate, `native.io.estimates`; or a course state, `native.io.course_state`) and returns a
`VerifyReport` whose verdict is optimal, stationary elsewhere or not converged: the
agreement rule (`compare.checks.agreement`) with the file's rounding as one more resolution
term (`compare.verify.verdict`). `assert_optimal` is the same for a user's own tests.

Modules: `optimality` (the figures at the estimate; the file-rounding term ``|| |A| q ||``),
`verdict` (the rule's rows), `differences` (gauge and per-variable differences, for people),
`pose_graph` and `course` (the two problem kinds),
`ground_truth` (ATE/RPE), `report`, `output` (``solve --output``), `assertion`
(`assert_optimal`). The public names load on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from native.lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "ALIGNS": (".differences", "ALIGNS"),
    "VERDICTS": (".verdict", "VERDICTS"),
    "PoseGraphEstimate": ("native.schema.pose_graph", "PoseGraphEstimate"),
    "Rule": (".verdict", "Rule"),
    "Verdict": (".verdict", "Verdict"),
    "VerifyOptions": (".options", "VerifyOptions"),
    "VerifyReport": (".report", "VerifyReport"),
    "assert_optimal": (".assertion", "assert_optimal"),
    "load_problem": (".options", "load_problem"),
    "verify_files": (".files", "verify_files"),
}
"""Public name -> (module, attribute), imported on first use: ``solve --output`` and the
parsers reach `compare.verify.output` without loading GTSAM."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
    from native.schema.pose_graph import PoseGraphEstimate as PoseGraphEstimate

    from .assertion import assert_optimal as assert_optimal
    from .differences import ALIGNS as ALIGNS
    from .files import verify_files as verify_files
    from .options import VerifyOptions as VerifyOptions
    from .options import load_problem as load_problem
    from .report import VerifyReport as VerifyReport
    from .verdict import VERDICTS as VERDICTS
    from .verdict import Rule as Rule
    from .verdict import Verdict as Verdict
