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

The worker is the student's process, so nothing it sends is trusted: the parent reads a
reply line of at most `MAX_REPLY_BYTES`, parses it, and refuses a tree deeper than
`MAX_DEPTH` or with more than `MAX_NODES` values (`check_tree`) before looking inside; the
arrays are read with size limits (`REPLY_LIMITS`). `encode` keeps an honest reply within
those bounds: a list of more than `MAX_ITEMS` numbers travels as an array, anything larger
or deeper as `Opaque`.
"""

from __future__ import annotations

import json
import reprlib
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

MAX_REPR = 200
"""Characters of ``repr`` kept for a value the format cannot carry."""

MAX_ITEMS = 64
"""Items of a returned tuple or list sent one by one (the course returns 2-4); a longer
numeric sequence is sent as one array, any other as `Opaque`."""

MAX_DEPTH = 16
"""Nesting of a reply's JSON tree the parent accepts (a tuple in a tuple: 4 levels)."""

MAX_NODES = 20_000
"""Values (objects, lists, scalars) in one reply the parent accepts."""

MAX_REPLY_BYTES = 8 * 2**20
"""Length of one reply line the parent reads [bytes]; arrays travel in files."""


class ProtocolError(ValueError):
    """A reply the parent refuses to look inside (one line)."""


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


def encode(value: Any, arrays: dict[str, np.ndarray], key: str, depth: int = 0) -> dict[str, Any]:
    """Encode ``value``; arrays go into ``arrays`` under names starting with ``key``.
    ``depth``: tuples this one is nested in."""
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
            "L": encode(value.L, arrays, f"{key}.L", depth + 1),
            "U": encode(value.U, arrays, f"{key}.U", depth + 1),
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
    if isinstance(value, (tuple, list)) and depth < MAX_DEPTH // 4:
        if len(value) <= MAX_ITEMS:
            items = [encode(v, arrays, f"{key}.{i}", depth + 1) for i, v in enumerate(value)]
            return {"kind": "tuple", "items": items, "type": tname}
        try:
            long: np.ndarray | None = np.asarray(value)
        except (ValueError, TypeError, RecursionError, MemoryError):
            long = None
        if long is not None and long.dtype.kind in "biuf":
            arrays[key] = long
            return {"kind": "array", "key": key, "type": tname}
    return {"kind": "opaque", "type": tname, "repr": _short_repr(value)}


def _short_repr(value: Any) -> str:
    """A ``repr`` bounded in length however large or deep the value is."""
    try:
        text = _REPR.repr(value)
    except Exception:  # the student's own __repr__ may raise anything
        text = f"<{type_name(value)}>"
    return text[:MAX_REPR]


_REPR = reprlib.Repr()
_REPR.maxlevel = 3
_REPR.maxother = MAX_REPR
_REPR.maxstring = MAX_REPR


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
    """Parse one protocol line (`ProtocolError` for anything but a JSON object)."""
    try:
        out = json.loads(line.decode())
    except RecursionError:
        raise ProtocolError("the reply is nested too deeply to parse") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"the reply is not JSON ({exc})") from None
    if not isinstance(out, dict):
        raise ProtocolError("the reply is not a JSON object")
    return out


def check_tree(value: Any, max_depth: int = MAX_DEPTH, max_nodes: int = MAX_NODES) -> None:
    """Refuse (`ProtocolError`) a parsed reply deeper than ``max_depth`` or with more than
    ``max_nodes`` values; iterative, so a hostile tree cannot exhaust the stack."""
    todo: deque[tuple[Any, int]] = deque([(value, 1)])
    nodes = 0
    while todo:
        item, depth = todo.pop()
        nodes += 1
        if nodes > max_nodes:
            raise ProtocolError(f"the reply holds more than {max_nodes} values")
        if depth > max_depth:
            raise ProtocolError(f"the reply is nested deeper than {max_depth} levels")
        if isinstance(item, dict):
            todo.extend((v, depth + 1) for v in item.values())
        elif isinstance(item, list):
            todo.extend((v, depth + 1) for v in item)
