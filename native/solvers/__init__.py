"""Linear least-squares solvers and the nonlinear loop around them.

`registry` names every method (``solve(A, b, method)``, `SOLVERS`) and dispatches to the
LU, QR (`spqr`, SuiteSparseQR), pseudo-inverse and CHOLMOD paths; `gauss_newton` is the
Gauss-Newton / Levenberg-Marquardt loop of the course model; `conditioning` estimates how many
digits the normal equations keep; `marginals` inverts ``AᵀA`` blocks.
"""

from .registry import COURSE_METHODS as COURSE_METHODS
from .registry import METHODS as METHODS
from .registry import SOLVERS as SOLVERS
from .registry import LinearSolution as LinearSolution
from .registry import ProblemTooLarge as ProblemTooLarge
from .registry import SolverName as SolverName
from .registry import SolverUnavailable as SolverUnavailable
from .registry import SymbolicCache as SymbolicCache
from .registry import available_methods as available_methods
from .registry import is_available as is_available
from .registry import method_requirement as method_requirement
from .registry import solve as solve
from .registry import solve_normal_equations as solve_normal_equations
from .registry import solver_spec as solver_spec
