"""Unconstrained variables and GTSAM's exceptions, as one-line errors naming the variable.

GTSAM does not complain about a variable that no factor touches: an optimizer silently
returns its initial value, and `gtsam.Marginals` then fails with an ``IndexError``.
`check_constrained` finds such variables before any solve. GTSAM's C++ exceptions reach
Python as multi-paragraph ``RuntimeError``s (``Indeterminate linear system detected while
working near variable 107 (Symbol: 107) ...``); `gtsam_errors` turns them into `GtsamError`
with one line naming the pose or landmark.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager

import gtsam
import numpy as np

from native.schema import Dataset, DatasetError

from .keys import key_name, n_keys

_NEAR_VARIABLE = re.compile(r"variable\s+(\d+)")


class GtsamError(RuntimeError):
    """GTSAM failed on a dataset; the message is one line naming the variable if known."""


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
    """Re-raise GTSAM's ``RuntimeError``s inside the block as one-line `GtsamError`s.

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
        raise GtsamError(describe(exc, dataset, action)) from None


def describe(exc: BaseException, dataset: Dataset, action: str) -> str:
    """One-line description of a GTSAM exception, naming the variable it mentions."""
    text = " ".join(str(exc).split())
    match = _NEAR_VARIABLE.search(text)
    where = ""
    if match:
        where = " near " + key_name(int(match.group(1)), dataset.layout, dataset.landmark_ids)
    if "ndeterminant" in text or "ndeterminate" in text:
        return (
            f"{dataset.name}: GTSAM {action}: indeterminant linear system{where} "
            "(an unconstrained or nearly unconstrained variable)"
        )
    first = text.split(". ")[0][:200] or type(exc).__name__
    return f"{dataset.name}: GTSAM {action}{where}: {first}"
