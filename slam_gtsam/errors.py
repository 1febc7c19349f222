"""Unconstrained variables and GTSAM's exceptions, as one-line errors naming the variable.

GTSAM does not complain about a variable that no factor touches: an optimizer silently
returns its initial value, and `gtsam.Marginals` then fails with an ``IndexError``.
`check_constrained` finds such variables before any solve. GTSAM's C++ exceptions reach
Python as multi-paragraph ``RuntimeError``s whose first line is empty (``\\nIndeterminate
linear system detected while working near variable\\n107 (Symbol: 107). ...``);
`gtsam_errors` (course datasets) and `pose_graph_errors` (pose graphs, keys as the file's
vertex ids) turn them into `GtsamError` with one line naming the pose or landmark, and an
indeterminant system into `IndeterminantSystem` (valid input the method cannot solve).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager

import gtsam
import numpy as np

from native.schema import Dataset, DatasetError, PoseGraph

from .keys import key_name, n_keys

_NEAR_VARIABLE = re.compile(r"variable\s+(\d+)")


class GtsamError(RuntimeError):
    """GTSAM failed on a dataset; the message is one line naming the variable if known."""


class IndeterminantSystem(GtsamError):
    """GTSAM's ``IndeterminantLinearSystemException`` on a dataset or graph that passed
    validation: valid input the method cannot solve (Gauss-Newton from a poor start, or a
    system too ill-conditioned for Cholesky); the message names the step and ``--lm``."""


def check_constrained(dataset: Dataset, graph: gtsam.NonlinearFactorGraph | None = None) -> None:
    """Raise `DatasetError` if some pose or landmark has no factor.

    Parameters
    ----------
    dataset : Dataset
        Its layout says which keys must exist (``0 .. n_poses + n_landmarks - 1``).
    graph : gtsam.NonlinearFactorGraph, optional
        The graph to check; without it the dataset's observation table is checked (every
        landmark observed; poses are always held by the prior and the odometry chain).

    Raises
    ------
    DatasetError
        One line naming the first unconstrained variables.
    """
    layout = dataset.layout
    if graph is None:
        seen = np.zeros(n_keys(layout), dtype=bool)
        seen[: layout.n_poses] = True
        seen[layout.n_poses + np.asarray(dataset.landmark_idx, dtype=np.int64)] = True
    else:
        keys = np.asarray(graph.keyVector(), dtype=np.int64)
        keys = keys[(keys >= 0) & (keys < n_keys(layout))]
        seen = np.zeros(n_keys(layout), dtype=bool)
        seen[keys] = True
    missing = np.flatnonzero(~seen)
    if missing.size == 0:
        return
    names = ", ".join(key_name(k, layout, dataset.landmark_ids) for k in missing[:5])
    more = f" and {missing.size - 5} more" if missing.size > 5 else ""
    raise DatasetError(
        f"{dataset.name}: {names}{more} has no factor (never observed): GTSAM would leave it "
        "at its initial value and Marginals would fail; drop it (--drop-unobserved)"
    )


@contextmanager
def gtsam_errors(dataset: Dataset, action: str) -> Iterator[None]:
    """Re-raise GTSAM's ``RuntimeError``s inside the block as one-line `GtsamError`s
    (`IndeterminantSystem` for an indeterminant linear system).

    Parameters
    ----------
    dataset : Dataset
        For naming the variable GTSAM mentions.
    action : str
        What was being done (``Gauss-Newton``, ``eliminating``), for the message.
    """
    try:
        yield
    except RuntimeError as exc:
        if isinstance(exc, GtsamError):
            raise
        raise _error(exc, describe(exc, dataset, action)) from None


@contextmanager
def pose_graph_errors(graph: PoseGraph, action: str) -> Iterator[None]:
    """`gtsam_errors` for a pose graph: the variable named by the file's vertex id."""
    try:
        yield
    except RuntimeError as exc:
        if isinstance(exc, GtsamError):
            raise
        raise _error(exc, describe_pose_graph(exc, graph, action)) from None


def _error(exc: RuntimeError, message: str) -> GtsamError:
    return IndeterminantSystem(message) if _indeterminant(first_line(exc)) else GtsamError(message)


def first_line(exc: BaseException) -> str:
    """The first non-empty line of ``exc``'s message (GTSAM's begin with a newline), with the
    sentence that continues on the next lines joined (``... near variable\\n8 (Symbol:
    8).``); the exception's type when it has no message."""
    paragraphs = [p for p in str(exc).split("\n\n") if p.strip()]
    if not paragraphs:
        return type(exc).__name__
    return " ".join(paragraphs[0].split())[:300]


def _indeterminant(text: str) -> bool:
    return "ndeterminant" in text or "ndeterminate" in text


def _variable(text: str) -> int | None:
    match = _NEAR_VARIABLE.search(text)
    return None if match is None else int(match.group(1))


def describe(exc: BaseException, dataset: Dataset, action: str) -> str:
    """One-line description of a GTSAM exception, naming the variable it mentions."""
    text = first_line(exc)
    key = _variable(text)
    where = "" if key is None else " near " + key_name(key, dataset.layout, dataset.landmark_ids)
    if _indeterminant(text):
        return (
            f"{dataset.name}: GTSAM {action}: indeterminant linear system{where} "
            "(an unconstrained or nearly unconstrained variable)"
        )
    return f"{dataset.name}: GTSAM {action}{where}: {text.split('. ')[0]}"


def pose_graph_key_name(graph: PoseGraph, key: int) -> str:
    """``vertex 17 (pose)`` / ``vertex 3 (landmark)``: a GTSAM key of `slam_gtsam.pose_graph`
    as the file's id."""
    if 0 <= key < graph.n_poses:
        return f"pose vertex {int(graph.pose_ids[key])}"
    j = key - graph.n_poses
    if 0 <= j < graph.n_landmarks:
        return f"landmark {int(graph.landmark_ids[j])}"
    return f"GTSAM key {key}"


def describe_pose_graph(exc: BaseException, graph: PoseGraph, action: str) -> str:
    """One line for a GTSAM exception on a pose graph: what GTSAM said (its first line), the
    variable as the file's id, and for an indeterminant system what to try."""
    text = first_line(exc)
    key = _variable(text)
    where = "" if key is None else f" near {pose_graph_key_name(graph, key)}"
    if _indeterminant(text):
        return (
            f"{graph.name}: GTSAM {action}: indeterminant linear system{where}: the graph is "
            "valid, but its linearized system is singular or too ill-conditioned for Cholesky "
            "(Gauss-Newton far from the optimum, or information matrices spanning too many "
            "orders of magnitude); Levenberg-Marquardt (--lm) damps it"
        )
    return f"{graph.name}: GTSAM {action}{where}: {text.split('. ')[0]}"
