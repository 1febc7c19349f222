"""Wire format between the parent and the homework worker.

Requests and replies are one JSON object per line on a pair of pipes; arrays travel in
``.npz`` files that the writer names in the message. The parent reads replies with
``json.loads`` and ``numpy.load(..., allow_pickle=False)`` only, so nothing the student's
code returns is ever unpickled in the parent.

A returned Python value is *encoded* into a JSON ``meta`` tree plus named arrays::

    {"kind": "array", "key": "v0", "type": "numpy.ndarray"}
    {"kind": "sparse", "key": "v0", "shape": [M, N], "type": "scipy.sparse._csr.csr_matrix"}
        arrays v0.row, v0.col, v0.data (COO triplets, duplicates kept)
    {"kind": "superlu", "key": "v0", "type": "scipy.sparse.linalg.SuperLU"}
        arrays v0.perm_r, v0.perm_c and sparse parts v0.L, v0.U
    {"kind": "scalar", "value": 1.5, "type": "float"}
    {"kind": "none"}
    {"kind": "tuple", "items": [meta, ...], "type": "tuple"}
    {"kind": "opaque", "type": "...", "repr": "..."}

This module imports only the standard library, numpy and (lazily) scipy: the worker loads
it before any student code.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_REPR = 200
"""Characters of ``repr`` kept for a value the format cannot carry."""

DENSE_AS_SPARSE = 1_000_000
"""A 2-D array with more entries than this travels as its non-zeros (a dense course ``A``
of 2d_linear is 1.9 GB, its non-zeros 6 MB); the parent receives a sparse matrix and the
type name still says ``numpy.ndarray``."""


@dataclass(frozen=True)
class SuperLUParts:
    """The parts of a ``scipy.sparse.linalg.SuperLU`` object: ``Pr A Pc = L U``."""

    L: Any
    """Unit lower-triangular factor, scipy sparse (N, N)."""
    U: Any
    """Upper-triangular factor, scipy sparse (N, N)."""
    perm_r: np.ndarray
    """Row permutation as SuperLU reports it (``Pr[perm_r, arange] = 1``), shape (N,)."""
    perm_c: np.ndarray
    """Column permutation (``Pc[arange, perm_c] = 1``), shape (N,)."""


@dataclass(frozen=True)
class Opaque:
    """A returned object the wire format cannot carry: its type and a short repr."""

    type_name: str
    """Fully qualified type name."""
    text: str
    """Truncated ``repr``."""


def type_name(value: Any) -> str:
    """``module.qualname`` of a value's type (``numpy.ndarray``)."""
    t = type(value)
    mod = t.__module__
    return t.__qualname__ if mod == "builtins" else f"{mod}.{t.__qualname__}"


def _is_sparse(value: Any) -> bool:
    try:
        import scipy.sparse as sp
    except ImportError:  # pragma: no cover - scipy is a dependency
        return False
    return bool(sp.issparse(value))


def encode(value: Any, arrays: dict[str, np.ndarray], key: str) -> dict[str, Any]:
    """Encode ``value``; arrays go into ``arrays`` under names starting with ``key``."""
    tname = type_name(value)
    if value is None:
        return {"kind": "none", "type": tname}
    if _is_sparse(value):
        coo = value.tocoo()
        arrays[f"{key}.row"] = np.asarray(coo.row, dtype=np.int64)
        arrays[f"{key}.col"] = np.asarray(coo.col, dtype=np.int64)
        arrays[f"{key}.data"] = np.asarray(coo.data)
        return {"kind": "sparse", "key": key, "shape": list(map(int, value.shape)), "type": tname}
    if all(hasattr(value, a) for a in ("L", "U", "perm_r", "perm_c", "solve")):
        arrays[f"{key}.perm_r"] = np.asarray(value.perm_r, dtype=np.int64)
        arrays[f"{key}.perm_c"] = np.asarray(value.perm_c, dtype=np.int64)
        return {
            "kind": "superlu",
            "key": key,
            "type": tname,
            "L": encode(value.L, arrays, f"{key}.L"),
            "U": encode(value.U, arrays, f"{key}.U"),
        }
    if isinstance(value, (bool, int, float, np.bool_, np.integer, np.floating)):
        return {
            "kind": "scalar",
            "value": value.item() if hasattr(value, "item") else value,
            "type": tname,
        }
    if isinstance(value, np.ndarray) or type(value).__module__.startswith("numpy"):
        arr = np.asarray(value)
        if arr.ndim == 2 and arr.size > DENSE_AS_SPARSE and arr.dtype.kind in "biuf":
            rows, cols = np.nonzero(arr)  # a dense A: ship its non-zeros only
            arrays[f"{key}.row"] = rows.astype(np.int64)
            arrays[f"{key}.col"] = cols.astype(np.int64)
            arrays[f"{key}.data"] = arr[rows, cols].astype(float)
            return {"kind": "sparse", "key": key, "shape": list(arr.shape), "type": tname}
        if arr.dtype.kind in "biufc":
            arrays[key] = np.array(arr)
            return {"kind": "array", "key": key, "type": tname}
    if isinstance(value, (tuple, list)):
        items = [encode(v, arrays, f"{key}.{i}") for i, v in enumerate(value)]
        return {"kind": "tuple", "items": items, "type": tname}
    return {"kind": "opaque", "type": tname, "repr": repr(value)[:MAX_REPR]}


def decode(meta: dict[str, Any], arrays: Any) -> Any:
    """Inverse of `encode` on the parent side: ndarray, scipy ``csr_array``, `SuperLUParts`,
    Python scalar, None, tuple or `Opaque`."""
    kind = meta["kind"]
    if kind == "none":
        return None
    if kind == "scalar":
        return meta["value"]
    if kind == "array":
        return np.asarray(arrays[meta["key"]])
    if kind == "sparse":
        import scipy.sparse as sp

        k = meta["key"]
        shape = tuple(meta["shape"])
        coo = sp.coo_array(
            (arrays[f"{k}.data"], (arrays[f"{k}.row"], arrays[f"{k}.col"])), shape=shape
        )
        return coo.tocsr()
    if kind == "superlu":
        k = meta["key"]
        return SuperLUParts(
            L=decode(meta["L"], arrays),
            U=decode(meta["U"], arrays),
            perm_r=np.asarray(arrays[f"{k}.perm_r"]),
            perm_c=np.asarray(arrays[f"{k}.perm_c"]),
        )
    if kind == "tuple":
        return tuple(decode(m, arrays) for m in meta["items"])
    return Opaque(meta.get("type", "?"), meta.get("repr", ""))


def types_of(meta: dict[str, Any]) -> Any:
    """The type names in a meta tree, nested like the value (a tuple's become a tuple)."""
    if meta["kind"] == "tuple":
        return tuple(types_of(m) for m in meta["items"])
    return meta.get("type", "NoneType")


def dumps(message: dict[str, Any]) -> bytes:
    """One protocol line."""
    return (json.dumps(message, allow_nan=True) + "\n").encode()


def loads(line: bytes) -> dict[str, Any]:
    """Parse one protocol line."""
    out = json.loads(line.decode())
    if not isinstance(out, dict):
        raise ValueError("protocol line is not a JSON object")
    return out
