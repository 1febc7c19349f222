"""slam_gtsam: the reference side — the same datasets solved as GTSAM factor graphs.

Imports only the dataset schema (`native.schema.dataset`) from `native`, never its math. GTSAM
idiom (camelCase, pybind objects) stays inside this package: the public functions take and
return numpy arrays and `native.schema.dataset` types.
"""

from .config import LINEAR_SOLVERS as LINEAR_SOLVERS
from .config import OPTIMIZERS as OPTIMIZERS
from .config import ORDERINGS as ORDERINGS
from .config import ConfigError as ConfigError
from .config import GtsamConfig as GtsamConfig
from .config import configurations as configurations
from .errors import GtsamError as GtsamError
from .errors import IndeterminantSystem as IndeterminantSystem
from .errors import check_constrained as check_constrained
from .graph import FactorGraph as FactorGraph
from .graph import build_graph as build_graph
from .graph import course_cost as course_cost
from .initialization import initial_state as initial_state
from .keys import landmark_key as landmark_key
from .keys import natural_ordering as natural_ordering
from .keys import pose_key as pose_key
from .linearization import FactorBlocks as FactorBlocks
from .linearization import bearing_range as bearing_range
from .linearization import linear_system as linear_system
from .linearization import linearize_factors as linearize_factors
from .marginals import MarginalBlocks as MarginalBlocks
from .marginals import marginals as marginals
from .optimize import solve as solve
from .pose_graph import LoaderComparison as LoaderComparison
from .pose_graph import PoseGraphGtsamConfig as PoseGraphGtsamConfig
from .pose_graph import compare_with_gtsam_loader as compare_with_gtsam_loader
from .pose_graph import solve_pose_graph_gtsam as solve_pose_graph_gtsam
from .values import state_from_values as state_from_values
from .values import values_from_state as values_from_state
