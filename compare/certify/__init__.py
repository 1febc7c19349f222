"""Global optimality of planar graph estimates: an SE-Sync-style certificate and escape.

- `relaxation`: the relaxed (chordal) cost ``f = xᵀ M x`` over unit rotation vectors, with
  landmarks in the translation block; `not_applicable` for bearing-range factors.
- `local_search.descend`: Riemannian Newton to a stationary point at any rank.
- `certificate.certify_point`: ``S = M - Lambda``, the Cholesky test of ``S + eta``, and
  ``lambda_min`` by shift-invert Lanczos; ``eta`` derived (stationarity, rounding).
- `staircase.escape`: lift along ``lambda_min``'s eigenvector, descend, certify, round.
- `run.certify_estimate`: the whole question for one estimate, refined in the exact chi2
  and judged by the agreement rule; `report` prints it.

docs/certificate.md explains the relaxation and what "certified" promises.
"""

from .certificate import Certificate as Certificate
from .certificate import certify_point as certify_point
from .relaxation import Relaxation as Relaxation
from .relaxation import not_applicable as not_applicable
from .relaxation import relaxation as relaxation
from .run import CertifyConfig as CertifyConfig
from .run import CertifyReport as CertifyReport
from .run import certify_estimate as certify_estimate
from .staircase import escape as escape
