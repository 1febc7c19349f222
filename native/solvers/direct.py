"""The LU, QR and pseudo-inverse solutions of ``min_x ||A x - b||^2`` (CHOLMOD, with its reuse
of the symbolic analysis, is `native.solvers.cholmod`; the registry names them all).

Forming the normal equations (`form_normal_equations`), SuperLU on ``A^T A`` with a column
ordering (`superlu_normal`, and the course bonus's own substitutions
`permuted_lu_substitution`), ``spsolve`` (`spsolve_normal`), the dense Hermitian
pseudo-inverse with its memory guard (`pinv_normal`, `check_pinv_memory`), and SuiteSparseQR
of ``A`` itself (`spqr_solution`). Every one returns a `LinearSolution` with ``x`` in the
original variable order.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse

if TYPE_CHECKING:  # imported by the functions that use it: a CHOLMOD solve needs none of it
    import scipy.sparse.linalg

from .cholmod import SymbolicCache
from .solution import LinearSolution, ProblemTooLarge, SolveFn, SolverUnavailable
from .spqr import qr_rz

INSTALL_SPARSEQR = (
    "QR needs the 'sparseqr' package: apt-get install libsuitesparse-dev, then pip install sparseqr"
)

PINV_MEMORY_FACTOR = 6
"""Dense N x N double arrays alive at once in `solve_pinv`: A^T A, the pseudo-inverse and
the SVD's U, s, V^T plus LAPACK work space (measured at N = 2200: peak 5.0 N^2 doubles by
tracemalloc, 6.1 N^2 by peak RSS)."""

PINV_MEMORY_MARGIN = 0.5
"""Fraction of the available memory `solve_pinv` allows itself (the rest is for everything
else on the machine, and for the sparse problem it came from)."""


def form_normal_equations(
    A: scipy.sparse.sparray, b: np.ndarray
) -> tuple[scipy.sparse.csc_array, np.ndarray, float]:
    """``(A^T A as CSC, A^T b, seconds)``."""
    t0 = time.perf_counter()
    A = scipy.sparse.csr_array(A)
    AtA = (A.T @ A).tocsc()
    Atb = A.T @ np.asarray(b, dtype=float)
    return AtA, Atb, time.perf_counter() - t0


def _import_sparseqr() -> Any:
    try:
        return importlib.import_module("sparseqr")
    except (ImportError, OSError):  # OSError: a missing libspqr behind the cffi module
        raise SolverUnavailable(INSTALL_SPARSEQR) from None


def available_memory_bytes() -> int | None:
    """``MemAvailable`` from /proc/meminfo, else the free physical pages, else None."""
    meminfo = Path("/proc/meminfo")
    try:
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import os

        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def _bytes_text(n_bytes: float) -> str:
    """``1.2 GB``, ``340 MB``, ``12 kB``."""
    for unit, size in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= size:
            return f"{n_bytes / size:.3g} {unit}"
    return f"{n_bytes:.0f} B"


def pinv_memory_bytes(n_cols: int) -> int:
    """Estimated peak memory of `solve_pinv` for ``N = n_cols`` [bytes]."""
    return PINV_MEMORY_FACTOR * 8 * n_cols * n_cols


def _superlu_substitution(lu: scipy.sparse.linalg.SuperLU, rhs: np.ndarray) -> np.ndarray:
    """SuperLU's own permuted forward/back substitution."""
    return lu.solve(rhs)


def _lu_solution(
    AtA: scipy.sparse.csc_array,
    Atb: np.ndarray,
    permc_spec: str,
    substitute: Callable[[scipy.sparse.linalg.SuperLU, np.ndarray], np.ndarray] = (
        _superlu_substitution
    ),
) -> LinearSolution:
    """Factorize ``A^T A`` with SuperLU and solve with ``substitute(lu, A^T b)``."""
    import scipy.sparse.linalg

    t0 = time.perf_counter()
    try:
        lu = scipy.sparse.linalg.splu(AtA, permc_spec=permc_spec)
    except RuntimeError as exc:  # SuperLU: "Factor is exactly singular"
        raise np.linalg.LinAlgError(
            f"SuperLU ({permc_spec}) could not factorize AᵀA ({exc}): the normal equations "
            "are singular in double precision"
        ) from exc
    U = lu.U  # CSC, exported from SuperLU's storage: part of the factorization's cost
    t1 = time.perf_counter()
    x = substitute(lu, Atb)
    t2 = time.perf_counter()
    return LinearSolution(
        x=x,
        factor=U,
        factor_name="U",
        factor_nnz=int(U.nnz),
        timings={"factorize": t1 - t0, "solve": t2 - t1},
        column_permutation=np.argsort(lu.perm_c),
        row_permutation=np.asarray(lu.perm_r).copy(),
    )


def permuted_lu_substitution(lu: scipy.sparse.linalg.SuperLU, rhs: np.ndarray) -> np.ndarray:
    """Solve ``M x = rhs`` from SuperLU's ``Pr M Pc = L U`` with our own substitutions.

    With ``y = Pc^T x``::

        L w = Pr rhs         (forward substitution; L has a unit diagonal)
        U y = w              (back substitution)
        x   = Pc y

    where ``(Pr v)[perm_r[i]] = v[i]`` and ``(Pc y)[j] = y[perm_c[j]]``.

    Parameters
    ----------
    lu : scipy.sparse.linalg.SuperLU
        Factorization of an (N, N) matrix ``M``.
    rhs : ndarray, shape (N,)

    Returns
    -------
    ndarray, shape (N,)
    """
    import scipy.sparse.linalg

    permuted_rhs = np.empty_like(rhs)
    permuted_rhs[lu.perm_r] = rhs  # Pr rhs
    w = scipy.sparse.linalg.spsolve_triangular(lu.L, permuted_rhs, lower=True, unit_diagonal=True)
    y = scipy.sparse.linalg.spsolve_triangular(lu.U, w, lower=False)
    return y[lu.perm_c]  # Pc y


def spqr_solution(A: scipy.sparse.sparray, b: np.ndarray, ordering_name: str) -> LinearSolution:
    """SuiteSparseQR of ``A`` (M x N) with ``ordering_name`` (``NATURAL``, ``COLAMD``), then
    ``R x' = z`` and ``x = E x'``; `numpy.linalg.LinAlgError` when ``A`` is rank-deficient."""
    import scipy.sparse.linalg

    _import_sparseqr()  # its error names what to install
    n = A.shape[1]
    t0 = time.perf_counter()
    # SuiteSparseQR_C with econ = N: A[:, E] = Q R, z = Q^T b (first N entries), R (N, N).
    z, R, E, rank = qr_rz(A, b, ordering_name)
    t1 = time.perf_counter()
    if rank < n:
        raise np.linalg.LinAlgError(
            f"SPQR found A rank-deficient (rank {rank} < {n} columns): unobserved variables?"
        )
    x_perm = scipy.sparse.linalg.spsolve_triangular(R, z, lower=False)
    perm = np.arange(n) if E is None else np.asarray(E, dtype=np.int64)
    x = np.empty(n)
    x[perm] = x_perm
    t2 = time.perf_counter()
    return LinearSolution(
        x=x,
        factor=R,
        factor_name="R",
        factor_nnz=int(R.nnz),
        timings={"factorize": t1 - t0, "solve": t2 - t1},
        column_permutation=None if E is None else perm.copy(),
    )


# --------------------------------------------------------------------------------------
# The registry's solve functions on the normal equations
# --------------------------------------------------------------------------------------


def spsolve_normal(
    AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """``scipy.sparse.linalg.spsolve(AtA, Atb)``: factorize and solve timed together."""
    import scipy.sparse.linalg

    t0 = time.perf_counter()
    x = scipy.sparse.linalg.spsolve(AtA, Atb)
    return LinearSolution(x=np.asarray(x, dtype=float), timings={"solve": time.perf_counter() - t0})


def check_pinv_memory(n: int) -> None:
    """`ProblemTooLarge` when the dense N x N matrices of ``pinv`` would not fit."""
    need = pinv_memory_bytes(n)
    available = available_memory_bytes()
    if available is not None and need > PINV_MEMORY_MARGIN * available:
        raise ProblemTooLarge(
            f"pinv needs dense {n} x {n} matrices (~{_bytes_text(need)}) but only "
            f"{_bytes_text(available)} of memory are available; use lu_colamd, qr_colamd "
            "or cholmod"
        )


def pinv_normal(
    AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """``pinv(AtA) Atb`` with the dense Hermitian pseudo-inverse, after `check_pinv_memory`."""
    check_pinv_memory(AtA.shape[1])
    t0 = time.perf_counter()
    # AᵀA is symmetric: its singular values are its |eigenvalues|, and numpy's pinv for a
    # Hermitian matrix (eigh) is the same pseudo-inverse at 2.3x the speed of the SVD
    # (2d_linear, one thread: 2.2 s vs 5.2 s; shape within 4e-9 m of QR's either way)
    pinv = np.linalg.pinv(AtA.toarray(), hermitian=True)
    t1 = time.perf_counter()
    x = pinv @ Atb
    return LinearSolution(x=x, timings={"factorize": t1 - t0, "solve": time.perf_counter() - t1})


def superlu_normal(
    permc_spec: str,
    substitute: Callable[[scipy.sparse.linalg.SuperLU, np.ndarray], np.ndarray] = (
        _superlu_substitution
    ),
) -> SolveFn:
    """The registry's solve function of SuperLU with ``permc_spec`` on ``A^T A``."""

    def solve_with_superlu(
        AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
    ) -> LinearSolution:
        return _lu_solution(AtA, Atb, permc_spec, substitute)

    return solve_with_superlu
