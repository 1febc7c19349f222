"""Sparse least-squares solvers for ``min_x ||A x - b||^2``: every method of the course, and more.

Two families::

    normal equations   (A^T A) x = A^T b       default, pinv, lu*, cholmod
    QR of A itself     A E = Q R,  R x' = Q^T b,  x = E x'      qr, qr_colamd

Factorizing ``A^T A`` squares the condition number (the weak unit prior makes the map's
rigid offset ill-conditioned, cond(A^T A) ~ 1e9 on the course files) but works on the small
N x N matrix; QR works on the tall M x N ``A`` and keeps cond(A).

Why the column ordering matters: the fill-in of the triangular factor (and so its memory and
the time to compute it) depends on the elimination order of the variables. The natural
order (poses, then landmarks) eliminates every pose before any landmark, which couples the
landmarks seen from a stretch of trajectory into dense blocks. COLAMD (approximate minimum
degree on the columns of the matrix it is given) usually fills much less. Caveat, measured on
``2d_linear``: SuperLU's ``COLAMD`` orders the columns of ``A^T A`` as if for
``(A^T A)^T (A^T A)`` and fills *more* than NATURAL there (nnz(U) 420k vs 166k); the
ordering meant for a symmetric matrix is ``MMD_AT_PLUS_A`` (`solve_lu_mmd`, 119k), or AMD /
METIS in CHOLMOD. SPQR's COLAMD orders the columns of ``A``, which is the right thing for QR.

Every solver returns a `LinearSolution` with ``x`` in the *original* variable order.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from .spqr import qr_rz

SolverName = Literal[
    "default",
    "pinv",
    "lu",
    "lu_colamd",
    "qr",
    "qr_colamd",
    "lu_colamd_manual",
    "lu_mmd",
    "cholmod",
]
"""Name of a linear least-squares method (see the ``solve_<name>`` functions)."""

METHODS: tuple[str, ...] = get_args(SolverName)
"""All method names, in display order (the course's first)."""

COURSE_METHODS: tuple[str, ...] = ("default", "pinv", "qr", "lu", "qr_colamd", "lu_colamd")
"""The methods of the course's ``linear.py`` (its ``--method`` choices)."""

INSTALL_SPARSEQR = (
    "QR needs the 'sparseqr' package: apt-get install libsuitesparse-dev, then pip install sparseqr"
)
INSTALL_CHOLMOD = (
    "cholmod needs scikit-sparse: apt-get install libsuitesparse-dev, then "
    "pip install 'scikit-sparse==0.4.16'"
)

PINV_MEMORY_FACTOR = 6
"""Dense N x N double arrays alive at once in `solve_pinv`: A^T A, the pseudo-inverse and
the SVD's U, s, V^T plus LAPACK work space (measured at N = 2200: peak 5.0 N^2 doubles by
tracemalloc, 6.1 N^2 by peak RSS)."""

PINV_MEMORY_MARGIN = 0.5
"""Fraction of the available memory `solve_pinv` allows itself (the rest is for everything
else on the machine, and for the sparse problem it came from)."""


class SolverUnavailable(RuntimeError):
    """A method whose optional dependency is not installed; the message says what to install."""


class ProblemTooLarge(ValueError):
    """A method that would not fit in memory for this problem; the message gives the sizes."""


@dataclass(frozen=True)
class LinearSolution:
    """Output of one linear least-squares solve."""

    x: np.ndarray
    """Solution, shape (N,), in the original variable order (poses, then landmarks)."""
    factor: Any = None
    """Triangular factor used, a scipy sparse array, or None (``default``, ``pinv``): ``U``
    of an LU of the permuted ``A^T A``, ``R`` of a QR of the permuted ``A``, or ``L`` of a
    Cholesky factorization of the permuted ``A^T A``."""
    factor_name: Literal["U", "R", "L"] | None = None
    """Which factor `factor` is."""
    factor_nnz: int | None = None
    """Stored non-zeros of `factor` (None when there is none)."""
    timings: Mapping[str, float] = field(default_factory=dict)
    """Seconds per phase: ``normal_equations`` (forming A^T A and A^T b), ``factorize``,
    ``solve`` (triangular solves and permutations; for ``default``, SuperLU's factorize
    and solve together, which spsolve does not separate)."""
    column_permutation: np.ndarray | None = None
    """``p`` (N,) with factor column ``k`` belonging to original variable ``p[k]``: the
    factor is of ``A[:, p]`` (QR) or of ``(A^T A)[p][:, p]`` after the row permutation (LU,
    Cholesky). None means the identity or not applicable."""
    row_permutation: np.ndarray | None = None
    """For LU: ``perm_r`` of SuperLU (row ``i`` of ``A^T A`` goes to row ``perm_r[i]``)."""
    deferred_factor: Callable[[], Any] | None = None
    """Set instead of `factor` (then None, as is `factor_nnz`) when the solve was asked to
    defer exporting it (``SymbolicCache(defer_factor=True)``): returns the factor as a
    scipy sparse array. `with_factor` calls it."""

    @property
    def seconds(self) -> float:
        """Total solver time, the sum of `timings` [s]."""
        return float(sum(self.timings.values()))

    def with_factor(self) -> LinearSolution:
        """This solution with a deferred factor exported (itself when there is none)."""
        if self.deferred_factor is None:
            return self
        factor = self.deferred_factor()
        return dataclasses.replace(
            self, factor=factor, factor_nnz=int(factor.nnz), deferred_factor=None
        )


SolveFn = Callable[[Any, np.ndarray, "SymbolicCache | None"], LinearSolution]
"""``(matrix, rhs, reuse) -> LinearSolution``: ``(A, b)`` for a method that factorizes
``A``, ``(A^T A as CSC, A^T b)`` for one that factorizes ``A^T A``."""


# --------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------


def _normal_equations(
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


def _import_cholmod() -> Any:
    try:
        return importlib.import_module("sksparse.cholmod")
    except (ImportError, OSError):
        raise SolverUnavailable(INSTALL_CHOLMOD) from None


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
    permuted_rhs = np.empty_like(rhs)
    permuted_rhs[lu.perm_r] = rhs  # Pr rhs
    w = scipy.sparse.linalg.spsolve_triangular(lu.L, permuted_rhs, lower=True, unit_diagonal=True)
    y = scipy.sparse.linalg.spsolve_triangular(lu.U, w, lower=False)
    return y[lu.perm_c]  # Pc y


def _qr_solution(A: scipy.sparse.sparray, b: np.ndarray, ordering_name: str) -> LinearSolution:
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
# The solvers
# --------------------------------------------------------------------------------------


def _default_normal(
    AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
) -> LinearSolution:
    t0 = time.perf_counter()
    x = scipy.sparse.linalg.spsolve(AtA, Atb)
    return LinearSolution(x=np.asarray(x, dtype=float), timings={"solve": time.perf_counter() - t0})


def _check_pinv_memory(n: int) -> None:
    """`ProblemTooLarge` when the dense N x N matrices of ``pinv`` would not fit."""
    need = pinv_memory_bytes(n)
    available = available_memory_bytes()
    if available is not None and need > PINV_MEMORY_MARGIN * available:
        raise ProblemTooLarge(
            f"pinv needs dense {n} x {n} matrices (~{_bytes_text(need)}) but only "
            f"{_bytes_text(available)} of memory are available; use lu_colamd, qr_colamd "
            "or cholmod"
        )


def _pinv_normal(
    AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
) -> LinearSolution:
    _check_pinv_memory(AtA.shape[1])
    t0 = time.perf_counter()
    # AᵀA is symmetric: its singular values are its |eigenvalues|, and numpy's pinv for a
    # Hermitian matrix (eigh) is the same pseudo-inverse at 2.3x the speed of the SVD
    # (2d_linear, one thread: 2.2 s vs 5.2 s; shape within 4e-9 m of QR's either way)
    pinv = np.linalg.pinv(AtA.toarray(), hermitian=True)
    t1 = time.perf_counter()
    x = pinv @ Atb
    return LinearSolution(x=x, timings={"factorize": t1 - t0, "solve": time.perf_counter() - t1})


def _superlu(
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


def _with_normal_equations(
    A: scipy.sparse.sparray, b: np.ndarray, method: str, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """Form ``A^T A``, ``A^T b`` by a sparse product and solve them with ``method``."""
    AtA, Atb, t_normal = _normal_equations(A, b)
    return solve_normal_equations(AtA, Atb, method, reuse=reuse, seconds=t_normal)


def solve_default(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """``scipy.sparse.linalg.spsolve(A^T A, A^T b)``, the course's reference.

    Factorizes ``A^T A`` (SuperLU with its default COLAMD ordering) inside spsolve, so
    there is no factor to return and factorize/solve are timed together as ``solve``.
    """
    return _with_normal_equations(A, b, "default")


def solve_pinv(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """``x = pinv(A^T A) A^T b``, dense, as the course does (numpy's Hermitian pinv: eigh).

    Densifies the N x N ``A^T A``: O(N^3) time and ~6 N^2 doubles of memory, no factor.

    Raises
    ------
    ProblemTooLarge
        When `pinv_memory_bytes` exceeds `PINV_MEMORY_MARGIN` of the available memory
        (checked before ``A^T A`` is formed).
    """
    _check_pinv_memory(A.shape[1])
    return _with_normal_equations(A, b, "pinv")


def solve_lu(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """SuperLU of ``A^T A`` in the natural column order (``permc_spec='NATURAL'``); returns U.

    Poses are eliminated before landmarks, so U fills wherever landmarks share poses.
    """
    return _with_normal_equations(A, b, "lu")


def solve_lu_colamd(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """SuperLU of ``A^T A`` with ``permc_spec='COLAMD'`` (the course's method); returns U.

    COLAMD here orders for ``(A^T A)^T (A^T A)``, not for the symmetric ``A^T A``: on the
    course's ``2d_linear`` it fills more than NATURAL. See `solve_lu_mmd`.
    """
    return _with_normal_equations(A, b, "lu_colamd")


def solve_lu_mmd(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """SuperLU of ``A^T A`` with ``permc_spec='MMD_AT_PLUS_A'``; returns U.

    Minimum degree on the pattern of ``A^T A + (A^T A)^T``, the ordering made for a
    symmetric matrix: the least fill of the SuperLU methods (119k vs 420k nnz(U) for COLAMD
    on ``2d_linear``), though MMD itself takes longer to compute than COLAMD.
    """
    return _with_normal_equations(A, b, "lu_mmd")


def solve_lu_colamd_manual(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """The course bonus: SuperLU COLAMD of ``A^T A``, then our own permuted triangular solves.

    SuperLU computes ``Pr (A^T A) Pc = L U``; `permuted_lu_substitution` applies ``Pr``
    and ``Pc`` itself around `scipy.sparse.linalg.spsolve_triangular`, instead of calling
    ``lu.solve``. Same factor as `solve_lu_colamd`; slower solve phase (Python-level
    triangular solves), identical x up to rounding.
    """
    return _with_normal_equations(A, b, "lu_colamd_manual")


def solve_qr(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """SuiteSparseQR of ``A`` itself in the natural column order; returns R.

    ``Q`` is never formed: SPQR applies ``Q^T`` to ``b`` while factorizing, then
    ``R x = Q^T b`` is solved by back substitution. ``||A x - b||^2 = ||R x - z||^2 + ||e||^2``.
    """
    return _qr_solution(A, b, "NATURAL")


def solve_qr_colamd(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """SuiteSparseQR of ``A E`` with E from COLAMD on the columns of ``A``; returns R.

    ``||A x - b||^2 = ||R E^T x - z||^2 + ||e||^2``: solve ``R x' = z``, then ``x = E x'``
    (``x[E[k]] = x'[k]``). Much less fill in R than the natural order.
    """
    return _qr_solution(A, b, "COLAMD")


CHOLMOD_METIS_MIN_COLS = 100_000
"""From this many unknowns on, `solve_cholmod` orders with METIS instead of AMD. Measured on
simulated bearing-range problems (simplicial factorization, reference BLAS): at N = 6,600
AMD analyses in 14 ms and factorizes in 6 ms against METIS's 36 + 7 ms; at N = 66,000,
AMD 0.23 + 0.42 s against METIS 0.65 + 0.15 s; at N = 220,000 AMD 0.70 + 4.9 s against
METIS 2.3 + 1.1 s (nnz(L) 15.1M vs 12.2M). METIS's analysis is dear and its fill is
lower: for one solve at N = 220,000 it is about even on the linear model (AMD 1.8 s, METIS
2.0 s) and faster on bearing-range; with a `SymbolicCache` reusing the analysis over
Gauss-Newton's iterations it wins clearly (1e6-measurement bearing-range ladder rung:
Gauss-Newton 21 s against 75 s with AMD re-analysed every step)."""


CHOLMOD_METIS_MIN_COLS_REPEATED = 20_000
"""The same switch for a run of factorizations of one pattern (Gauss-Newton, a
`SymbolicCache` made with ``repeated=True``): METIS's analysis is paid once and its lower
fill at every step. Measured (CPU, OpenBLAS) on the scaling ladder's bearing-range rung
of 10⁵ measurements (N = 22,000): AMD analyses in 0.12 s and factorizes in 0.11 s (nnz(L)
974k), METIS in 0.18 s and 0.054 s (865k): over 8 Gauss-Newton steps 1.0 s against 0.6 s.
At N = 6,600 AMD stays ahead (14 + 6 ms per step against 36 + 7 ms)."""


CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED = 100_000
"""From this many unknowns on, a run of factorizations of one pattern (``repeated=True``)
is supernodal with CHOLMOD's NESDIS ordering (nested dissection by METIS, constrained
minimum degree on each part). Measured (CPU, OpenBLAS serial) on the bearing-range ladder
rungs, analysis + one factorization: at N = 66,000 simplicial METIS 0.53 + 0.15 s,
simplicial NESDIS 0.55 + 0.15 s, supernodal NESDIS 0.56 + 0.17 s, supernodal METIS
0.57 + 0.30 s; at N = 220,000 simplicial METIS 2.2 + 1.28 s, simplicial NESDIS
2.3 + 0.97 s, supernodal METIS 2.4 + 1.1 s, supernodal NESDIS 2.3 + 0.75 s (over 9
Gauss-Newton steps 9.1 s against 13.7 s). CHOLMOD's own ``auto`` rule already picks
supernodal at 66,000, where it is slower."""


class SymbolicCache:
    """Keeps CHOLMOD's symbolic analysis (ordering, elimination tree) of the last sparsity
    pattern, so that a sequence of solves with one pattern — Gauss-Newton's iterations —
    orders once.

    The analysis depends on the non-zero pattern only; a matrix with another pattern gets a
    fresh analysis. Create one per run and pass it to `solve` (``reuse=``); solvers other
    than ``cholmod`` ignore it. Results are identical with or without it: only the time
    of the repeated analyses goes.
    """

    def __init__(
        self, *, defer_factor: bool = False, repeated: bool = False, variable_size: int = 1
    ) -> None:
        self.variable_size = variable_size
        """Consecutive columns that make one variable (2: the course's (x, y) pairs). Above
        1, the NESDIS ordering (from `supernodal_min_cols`) is computed on the pattern of
        the variables (`Prepermutation`), a matrix ``variable_size**2`` times smaller,
        where the variables' components are coupled (`coupled_variables`; otherwise the
        run is simplicial METIS, as one solve of that size).
        Below, on 66k unknowns, it saved 0.2 s of METIS's 0.53 s analysis and kept 30%
        more memory (a permuted copy of the data each step), so it is not used there."""
        self.metis_min_cols = (
            CHOLMOD_METIS_MIN_COLS_REPEATED if repeated else CHOLMOD_METIS_MIN_COLS
        )
        """Unknowns from which CHOLMOD orders with METIS: lower for a run of factorizations
        (``repeated=True``: `CHOLMOD_METIS_MIN_COLS_REPEATED`)."""
        self.supernodal_min_cols = CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED if repeated else None
        """Unknowns from which the factorization is supernodal with NESDIS (``repeated=True``
        only: `CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED`); None: always simplicial."""
        self.defer_factor = defer_factor
        """Leave the factor in the library and return `LinearSolution.deferred_factor`
        instead: exporting CHOLMOD's L as a scipy array costs about a factorization at
        course sizes, and Gauss-Newton keeps only the last accepted step's factor. The
        stored factor is then refactorized in place by every solve (one factor in memory,
        not one per step); a deferred export whose factorization was overwritten since
        refactorizes its own matrix again first."""
        self._key: tuple[Any, ...] | None = None
        self._symbolic: Any = None
        self._numeric: object | None = None
        """Token of the factorization the stored factor holds (``defer_factor``: it is
        refactorized in place, so a deferred export checks it is still its own)."""
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None
        self.prepermutation: Prepermutation | None = None
        """How the stored analysis permutes the matrix before CHOLMOD sees it (None: not)."""
        self.hits = 0
        """Solves that reused a stored analysis."""

    def choice(self, n_cols: int) -> tuple[str, str]:
        """CHOLMOD's ``(mode, ordering)`` for ``n_cols`` unknowns: simplicial AMD, simplicial
        METIS from `metis_min_cols`, supernodal NESDIS from `supernodal_min_cols`."""
        if self.supernodal_min_cols is not None and n_cols >= self.supernodal_min_cols:
            return "supernodal", "nesdis"
        return "simplicial", "metis" if n_cols >= self.metis_min_cols else "amd"

    def analysis(
        self, cholmod: Any, AtA: scipy.sparse.csc_array, ordering: str, mode: str = "simplicial"
    ) -> tuple[Any, bool]:
        """CHOLMOD's symbolic factor of ``AtA`` (stored or new) and whether it was reused."""
        arrays = self._arrays
        same = arrays is not None and arrays[0] is AtA.indptr and arrays[1] is AtA.indices
        if same and self._key is not None and self._key[:3] == (AtA.shape, ordering, mode):
            self.hits += 1  # the very same index arrays (a fixed structure): no hashing
            return self._symbolic, True
        self._arrays = (AtA.indptr, AtA.indices)
        key = (
            AtA.shape,
            ordering,
            mode,
            hashlib.blake2b(np.ascontiguousarray(AtA.indptr).tobytes()).digest(),
            hashlib.blake2b(np.ascontiguousarray(AtA.indices).tobytes()).digest(),
        )
        if key == self._key:
            self.hits += 1
            return self._symbolic, True
        self.prepermutation = None
        if self.variable_size > 1 and ordering == "nesdis":
            if coupled_variables(AtA, self.variable_size):
                self.prepermutation = Prepermutation.of(cholmod, AtA, ordering, self.variable_size)
                permuted = self.prepermutation.matrix(AtA)
                self._symbolic = cholmod.analyze(permuted, mode=mode, ordering_method="natural")
            else:  # interleaved independent problems (the linear model): one solve's choice
                self._symbolic = cholmod.analyze(AtA, mode="simplicial", ordering_method="metis")
        else:
            self._symbolic = cholmod.analyze(AtA, mode=mode, ordering_method=ordering)
        self._key = key
        return self._symbolic, False


def coupled_variables(AtA: scipy.sparse.csc_array, k: int) -> bool:
    """Whether every ``k x k`` diagonal block of the pattern of ``AtA`` (N x N, ``N`` a
    multiple of ``k``) is fully stored: the components of each variable are coupled.

    Not so for the linear model with isotropic noise, whose x and y are two independent
    problems interleaved: ordered by whole variables, supernodal CHOLMOD then amalgamates
    them into nearly dense supernodes (1e6-measurement linear rung: 40 s per factorization
    against 0.36 s), and supernodal does not pay there anyway (0.49 s with NESDIS).
    """
    n = AtA.shape[0]
    if n % k:
        return False
    lengths = np.diff(AtA.indptr)
    block_of_column = np.repeat(np.arange(n, dtype=AtA.indices.dtype) // k, lengths)
    return int(np.count_nonzero(AtA.indices // k == block_of_column)) == n * k


@dataclass(frozen=True, eq=False)
class Prepermutation:
    """A fill-reducing order of whole variables, applied before CHOLMOD sees ``A^T A``.

    METIS's nested dissection is the dear part of CHOLMOD's analysis at ladder sizes, and it
    orders scalar unknowns although they come in variables of ``k`` columns with one
    pattern. Here it orders the variables' pattern (the ``(0, 0)`` entry of every ``k x k``
    block: stored whenever the block is, for every model of the project) and each variable's
    columns follow in turn; CHOLMOD then analyses ``A^T A[p][:, p]`` in that order (it only
    postorders). Any order gives the same solution; this one is also the better one
    measured (1e6-measurement bearing-range rung, supernodal NESDIS: analysis 1.85 s
    against 2.3 s, factorization 0.48 s against 0.75 s).
    """

    permutation: np.ndarray
    """``p`` (N,): CHOLMOD factorizes ``A^T A[p][:, p]``."""
    data_map: np.ndarray
    """The permuted matrix's data is ``A^T A .data[data_map]``, shape (nnz,)."""
    indptr: np.ndarray
    """CSC column pointers of the permuted matrix, shape (N + 1,)."""
    indices: np.ndarray
    """Its sorted row indices, shape (nnz,)."""

    @classmethod
    def of(cls, cholmod: Any, AtA: scipy.sparse.csc_array, ordering: str, k: int) -> Prepermutation:
        """The `Prepermutation` of ``AtA`` (N x N, ``N`` a multiple of ``k``) by ``ordering``
        on its variables."""
        n = AtA.shape[0]
        if n % k:
            raise ValueError(f"{n} unknowns are not whole variables of {k} columns")
        indptr, indices = AtA.indptr, AtA.indices
        lead = np.arange(0, n, k)  # each variable's first column, and its (0, 0) rows
        starts, ends = indptr[lead], indptr[lead + 1]
        lengths = ends - starts
        offsets = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths)
        rows = indices[np.arange(int(lengths.sum())) + offsets]
        lead_rows = rows % k == 0
        before = np.concatenate([[0], np.cumsum(lead_rows)])  # lead rows before each entry
        ends_in_rows = np.cumsum(lengths)
        counts = before[ends_in_rows] - before[ends_in_rows - lengths]
        pattern = scipy.sparse.csc_array(
            (
                np.ones(int(lead_rows.sum())),
                rows[lead_rows] // k,
                np.concatenate([[0], np.cumsum(counts)]),
            ),
            shape=(n // k, n // k),
        )
        order = np.asarray(
            cholmod.analyze(pattern, mode="simplicial", ordering_method=ordering).P()
        )
        p = (k * order[:, None] + np.arange(k)).ravel().astype(np.int64)
        numbered = scipy.sparse.csc_array(
            (np.arange(AtA.nnz, dtype=np.float64), indices, indptr), shape=AtA.shape
        )  # entry numbers (exact in float64 below 2**53), to read the permutation's data map
        permuted = scipy.sparse.csc_array(numbered[p][:, p])
        permuted.sort_indices()
        return cls(
            permutation=p,
            data_map=permuted.data.astype(np.int64),
            indptr=permuted.indptr,
            indices=permuted.indices,
        )

    def matrix(self, AtA: scipy.sparse.csc_array) -> scipy.sparse.csc_array:
        """``AtA[p][:, p]`` (CSC, sorted rows) of a matrix on the pattern this was made for."""
        return scipy.sparse.csc_array(
            (AtA.data[self.data_map], self.indices, self.indptr), shape=AtA.shape
        )

    def solve(self, factor: Any, b: np.ndarray) -> np.ndarray:
        """``x`` (N,) of ``A^T A x = b`` from CHOLMOD's factor of the permuted matrix."""
        x = np.empty(b.shape[0])
        x[self.permutation] = np.asarray(factor(b[self.permutation]), dtype=float).ravel()
        return x


def solve_cholmod(
    A: scipy.sparse.sparray, b: np.ndarray, *, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """CHOLMOD simplicial Cholesky ``(A^T A)[p][:, p] = L L^T``; returns L.

    The symmetric positive-definite ``A^T A`` is what Cholesky is for: half the work of LU
    and an ordering made for symmetric matrices — AMD, or METIS from
    `CHOLMOD_METIS_MIN_COLS` unknowns on (`CHOLMOD_METIS_MIN_COLS_REPEATED` with a
    ``SymbolicCache(repeated=True)``, as Gauss-Newton uses). Simplicial rather than
    supernodal: here the supernodal BLAS-3 path does not pay off (2d_linear, CPU time,
    OpenBLAS serial: simplicial AMD factorizes in 7 ms, supernodal in 19-29 ms with AMD
    and 2 s with the natural order; reference BLAS: 9 vs 17 ms), and at 220k unknowns
    simplicial METIS factorizes in 1.1 s against supernodal's 1.6 s (reference BLAS). A
    repeated run from `CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED` unknowns is supernodal with
    NESDIS, where OpenBLAS makes it the faster one. With ``reuse`` the
    symbolic analysis of a repeated sparsity pattern is done once (timings ``analyze``
    then 0). Needs scikit-sparse (`SolverUnavailable` otherwise).
    """
    _import_cholmod()
    return _with_normal_equations(A, b, "cholmod", reuse)


def _cholmod_normal(
    AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
) -> LinearSolution:
    cholmod = _import_cholmod()
    cache = reuse if reuse is not None else SymbolicCache()
    mode, ordering = cache.choice(AtA.shape[1])
    t0 = time.perf_counter()
    symbolic, _ = cache.analysis(cholmod, AtA, ordering, mode)
    pre = cache.prepermutation
    if pre is not None:  # what CHOLMOD factorizes
        AtA = pre.matrix(AtA)
    t1 = time.perf_counter()
    defer = reuse is not None and reuse.defer_factor
    deferred = None
    try:  # CHOLMOD reports a matrix that is not positive definite at L() at the latest
        if defer:  # in place; L() would fail on a pivot d <= 0 of LDL^T: check d here
            assert reuse is not None
            chol = symbolic
            chol.cholesky_inplace(AtA)
            reuse._numeric = token = object()
            d = chol.D()
            if not np.all(d > 0.0):
                raise cholmod.CholmodError(f"pivot {float(np.min(d)):.3g}: not positive definite")
            deferred = partial(_export_factor, reuse, token, chol, AtA)
            L = None
        else:
            chol = symbolic.cholesky(AtA)  # a new Factor: the stored analysis stays symbolic
            L = scipy.sparse.csc_array(chol.L())  # exporting the factor is part of its cost
    except cholmod.CholmodError as exc:  # not positive definite: singular in double precision
        raise np.linalg.LinAlgError(
            f"CHOLMOD could not factorize AᵀA ({' '.join(str(exc).split())}): the normal "
            "equations are singular or too ill-conditioned in double precision"
        ) from exc
    t2 = time.perf_counter()
    x = chol(Atb) if pre is None else pre.solve(chol, Atb)
    t3 = time.perf_counter()
    permutation = np.asarray(chol.P(), dtype=np.int64)
    return LinearSolution(
        x=np.asarray(x, dtype=float).ravel(),
        factor=L,
        factor_name="L",
        factor_nnz=None if L is None else int(L.nnz),
        timings={"analyze": t1 - t0, "factorize": t2 - t1, "solve": t3 - t2},
        column_permutation=permutation if pre is None else pre.permutation[permutation],
        deferred_factor=deferred,
    )


def _export_factor(
    cache: SymbolicCache, token: object, chol: Any, AtA: scipy.sparse.csc_array
) -> scipy.sparse.csc_array:
    """CHOLMOD's L of ``AtA`` from the in-place factor ``chol``, refactorized first when a
    later solve has overwritten it (``token`` is not the cache's latest)."""
    if cache._numeric is not token:
        chol.cholesky_inplace(AtA)
        cache._numeric = token
    return scipy.sparse.csc_array(chol.L())


# --------------------------------------------------------------------------------------
# Registry and dispatch
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SolverSpec:
    """One native least-squares method: the single record everything else reads."""

    name: str
    """Method name (`SolverName`), as on the command line."""
    function: SolveFn
    """The solve itself, on what `factorizes` says."""
    factorizes: Literal["A", "AtA"]
    """``A`` (QR of the tall system) or ``AtA`` (the normal equations, which callers may
    assemble directly from per-measurement blocks: `native.course.structure`)."""
    ordering: str
    """What decides the elimination order (for fill-in tables)."""
    library: str
    """The library that factorizes."""
    description: str
    """One line for tables and ``--help``."""
    factor: Literal["U", "R", "L"] | None = None
    """Triangular factor kept (`LinearSolution.factor_name`); None for none."""
    requirement: str | None = None
    """What to install when the library is optional (an install hint), else None."""
    module: str | None = None
    """Module to import to check availability (None: always available)."""


def _qr_natural(A: Any, b: np.ndarray, reuse: SymbolicCache | None = None) -> LinearSolution:
    return solve_qr(A, b)


def _qr_colamd(A: Any, b: np.ndarray, reuse: SymbolicCache | None = None) -> LinearSolution:
    return solve_qr_colamd(A, b)


_COLAMD_ATA = "SuperLU COLAMD (orders for (AᵀA)ᵀ(AᵀA))"
SOLVERS: dict[str, SolverSpec] = {
    spec.name: spec
    for spec in (
        SolverSpec(
            "default",
            _default_normal,
            "AtA",
            "SuperLU COLAMD inside spsolve (no factor returned)",
            "scipy spsolve",
            "scipy.sparse.linalg.spsolve on the normal equations",
        ),
        SolverSpec(
            "pinv",
            _pinv_normal,
            "AtA",
            "none (dense eigendecomposition)",
            "numpy",
            "numpy.linalg.pinv of the dense, symmetric AᵀA (hermitian=True: eigh); refused "
            "when it would not fit in memory",
        ),
        SolverSpec(
            "lu",
            _superlu("NATURAL"),
            "AtA",
            "SuperLU NATURAL",
            "SuperLU",
            "SuperLU of AᵀA, natural order",
            "U",
        ),
        SolverSpec(
            "lu_colamd",
            _superlu("COLAMD"),
            "AtA",
            _COLAMD_ATA,
            "SuperLU",
            "SuperLU of AᵀA, permc_spec='COLAMD' (the course's)",
            "U",
        ),
        SolverSpec(
            "qr",
            _qr_natural,
            "A",
            "SPQR NATURAL",
            "SuiteSparseQR",
            "SuiteSparseQR of A, natural order, then R x = z",
            "R",
            INSTALL_SPARSEQR,
            "sparseqr",
        ),
        SolverSpec(
            "qr_colamd",
            _qr_colamd,
            "A",
            "SPQR COLAMD (on the columns of A)",
            "SuiteSparseQR",
            "SuiteSparseQR of A with COLAMD",
            "R",
            INSTALL_SPARSEQR,
            "sparseqr",
        ),
        SolverSpec(
            "lu_colamd_manual",
            _superlu("COLAMD", permuted_lu_substitution),
            "AtA",
            _COLAMD_ATA,
            "SuperLU",
            "the course bonus: SuperLU COLAMD, then our own permuted substitutions",
            "U",
        ),
        SolverSpec(
            "lu_mmd",
            _superlu("MMD_AT_PLUS_A"),
            "AtA",
            "SuperLU MMD_AT_PLUS_A",
            "SuperLU",
            "SuperLU of AᵀA, permc_spec='MMD_AT_PLUS_A' (for a symmetric matrix)",
            "U",
        ),
        SolverSpec(
            "cholmod",
            _cholmod_normal,
            "AtA",
            "CHOLMOD simplicial, AMD (METIS from 100k unknowns; in Gauss-Newton METIS from "
            "20k, supernodal NESDIS from 100k)",
            "CHOLMOD",
            "CHOLMOD simplicial Cholesky of AᵀA; symbolic analysis reused across iterations",
            "L",
            INSTALL_CHOLMOD,
            "sksparse.cholmod",
        ),
    )
}
"""The registry: one `SolverSpec` per method, in `METHODS` order."""
assert tuple(SOLVERS) == METHODS


def solver_spec(method: str) -> SolverSpec:
    """The `SolverSpec` of ``method``; `ValueError` naming the choices if unknown."""
    spec = SOLVERS.get(method)
    if spec is None:
        raise ValueError(f"unknown solver {method!r}; choose one of {', '.join(METHODS)}")
    return spec


def method_requirement(method: str) -> str | None:
    """One line saying what ``method`` needs installed, or None if it needs nothing extra."""
    spec = SOLVERS.get(method)
    return None if spec is None else spec.requirement


def is_available(method: str) -> bool:
    """Whether ``method``'s optional dependency (if any) can be imported."""
    spec = SOLVERS.get(method)
    if spec is None:
        return False
    if spec.module is None:
        return True
    try:
        importlib.import_module(spec.module)
    except (ImportError, OSError):
        return False
    return True


def available_methods() -> tuple[str, ...]:
    """The methods of `METHODS` whose dependencies are installed, in display order."""
    return tuple(m for m in METHODS if is_available(m))


def solve_normal_equations(
    AtA: scipy.sparse.csc_array,
    Atb: np.ndarray,
    method: SolverName | str,
    *,
    reuse: SymbolicCache | None = None,
    seconds: float = 0.0,
) -> LinearSolution:
    """Solve ``(A^T A) x = A^T b`` with a method that factorizes ``A^T A``.

    Parameters
    ----------
    AtA : scipy.sparse.csc_array, shape (N, N)
        Normal matrix, both triangles stored (CHOLMOD reads the lower one: for ``cholmod``
        the lower triangle alone will do).
    Atb : ndarray, shape (N,)
    method : str
        A method of `SOLVERS` with ``factorizes == 'AtA'``.
    reuse : SymbolicCache, optional
        As in `solve`.
    seconds : float
        Time spent forming ``AtA`` and ``Atb``, reported as the ``normal_equations`` phase.

    Returns
    -------
    LinearSolution
        Its ``normal_equations`` phase is ``seconds``.

    Raises
    ------
    ValueError
        Unknown method, or one that factorizes ``A`` (it needs ``A`` itself: `solve`).
    SolverUnavailable, ProblemTooLarge
        As in `solve`.
    """
    spec = solver_spec(method)
    if spec.factorizes != "AtA":
        raise ValueError(f"{method} factorizes A itself; call solve(A, b, {method!r})")
    solution = spec.function(AtA, Atb, reuse)
    timings = {"normal_equations": seconds, **solution.timings}
    solution = dataclasses.replace(solution, timings=timings)
    assert solution.x.shape == (AtA.shape[1],), solution.x.shape
    return solution


def solve(
    A: scipy.sparse.sparray,
    b: np.ndarray,
    method: SolverName | str,
    *,
    reuse: SymbolicCache | None = None,
) -> LinearSolution:
    """Solve ``min_x ||A x - b||^2`` with the named method.

    Parameters
    ----------
    A : scipy sparse array, shape (M, N)
        Whitened system matrix of full column rank.
    b : ndarray, shape (M,)
        Whitened right-hand side.
    method : str
        One of `METHODS`.
    reuse : SymbolicCache, optional
        Keeps the symbolic analysis across calls with one sparsity pattern (``cholmod``
        only; the others ignore it).

    Returns
    -------
    LinearSolution

    Raises
    ------
    ValueError
        Unknown method, or shapes that do not match.
    SolverUnavailable
        The method's optional dependency is not installed.
    ProblemTooLarge
        ``pinv`` on a problem whose dense matrices would not fit in memory.
    """
    b = np.asarray(b, dtype=float)
    if A.ndim != 2 or b.shape != (A.shape[0],):
        raise ValueError(f"A has shape {A.shape} and b {b.shape}; expected (M, N) and (M,)")
    spec = solver_spec(method)
    if spec.factorizes == "AtA":
        if spec.module is not None and not is_available(method):
            raise SolverUnavailable(spec.requirement or f"{method} is not installed")
        solution = _with_normal_equations(A, b, method, reuse)
    else:
        solution = spec.function(A, b, reuse)
    assert solution.x.shape == (A.shape[1],), solution.x.shape
    return solution
