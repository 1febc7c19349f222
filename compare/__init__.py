"""compare: proves that `native` and `slam_gtsam` agree, or says where they do not.

Imports both pipelines; nothing imports `compare`. Subpackages by concern: `problem` (the
one problem model every check judges in), `checks` (the agreement rule and the checks),
`faults` (mistakes injected to prove the checks can fail), `pipeline` (the main job's
orchestration), `report`, `bench`, `homework`, `cli`; `errors` is the exception root,
`tolerances` and `config` the thresholds.
"""

from typing import TYPE_CHECKING

from native.lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "native_marginals": ("native.solvers.marginals", "native_marginals"),
    "Agreement": (".checks", "Agreement"),
    "Criterion": (".checks", "Criterion"),
    "Diagnosis": (".checks", "Diagnosis"),
    "Judge": (".checks", "Judge"),
    "Optimality": (".checks", "Optimality"),
    "optimality": (".checks", "optimality"),
    "Estimate": (".problem", "Estimate"),
    "Problem": (".problem", "Problem"),
    "course_problem": (".problem", "course_problem"),
    "pose_graph_problem": (".problem", "pose_graph_problem"),
    "IterationCheck": (".checks", "IterationCheck"),
    "LinearizationCheck": (".checks", "LinearizationCheck"),
    "MarginalCheck": (".checks", "MarginalCheck"),
    "MatrixResult": (".checks", "MatrixResult"),
    "VariableDifference": (".checks", "VariableDifference"),
    "agree": (".checks", "agree"),
    "assert_agreement": (".checks", "assert_agreement"),
    "compare_iterations": (".checks", "compare_iterations"),
    "compare_linearization": (".checks", "compare_linearization"),
    "compare_marginals": (".checks", "compare_marginals"),
    "diagnose": (".checks", "diagnose"),
    "run_matrix": (".checks", "run_matrix"),
    "ConfigError": (".config", "ConfigError"),
    "load_tolerances": (".config", "load_tolerances"),
    "CompareError": (".errors", "CompareError"),
    "UsageError": (".errors", "UsageError"),
    "FAULTS": (".faults", "FAULTS"),
    "Fault": (".faults", "Fault"),
    "FaultReport": (".faults", "FaultReport"),
    "inject": (".faults", "inject"),
    "DatasetComparison": (".pipeline", "DatasetComparison"),
    "compare_dataset": (".pipeline", "compare_dataset"),
    "Tolerances": (".tolerances", "Tolerances"),
}
"""Public name -> (module, attribute): imported on first use (PEP 562), so that importing
this package costs nothing until a name is used."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
    from native.solvers.marginals import native_marginals as native_marginals

    from .checks import Agreement as Agreement
    from .checks import Criterion as Criterion
    from .checks import Diagnosis as Diagnosis
    from .checks import IterationCheck as IterationCheck
    from .checks import Judge as Judge
    from .checks import LinearizationCheck as LinearizationCheck
    from .checks import MarginalCheck as MarginalCheck
    from .checks import MatrixResult as MatrixResult
    from .checks import Optimality as Optimality
    from .checks import VariableDifference as VariableDifference
    from .checks import agree as agree
    from .checks import assert_agreement as assert_agreement
    from .checks import compare_iterations as compare_iterations
    from .checks import compare_linearization as compare_linearization
    from .checks import compare_marginals as compare_marginals
    from .checks import diagnose as diagnose
    from .checks import optimality as optimality
    from .checks import run_matrix as run_matrix
    from .config import ConfigError as ConfigError
    from .config import load_tolerances as load_tolerances
    from .errors import CompareError as CompareError
    from .errors import UsageError as UsageError
    from .faults import FAULTS as FAULTS
    from .faults import Fault as Fault
    from .faults import FaultReport as FaultReport
    from .faults import inject as inject
    from .pipeline import DatasetComparison as DatasetComparison
    from .pipeline import compare_dataset as compare_dataset
    from .problem import Estimate as Estimate
    from .problem import Problem as Problem
    from .problem import course_problem as course_problem
    from .problem import pose_graph_problem as pose_graph_problem
    from .tolerances import Tolerances as Tolerances
