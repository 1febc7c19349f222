"""Sparse Cholesky for the certificate: CHOLMOD (scikit-sparse), simplicial ``LDLᵀ``.

The matrix is positive definite, to the factorization's rounding, iff every pivot ``D_ii``
is positive: that is the test the certificate relies on (`compare.certify.certificate`).
With every ``D_ii > 0``, ``L D Lᵀ = (L D^½)(L D^½)ᵀ`` is a Cholesky factorization, and its
backward error is Cholesky's. (Simplicial ``LDLᵀ`` is about twice as fast as supernodal
``LLᵀ`` on these graphs: 5.2 against 10.8 ms on intel-freiburg's Newton system, measured.)
One symbolic analysis per pattern serves every shift (``A + beta I``).

Reference: Chen, Davis, Hager, Rajamanickam, *CHOLMOD* (ACM TOMS 2008); Higham, *Accuracy and
Stability of Numerical Algorithms* (2002), Thm 10.3 (the backward error of the factor).
"""

from __future__ import annotations

import warnings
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
            self._factor = self._cholmod.analyze(self._A, mode="simplicial")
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
        D = np.asarray(self._factor.D())
        self.ok = bool(np.all(D > 0) and np.all(np.isfinite(D)))
        return self.ok

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``(A + beta I)⁻¹ b`` with the last successful factor."""
        if not self.ok:
            raise RuntimeError("no positive definite factor to solve with")
        return np.asarray(self._factor(b))

    def LD(self) -> tuple[scipy.sparse.csc_array, np.ndarray]:
        """The factor's unit lower ``L`` and pivots ``D`` (rows permuted by CHOLMOD's ``P``)."""
        L, D = self._factor.L_D()
        return scipy.sparse.csc_array(L), np.asarray(D.diagonal())
