"""Linear least-squares solvers and the nonlinear loop around them.

`registry` names every method (``solve(A, b, method)``, `SOLVERS`) and dispatches to
`direct` (the LU, QR via `spqr` (SuiteSparseQR) and pseudo-inverse solutions) and `cholmod`
(CHOLMOD, with `SymbolicCache` and `Prepermutation`); `solution` holds what a solve returns
(`LinearSolution`) and the errors it may raise; `fixed_pattern` is the CSC pattern both models
refill at every iteration (`csc_template`, `on_template`). `gauss_newton` is the Gauss-Newton /
Levenberg-Marquardt loop of the course model; `conditioning` estimates how many digits the
normal equations keep; `marginals` inverts ``AᵀA`` blocks.
"""

from typing import TYPE_CHECKING

from ..lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "SymbolicCache": (".cholmod", "SymbolicCache"),
    "COURSE_METHODS": (".registry", "COURSE_METHODS"),
    "METHODS": (".registry", "METHODS"),
    "SOLVERS": (".registry", "SOLVERS"),
    "SolverName": (".registry", "SolverName"),
    "available_methods": (".registry", "available_methods"),
    "is_available": (".registry", "is_available"),
    "method_requirement": (".registry", "method_requirement"),
    "solve": (".registry", "solve"),
    "solve_normal_equations": (".registry", "solve_normal_equations"),
    "solver_spec": (".registry", "solver_spec"),
    "LinearSolution": (".solution", "LinearSolution"),
    "ProblemTooLarge": (".solution", "ProblemTooLarge"),
    "SolverUnavailable": (".solution", "SolverUnavailable"),
}
"""Public name -> (module, attribute), imported on first use (`native.lazy_exports`): the
registry's SuperLU, QR and pinv paths import scipy's sparse linear algebra only when run."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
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
