"""SuiteSparseQR's ``Q^T b`` and ``R`` (``SuiteSparseQR_C``) through the compiled bindings of
the `sparseqr` package, with every array copied in bulk.

`sparseqr.rz` fills CHOLMOD's triplet arrays and the dense right-hand side through cffi slice
assignments, one Python object per entry: on ``2d_linear`` (A 107,132 x 2,200, 428,528
non-zeros) that conversion took 0.20 s of a 0.3 s ``qr_colamd`` solve. Here the same CHOLMOD
structures are filled through `numpy.frombuffer` views of their memory (9 ms, then CHOLMOD's
own ``triplet_to_sparse``, 25 ms). The factorization call and its arguments are those of
`sparseqr.rz`: ``econ = N``, no tolerance (``tol = 0``), ``Z = Q^T b`` (first N rows).

Reference: T. A. Davis, "Algorithm 915, SuiteSparseQR", ACM TOMS 38(1), 2011.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
import scipy.sparse

ORDERINGS = ("FIXED", "NATURAL", "COLAMD", "GIVEN", "CHOLMOD", "AMD", "METIS", "DEFAULT", "BEST")
"""SPQR's column orderings (``SPQR_ORDERING_<name>``); FIXED and NATURAL keep the columns."""


def _bindings() -> tuple[Any, Any, Any]:
    """``(ffi, lib, cholmod_common)`` of `sparseqr` (ImportError when it is not installed)."""
    module = importlib.import_module("sparseqr.sparseqr")
    return module.ffi, module.lib, module.cc


_CTYPE = {np.dtype(np.int64): "SuiteSparse_long", np.dtype(np.float64): "double"}


def _view(ffi: Any, pointer: Any, dtype: type, n: int) -> np.ndarray:
    """The ``n`` items of ``dtype`` (int64 or float64) at ``pointer``, as a writable array
    on the C memory (empty for ``n == 0``)."""
    if n == 0:
        return np.empty(0, dtype=dtype)
    item = np.dtype(dtype)
    return np.frombuffer(ffi.buffer(ffi.cast(f"{_CTYPE[item]}*", pointer), n * item.itemsize), item)


def _fill(ffi: Any, pointer: Any, dtype: type, values: np.ndarray) -> None:
    """Copy ``values`` into the C array at ``pointer``."""
    _view(ffi, pointer, dtype, len(values))[:] = values


def _read(ffi: Any, pointer: Any, dtype: type, n: int) -> np.ndarray:
    """A copy of the ``n`` items at ``pointer``."""
    return _view(ffi, pointer, dtype, n).copy()


def qr_rz(
    A: scipy.sparse.sparray | scipy.sparse.spmatrix, b: np.ndarray, ordering: str = "DEFAULT"
) -> tuple[np.ndarray, scipy.sparse.csr_array, np.ndarray | None, int]:
    """``A[:, E] = Q R`` and ``z = Q^T b`` by SuiteSparseQR, economy size.

    Parameters
    ----------
    A : sparse matrix, shape (M, N)
        Real; M >= N.
    b : ndarray, shape (M,)
    ordering : str
        One of `ORDERINGS` (``SPQR_ORDERING_<ordering>``).

    Returns
    -------
    z : ndarray, shape (N,)
        The first N entries of ``Q^T b``.
    R : scipy.sparse.csr_array, shape (N, N)
        Upper triangular, for the columns permuted by ``E``.
    E : ndarray of int64, shape (N,), or None
        The column permutation (None: the identity, SPQR's ``FIXED``).
    rank : int
        SPQR's rank estimate (N for a full-rank A).

    Raises
    ------
    ValueError
        For an unknown ordering, or a ``b`` of another length than A's rows.
    ImportError
        Without the `sparseqr` package.
    MemoryError
        When CHOLMOD cannot allocate its copy of A.
    """
    if ordering not in ORDERINGS:
        raise ValueError(
            f"unknown SPQR ordering {ordering!r}; choose one of {', '.join(ORDERINGS)}"
        )
    ffi, lib, cc = _bindings()
    coo = scipy.sparse.coo_array(A)
    m, n = coo.shape
    rhs = np.ascontiguousarray(np.asarray(b, dtype=np.float64).reshape(-1))
    if rhs.shape != (m,):
        raise ValueError(f"b has {rhs.size} entries for the {m} rows of A")
    sparse_A = _cholmod_copy(ffi, lib, cc, coo)
    dense_b = ffi.NULL
    Z = ffi.new("cholmod_dense**")
    R = ffi.new("cholmod_sparse**")
    E = ffi.new("SuiteSparse_long**")
    try:
        dense_b = lib.cholmod_l_allocate_dense(m, 1, m, lib.CHOLMOD_REAL, cc)
        if dense_b == ffi.NULL:
            raise MemoryError(
                f"CHOLMOD could not allocate a {m} x {n} matrix of {coo.nnz} non-zeros"
            )
        _fill(ffi, dense_b.x, np.float64, rhs)
        rank = lib.SuiteSparseQR_C(
            getattr(lib, f"SPQR_ORDERING_{ordering}"), 0.0, n, 0,
            sparse_A, ffi.NULL, dense_b,
            ffi.NULL, Z, R, E, ffi.NULL, ffi.NULL, ffi.NULL, cc,
        )  # fmt: skip
        if Z[0] == ffi.NULL or R[0] == ffi.NULL:
            raise MemoryError(f"SuiteSparseQR failed on a {m} x {n} matrix (status {cc.status})")
        z = _read(ffi, Z[0].x, np.float64, n)
        rows, cols, values = _triplets(ffi, lib, cc, R[0])
        permutation = None
        if E[0] != ffi.NULL:
            permutation = _read(ffi, E[0], np.int64, n)
    finally:
        _free(ffi, lib, cc, "cholmod_sparse", sparse_A)
        _free(ffi, lib, cc, "cholmod_dense", dense_b)
        _free(ffi, lib, cc, "cholmod_dense", Z[0])
        _free(ffi, lib, cc, "cholmod_sparse", R[0])
        if E[0] != ffi.NULL:
            lib.cholmod_l_free(n, ffi.sizeof("SuiteSparse_long"), E[0], cc)
    R_csr = scipy.sparse.csr_array((values, (rows, cols)), shape=(n, n))
    return z, R_csr, permutation, int(rank)


def _cholmod_copy(ffi: Any, lib: Any, cc: Any, coo: scipy.sparse.coo_array) -> Any:
    """CHOLMOD's compressed-column copy of ``coo`` (a ``cholmod_sparse*`` for the caller to
    free): its triplet arrays filled in bulk, then CHOLMOD's own ``triplet_to_sparse``."""
    m, n = coo.shape
    nnz = int(coo.nnz)
    failure = f"CHOLMOD could not allocate a {m} x {n} matrix of {nnz} non-zeros"
    triplet = lib.cholmod_l_allocate_triplet(m, n, nnz, 0, lib.CHOLMOD_REAL, cc)
    if triplet == ffi.NULL:
        raise MemoryError(failure)
    try:
        _fill(ffi, triplet.i, np.int64, coo.row)
        _fill(ffi, triplet.j, np.int64, coo.col)
        _fill(ffi, triplet.x, np.float64, coo.data)
        triplet.nnz = nnz
        sparse = lib.cholmod_l_triplet_to_sparse(triplet, nnz, cc)
    finally:
        _free(ffi, lib, cc, "cholmod_triplet", triplet)
    if sparse == ffi.NULL:
        raise MemoryError(failure)
    return sparse


def _triplets(
    ffi: Any, lib: Any, cc: Any, sparse: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rows, cols, values)`` copies of a ``cholmod_sparse*``, read through its triplet form."""
    triplet = lib.cholmod_l_sparse_to_triplet(sparse, cc)
    try:
        nnz = int(triplet.nnz)
        rows = _read(ffi, triplet.i, np.int64, nnz)
        cols = _read(ffi, triplet.j, np.int64, nnz)
        values = _read(ffi, triplet.x, np.float64, nnz)
    finally:
        _free(ffi, lib, cc, "cholmod_triplet", triplet)
    return rows, cols, values


def _free(ffi: Any, lib: Any, cc: Any, kind: str, pointer: Any) -> None:
    """``cholmod_l_free_<kind>`` of ``pointer`` unless it is NULL."""
    if pointer == ffi.NULL:
        return
    handle = ffi.new(f"{kind}**")
    handle[0] = pointer
    getattr(lib, f"cholmod_l_free_{kind.removeprefix('cholmod_')}")(handle, cc)
