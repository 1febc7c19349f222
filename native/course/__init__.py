"""The course's two models: linear (``l - r``) and bearing-range, on robot positions.

Measurement functions and their Jacobians (`bearing_range`, `linear_system`), whitening
(`noise`), the whitened system and its linearization (`linear_system`, `linearization`), the
fixed sparsity structure of ``AᵀA`` reused across Gauss-Newton steps (`structure`), and the
odometry-chained start (`initialization`).
"""

from .bearing_range import ZeroRangeError as ZeroRangeError
from .bearing_range import bearing_range as bearing_range
from .bearing_range import bearing_range_D_pose_landmark as bearing_range_D_pose_landmark
from .bearing_range import wrap_angle as wrap_angle
from .initialization import chain_odometry as chain_odometry
from .initialization import initial_state as initial_state
from .linear_system import PriorWeight as PriorWeight
from .linear_system import assemble_whitened_system as assemble_whitened_system
from .linear_system import build_linear_system as build_linear_system
from .linearization import WhitenedBlocks as WhitenedBlocks
from .linearization import cost as cost
from .linearization import linearize as linearize
from .noise import sqrt_information as sqrt_information
from .noise import whiten as whiten
