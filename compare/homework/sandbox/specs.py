"""How arguments travel to the child: per-item values, stashed values, arrays, scalars."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Item:
    """A per-item argument of a map call: item ``k`` gets ``values[k]``."""

    values: np.ndarray
    """Stacked per-item values, shape (K, ...); integer arrays arrive as Python ints."""


@dataclass(frozen=True)
class Stash:
    """A value the child kept from an earlier call, or one element of it."""

    name: str
    """The ``keep=`` name of the earlier call."""
    part: int | None = None
    """Index into a returned tuple (``0`` for ``A`` of ``(A, b)``), or None for all of it."""


def spec(value: Any, arrays: dict[str, np.ndarray], key: str) -> dict[str, Any]:
    """The request's description of one argument ``value``, its arrays added to ``arrays``
    under names starting with ``key`` (`compare.homework.sandbox.child.worker.Worker.resolve`
    reads it back); TypeError for a value that cannot travel."""
    import scipy.sparse as sp

    if isinstance(value, Item):
        arrays[key] = np.asarray(value.values)
        return {"item": key}
    if isinstance(value, Stash):
        return {"stash": value.name, "part": value.part}
    if sp.issparse(value):
        csr = sp.csr_array(value)
        csr.sum_duplicates()
        arrays[f"{key}.data"] = csr.data
        arrays[f"{key}.indices"] = csr.indices
        arrays[f"{key}.indptr"] = csr.indptr
        arrays[f"{key}.shape"] = np.asarray(csr.shape, dtype=np.int64)
        return {"csr": key}
    if isinstance(value, np.ndarray):
        arrays[key] = value
        return {"array": key}
    if isinstance(value, (np.integer, np.floating)):
        return {"value": value.item()}
    if value is None or isinstance(value, (bool, int, float, str)):
        return {"value": value}
    raise TypeError(f"cannot send a {type(value).__name__} to the worker")
