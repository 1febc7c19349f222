"""native: a handwritten numpy/scipy pipeline for 2D SLAM least squares.

Depends on numpy and scipy (and `sparseqr` for the QR solvers) only.
"""

from .bearing_range import ZeroRangeError as ZeroRangeError
from .bearing_range import bearing_range as bearing_range
from .bearing_range import bearing_range_D_pose_landmark as bearing_range_D_pose_landmark
from .bearing_range import wrap_angle as wrap_angle
from .dataset import Dataset as Dataset
from .dataset import DatasetError as DatasetError
from .dataset import IterationRecord as IterationRecord
from .dataset import Result as Result
from .dataset import StateLayout as StateLayout
from .dataset import from_arrays as from_arrays
from .dataset import load as load
from .dataset import save as save
from .gauss_newton import GaussNewtonConfig as GaussNewtonConfig
from .gauss_newton import gauss_newton as gauss_newton
from .initialization import initial_state as initial_state
from .linear_system import PriorWeight as PriorWeight
from .linear_system import assemble_whitened_system as assemble_whitened_system
from .linear_system import build_linear_system as build_linear_system
from .linearization import cost as cost
from .linearization import linearize as linearize
from .noise import sqrt_information as sqrt_information
from .noise import whiten as whiten
from .pose_graph import FactorTable as FactorTable
from .pose_graph import PoseGraph as PoseGraph
from .pose_graph import PoseGraphError as PoseGraphError
from .pose_graph import PoseGraphEstimate as PoseGraphEstimate
from .pose_graph_solver import PoseGraphSolverConfig as PoseGraphSolverConfig
from .pose_graph_solver import solve_pose_graph as solve_pose_graph
from .solvers import METHODS as METHODS
from .solvers import LinearSolution as LinearSolution
from .solvers import ProblemTooLarge as ProblemTooLarge
from .solvers import SolverName as SolverName
from .solvers import SolverUnavailable as SolverUnavailable
from .solvers import SymbolicCache as SymbolicCache
from .solvers import available_methods as available_methods
from .solvers import solve as solve
from .summary import rmse as rmse
from .summary import solve_table as solve_table


def __getattr__(name: str) -> object:
    # `solve_linear` lives in the course entry point `native.linear`; importing it here
    # eagerly would make ``python -m native.linear`` warn that the module is already in
    # sys.modules, so it is resolved on first use (PEP 562).
    if name == "solve_linear":
        from .linear import solve_linear

        return solve_linear
    raise AttributeError(f"module 'native' has no attribute {name!r}")
