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
from .tolerances import Tolerances as Tolerances
