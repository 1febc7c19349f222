"""Sparse Cholesky for the certificate: CHOLMOD (scikit-sparse), supernodal ``LLᵀ``.

A supernodal factorization stops at the first non-positive pivot, so whether it succeeds
is the test of positive definiteness the certificate relies on (`compare.certify.certificate`).
One symbolic analysis per pattern serves every shift (``A + beta I``).

Reference: Chen, Davis, Hager, Rajamanickam, *CHOLMOD* (ACM TOMS 2008); Higham, *Accuracy and
Stability of Numerical Algorithms* (2002), Thm 10.3 (the backward error of the factor).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import scipy.sparse

from ..errors import UsageError

INSTALL = (
    "certify needs CHOLMOD (scikit-sparse): run .ci/setup as root, or apt-get install "
    "libsuitesparse-dev and pip install scikit-sparse"
)


def _cholmod() -> Any:
    try:
        from sksparse import cholmod
    except ImportError:
        raise UsageError(INSTALL) from None
    return cholmod


class Cholesky:
    """The factor of ``A + beta I`` for one sparsity pattern and any ``beta``."""

    def __init__(self, A: scipy.sparse.sparray) -> None:
        self._cholmod = _cholmod()
        self._A = scipy.sparse.csc_matrix(A)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", self._cholmod.CholmodTypeConversionWarning)
            self._factor = self._cholmod.analyze(self._A, mode="supernodal")
        self.ok = False

    def refactor(self, beta: float = 0.0, A: scipy.sparse.sparray | None = None) -> bool:
        """Factor ``A + beta I`` (``A`` of the analysed pattern, default the first);
        whether it is positive definite to CHOLMOD."""
        if A is not None:
            self._A = scipy.sparse.csc_matrix(A)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", self._cholmod.CholmodTypeConversionWarning)
                self._factor.cholesky_inplace(self._A, beta=beta)
        except self._cholmod.CholmodNotPositiveDefiniteError:
            self.ok = False
            return False
        self.ok = True
        return True

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``(A + beta I)⁻¹ b`` with the last successful factor."""
        if not self.ok:
            raise RuntimeError("no positive definite factor to solve with")
        return np.asarray(self._factor(b))

    def L(self) -> scipy.sparse.csc_array:
        """The factor's ``L`` (rows permuted by `P`)."""
        return scipy.sparse.csc_array(self._factor.L())


def factor(
    A: scipy.sparse.sparray, shift: float = 0.0
) -> Callable[[np.ndarray], np.ndarray] | None:
    """``b -> (A + shift I)⁻¹ b``, or None when ``A + shift I`` is not positive definite."""
    chol = Cholesky(A)
    return chol.solve if chol.refactor(shift) else None
