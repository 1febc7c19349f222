"""compare: proves that `native` and `slam_gtsam` agree, or says where they do not.

Imports both pipelines; nothing imports `compare`. Subpackages by concern: `checks` (the
agreement engine), `faults` (mistakes injected to prove the checks can fail), `pipeline`
(the main job's orchestration), `report`, `bench`, `homework`, `cli`; `errors` is the
exception root, `tolerances` and `config` the thresholds.
"""

from native.solvers.marginals import native_marginals as native_marginals

from .checks import Agreement as Agreement
from .checks import Criterion as Criterion
from .checks import Diagnosis as Diagnosis
from .checks import IterationCheck as IterationCheck
from .checks import LinearizationCheck as LinearizationCheck
from .checks import MarginalCheck as MarginalCheck
from .checks import MatrixResult as MatrixResult
from .checks import VariableDifference as VariableDifference
from .checks import agree as agree
from .checks import assert_agreement as assert_agreement
from .checks import compare_iterations as compare_iterations
from .checks import compare_linearization as compare_linearization
from .checks import compare_marginals as compare_marginals
from .checks import diagnose as diagnose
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
from .tolerances import Tolerances as Tolerances
