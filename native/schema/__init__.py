"""The dataset contract: course datasets, state layout, results and planar pose graphs.

Types and validation only, no math: this is the one part of `native` that `slam_gtsam` may
import (`tests/test_architecture.py`), so that GTSAM's answer never comes from native's code.
"""

from .dataset import REQUIRED_KEYS as REQUIRED_KEYS
from .dataset import Dataset as Dataset
from .dataset import DatasetError as DatasetError
from .dataset import from_arrays as from_arrays
from .dataset import load as load
from .dataset import resolve_model as resolve_model
from .dataset import save as save
from .layout import StateLayout as StateLayout
from .npz_reader import NpzError as NpzError
from .npz_reader import ReadLimits as ReadLimits
from .npz_reader import read_npz as read_npz
from .pose_graph import FORMATS as FORMATS
from .pose_graph import GAUGES as GAUGES
from .pose_graph import FactorTable as FactorTable
from .pose_graph import Format as Format
from .pose_graph import Gauge as Gauge
from .pose_graph import PoseGraph as PoseGraph
from .pose_graph import PoseGraphError as PoseGraphError
from .pose_graph import PoseGraphEstimate as PoseGraphEstimate
from .results import FACTOR_KINDS as FACTOR_KINDS
from .results import MODELS as MODELS
from .results import Backend as Backend
from .results import FactorKind as FactorKind
from .results import IterationRecord as IterationRecord
from .results import MarginalBlocks as MarginalBlocks
from .results import Model as Model
from .results import Optimizer as Optimizer
from .results import Result as Result
from .results import RunId as RunId
from .results import marginal_ids as marginal_ids
