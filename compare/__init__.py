"""compare: proves that `native` and `slam_gtsam` agree, or says where they do not.

Imports both pipelines; nothing imports `compare`.
"""

from .agreement import Agreement as Agreement
from .agreement import Criterion as Criterion
from .agreement import VariableDifference as VariableDifference
from .agreement import agree as agree
from .agreement import assert_agreement as assert_agreement
from .config import ConfigError as ConfigError
from .config import load_tolerances as load_tolerances
from .diagnostics import Diagnosis as Diagnosis
from .diagnostics import diagnose as diagnose
from .faults import FAULTS as FAULTS
from .faults import DatasetComparison as DatasetComparison
from .faults import Fault as Fault
from .faults import FaultReport as FaultReport
from .faults import compare_dataset as compare_dataset
from .faults import inject as inject
from .iterations import IterationCheck as IterationCheck
from .iterations import compare_iterations as compare_iterations
from .linearization import LinearizationCheck as LinearizationCheck
from .linearization import compare_linearization as compare_linearization
from .marginals import MarginalCheck as MarginalCheck
from .marginals import compare_marginals as compare_marginals
from .marginals import native_marginals as native_marginals
from .matrix import MatrixResult as MatrixResult
from .matrix import run_matrix as run_matrix
from .tolerances import Tolerances as Tolerances
