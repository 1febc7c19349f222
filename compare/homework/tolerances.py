"""How close a student's numbers must be to the reference's to pass, and why.

A correct course implementation differs from GTSAM by rounding only (~1e-13 relative on
every block we measured, the course's ``scipy.linalg.sqrtm`` included), while every
mistake the diagnoses know changes a block by O(1). The tolerances sit in between, far
from both.
"""

from __future__ import annotations

BLOCK_RTOL = 1e-7
"""Relative error allowed in one measurement's ``AᵢᵀAᵢ`` (Frobenius, relative to the
reference block) and ``Aᵢᵀbᵢ`` (relative to ``‖g‖ + sqrt(‖G‖)``, i.e. in units of a
one-sigma residual). Rounding gives ~1e-13 (1e-10 for bearing Jacobians at 1 cm range);
wrong covariances, signs, rows or columns give > 1e-2."""

HYPOTHESIS_RTOL = 1e-6
"""Relative error within which a failing block is said to *match* a diagnosis hypothesis
(e.g. "whitened with Σ_landmark"); looser than `BLOCK_RTOL` because the hypothesis is
rebuilt from unwhitened quantities."""

FUNCTION_ATOL = 1e-9
"""Absolute error allowed in a predicted measurement or a Jacobian entry from a probe
[m or rad, or their ratios]: these are a few flops of double precision on O(1..100) values
(observed ~1e-14)."""

FUNCTION_RTOL = 1e-9
"""Relative part of the same comparison (``atol + rtol * |reference|``)."""

FD_STEP = 1e-6
"""Central-difference step [m] for the finite-difference Jacobians: truncation error
O(h² |h'''|) and rounding O(eps / h) are both ~1e-10 at the probe ranges (>= 0.3 m)."""

FD_ATOL = 1e-5
"""Absolute error allowed between a Jacobian and its central differences: truncation and
rounding as in `FD_STEP`, with margin for short ranges where ``|h'''| ~ 1/r³``."""

INIT_ATOL = 1e-9
"""Absolute error allowed [m] between ``init_states`` and the course's rule (a cumulative
sum of up to thousands of odometry steps: rounding ~1e-12 m)."""

FACTOR_RTOL = 1e-8
"""Relative Frobenius error allowed in a factorization identity (``RᵀR = Eᵀ AᵀA E``,
``Pr AᵀA Pc = L U``) relative to ``‖AᵀA‖``: the backward error of sparse LU/QR is ~1e-15
times a growth factor; an identity that fails by more is a wrong factor, not rounding."""

LOGDET_RTOL = 1e-8
"""Relative error allowed in ``Σ log|U_ii|`` (or ``2 Σ log|R_ii|``) against
``log det(AᵀA)``, the identity left when a factor comes without its permutations."""

SOLVE_RTOL = 1e-6
"""Relative error allowed in ``x`` on the small general systems (condition numbers up to
~1e4 there, normal equations square it: 1e-8 worst rounding; wrong answers are O(1))."""
