"""What one linear least-squares solve returns (`LinearSolution`) and the errors it may raise
before solving (`SolverUnavailable`, `ProblemTooLarge`); shared by every method's module."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    from .cholmod import SymbolicCache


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
