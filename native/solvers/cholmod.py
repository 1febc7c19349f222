"""CHOLMOD's Cholesky of the normal equations, and what makes a run of them cheap.

``(A^T A)[p][:, p] = L L^T`` with a fill-reducing ``p`` (AMD, METIS, or NESDIS for large runs:
`SymbolicCache.choice`). `SymbolicCache` keeps the symbolic analysis of one sparsity pattern
across Gauss-Newton's iterations; for variables of several columns whose components are coupled
(`coupled_variables`), `Prepermutation` orders whole variables before CHOLMOD sees the matrix.
`cholmod_normal` is the registry's solve function; `native.solvers.registry.solve_cholmod` the
public one on ``A``.
"""

from __future__ import annotations

import hashlib
import importlib
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
import scipy.sparse

from .solution import LinearSolution, SolverUnavailable

INSTALL_CHOLMOD = (
    "cholmod needs scikit-sparse: apt-get install libsuitesparse-dev, then "
    "pip install 'scikit-sparse==0.4.16'"
)
"""What to install for ``cholmod`` (its `SolverUnavailable` message)."""


def import_cholmod() -> Any:
    """The ``sksparse.cholmod`` module; `SolverUnavailable` naming what to install if absent."""
    try:
        return importlib.import_module("sksparse.cholmod")
    except (ImportError, OSError):
        raise SolverUnavailable(INSTALL_CHOLMOD) from None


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


def cholmod_normal(
    AtA: scipy.sparse.csc_array, Atb: np.ndarray, reuse: SymbolicCache | None = None
) -> LinearSolution:
    """Solve ``AtA x = Atb`` by CHOLMOD with the ordering and mode of ``reuse``'s
    `SymbolicCache.choice` (a fresh cache when None); `numpy.linalg.LinAlgError` when
    ``AtA`` is not positive definite in double precision."""
    cholmod = import_cholmod()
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
