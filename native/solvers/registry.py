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

This module is the registry (one `SolverSpec` per method in `SOLVERS`), the dispatch
(`solve`, `solve_normal_equations`) and one ``solve_<name>(A, b)`` per method. The solutions
themselves are in `native.solvers.direct` (LU, QR, pinv, spsolve) and `native.solvers.cholmod`;
the types of `solve`'s signature (`LinearSolution`, `SymbolicCache`, `SolverUnavailable`,
`ProblemTooLarge`) are importable from here as well as from their homes.
"""

from __future__ import annotations

import dataclasses
import importlib
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
import scipy.sparse

from .cholmod import INSTALL_CHOLMOD, cholmod_normal, import_cholmod
from .cholmod import SymbolicCache as SymbolicCache
from .direct import (
    INSTALL_SPARSEQR,
    check_pinv_memory,
    form_normal_equations,
    permuted_lu_substitution,
    pinv_normal,
    spqr_solution,
    spsolve_normal,
    superlu_normal,
)
from .solution import LinearSolution as LinearSolution
from .solution import ProblemTooLarge as ProblemTooLarge
from .solution import SolveFn
from .solution import SolverUnavailable as SolverUnavailable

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
            spsolve_normal,
            "AtA",
            "SuperLU COLAMD inside spsolve (no factor returned)",
            "scipy spsolve",
            "scipy.sparse.linalg.spsolve on the normal equations",
        ),
        SolverSpec(
            "pinv",
            pinv_normal,
            "AtA",
            "none (dense eigendecomposition)",
            "numpy",
            "numpy.linalg.pinv of the dense, symmetric AᵀA (hermitian=True: eigh); refused "
            "when it would not fit in memory",
        ),
        SolverSpec(
            "lu",
            superlu_normal("NATURAL"),
            "AtA",
            "SuperLU NATURAL",
            "SuperLU",
            "SuperLU of AᵀA, natural order",
            "U",
        ),
        SolverSpec(
            "lu_colamd",
            superlu_normal("COLAMD"),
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
            superlu_normal("COLAMD", permuted_lu_substitution),
            "AtA",
            _COLAMD_ATA,
            "SuperLU",
            "the course bonus: SuperLU COLAMD, then our own permuted substitutions",
            "U",
        ),
        SolverSpec(
            "lu_mmd",
            superlu_normal("MMD_AT_PLUS_A"),
            "AtA",
            "SuperLU MMD_AT_PLUS_A",
            "SuperLU",
            "SuperLU of AᵀA, permc_spec='MMD_AT_PLUS_A' (for a symmetric matrix)",
            "U",
        ),
        SolverSpec(
            "cholmod",
            cholmod_normal,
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


# --------------------------------------------------------------------------------------
# One function per method, on A
# --------------------------------------------------------------------------------------


def _with_normal_equations(
    A: scipy.sparse.sparray, b: np.ndarray, method: str, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """Form ``A^T A``, ``A^T b`` by a sparse product and solve them with ``method``."""
    AtA, Atb, t_normal = form_normal_equations(A, b)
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
        When `direct.pinv_memory_bytes` exceeds `direct.PINV_MEMORY_MARGIN` of the available memory
        (checked before ``A^T A`` is formed).
    """
    check_pinv_memory(A.shape[1])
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

    SuperLU computes ``Pr (A^T A) Pc = L U``; `direct.permuted_lu_substitution` applies ``Pr``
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
    return spqr_solution(A, b, "NATURAL")


def solve_qr_colamd(A: scipy.sparse.sparray, b: np.ndarray) -> LinearSolution:
    """SuiteSparseQR of ``A E`` with E from COLAMD on the columns of ``A``; returns R.

    ``||A x - b||^2 = ||R E^T x - z||^2 + ||e||^2``: solve ``R x' = z``, then ``x = E x'``
    (``x[E[k]] = x'[k]``). Much less fill in R than the natural order.
    """
    return spqr_solution(A, b, "COLAMD")


def solve_cholmod(
    A: scipy.sparse.sparray, b: np.ndarray, *, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """CHOLMOD simplicial Cholesky ``(A^T A)[p][:, p] = L L^T``; returns L.

    The symmetric positive-definite ``A^T A`` is what Cholesky is for: half the work of LU
    and an ordering made for symmetric matrices — AMD, or METIS from
    `cholmod.CHOLMOD_METIS_MIN_COLS` unknowns on (`cholmod.CHOLMOD_METIS_MIN_COLS_REPEATED` with a
    ``SymbolicCache(repeated=True)``, as Gauss-Newton uses). Simplicial rather than
    supernodal: here the supernodal BLAS-3 path does not pay off (2d_linear, CPU time,
    OpenBLAS serial: simplicial AMD factorizes in 7 ms, supernodal in 19-29 ms with AMD
    and 2 s with the natural order; reference BLAS: 9 vs 17 ms), and at 220k unknowns
    simplicial METIS factorizes in 1.1 s against supernodal's 1.6 s (reference BLAS). A
    repeated run from `cholmod.CHOLMOD_SUPERNODAL_MIN_COLS_REPEATED` unknowns is supernodal with
    NESDIS, where OpenBLAS makes it the faster one. With ``reuse`` the
    symbolic analysis of a repeated sparsity pattern is done once (timings ``analyze``
    then 0). Needs scikit-sparse (`SolverUnavailable` otherwise).
    """
    import_cholmod()
    return _with_normal_equations(A, b, "cholmod", reuse)
