"""`assert_optimal`: `verify` for a user's own tests (pytest), raising on a non-optimal estimate."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from native.schema.dataset import Dataset
from native.schema.pose_graph import PoseGraph

from .options import VerifyOptions
from .report import VerifyReport


def assert_optimal(
    problem: str | Path | PoseGraph | Dataset,
    estimate: Any,
    **options: Any,
) -> VerifyReport:
    """Assert that ``estimate`` is optimal for ``problem``; returns the report.

    Parameters
    ----------
    problem : path, PoseGraph or Dataset
        The problem (a path is read as ``slam-xcheck verify`` reads it).
    estimate : path, PoseGraphEstimate, (poses, landmarks), poses array, or state x
        For a pose graph: an estimate file, a `PoseGraphEstimate`, poses (n_poses, 3) or
        ``(poses, landmarks (n_landmarks, 2))``, in the problem's order. For a course
        dataset: an estimate file or ``x`` (n_cols,).
    **options
        Fields of `VerifyOptions` (``convention='g2o'``, ``align='se2'``, ...).

    Raises
    ------
    TypeError
        ``problem`` or ``estimate`` is of a kind this does not take (named in the message),
        or an unknown option.
    AssertionError
        The verdict is not optimal; the message is the whole report.
    """
    from .arguments import estimate_report

    try:
        opts = VerifyOptions(**options)
    except TypeError as exc:
        raise TypeError(f"assert_optimal: {exc}") from None
    report = estimate_report(problem, estimate, opts)
    if not report.optimal:
        raise AssertionError(report.pretty_str())
    return report
