"""The checks: each sets a native result or linearization beside GTSAM's and judges it.

`optimality` (an estimate's Newton decrement in the exact cost and the chi2 resolution
there, from floating-point bounds), `agreement` (the rule: estimates and cost, any problem
of `compare.problem`), `criteria` (the records), `linearization` (per-factor ``AᵢᵀAᵢ``,
``Aᵢᵀbᵢ``), `iterations` (per-iteration cost), `marginals` (2×2 covariance blocks), `matrix`
(every native solver × GTSAM configuration, with all of the above) and `diagnostics` (where
a failing matrix disagrees, in words). A new check is one module here returning a
`agreement.Check` record, called from `matrix.run_matrix`. Pose graphs: `pose_graph`
(`compare_pose_graph`: estimates and the reader), `pose_graph_linearization` (per factor, by
kind) and `pose_graph_depth` (iterations, marginals, the native side).
"""

from typing import TYPE_CHECKING

from native.lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "Agreement": (".agreement", "Agreement"),
    "Check": (".agreement", "Check"),
    "Criterion": (".agreement", "Criterion"),
    "Judge": (".agreement", "Judge"),
    "VariableDifference": (".agreement", "VariableDifference"),
    "agree": (".agreement", "agree"),
    "assert_agreement": (".agreement", "assert_agreement"),
    "Diagnosis": (".diagnostics", "Diagnosis"),
    "diagnose": (".diagnostics", "diagnose"),
    "IterationCheck": (".iterations", "IterationCheck"),
    "compare_iterations": (".iterations", "compare_iterations"),
    "LinearizationCheck": (".linearization", "LinearizationCheck"),
    "compare_linearization": (".linearization", "compare_linearization"),
    "MarginalCheck": (".marginals", "MarginalCheck"),
    "compare_marginals": (".marginals", "compare_marginals"),
    "MatrixResult": (".matrix", "MatrixResult"),
    "run_matrix": (".matrix", "run_matrix"),
    "Optimality": (".optimality", "Optimality"),
    "optimality": (".optimality", "optimality"),
}
"""Public name -> (module, attribute), imported on first use (`native.lazy_exports`):
``verify`` reaches `optimality` and `agreement` without loading the matrix, its
diagnostics and the solve bounds."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
    from .agreement import Agreement as Agreement
    from .agreement import Check as Check
    from .agreement import Criterion as Criterion
    from .agreement import Judge as Judge
    from .agreement import VariableDifference as VariableDifference
    from .agreement import agree as agree
    from .agreement import assert_agreement as assert_agreement
    from .diagnostics import Diagnosis as Diagnosis
    from .diagnostics import diagnose as diagnose
    from .iterations import IterationCheck as IterationCheck
    from .iterations import compare_iterations as compare_iterations
    from .linearization import LinearizationCheck as LinearizationCheck
    from .linearization import compare_linearization as compare_linearization
    from .marginals import MarginalCheck as MarginalCheck
    from .marginals import compare_marginals as compare_marginals
    from .matrix import MatrixResult as MatrixResult
    from .matrix import run_matrix as run_matrix
    from .optimality import Optimality as Optimality
    from .optimality import optimality as optimality
