"""Linear least-squares solvers and the nonlinear loop around them.

`registry` names every method (``solve(A, b, method)``, `SOLVERS`) and dispatches to
`direct` (the LU, QR via `spqr` (SuiteSparseQR) and pseudo-inverse solutions) and `cholmod`
(CHOLMOD, with `SymbolicCache` and `Prepermutation`); `solution` holds what a solve returns
(`LinearSolution`) and the errors it may raise; `fixed_pattern` is the CSC pattern both models
refill at every iteration (`csc_template`, `on_template`). `gauss_newton` is the Gauss-Newton /
Levenberg-Marquardt loop of the course model; `conditioning` estimates how many digits the
normal equations keep; `marginals` inverts ``AᵀA`` blocks.
"""

from .cholmod import SymbolicCache as SymbolicCache
from .registry import COURSE_METHODS as COURSE_METHODS
from .registry import METHODS as METHODS
from .registry import SOLVERS as SOLVERS
from .registry import SolverName as SolverName
from .registry import available_methods as available_methods
from .registry import is_available as is_available
from .registry import method_requirement as method_requirement
from .registry import solve as solve
from .registry import solve_normal_equations as solve_normal_equations
from .registry import solver_spec as solver_spec
from .solution import LinearSolution as LinearSolution
from .solution import ProblemTooLarge as ProblemTooLarge
from .solution import SolverUnavailable as SolverUnavailable
