"""native: a handwritten numpy/scipy pipeline for 2D SLAM least squares.

Depends on numpy and scipy (and the SuiteSparse bindings for QR and CHOLMOD) only. By concept:

- `native.schema`: the contract (course datasets, state layout, results, pose graphs, bounded
  ``.npz`` reading); the only part of `native` that `slam_gtsam` imports;
- `native.course`: the course's linear and bearing-range models (measurements, Jacobians,
  whitening, the whitened system, its fixed structure, the odometry start);
- `native.pose_graph`: planar pose graphs with headings (SE(2), factors, linearization, normal
  equations, solver, starts, marginals, trajectory metrics);
- `native.solvers`: the linear solver registry (LU, QR/SPQR, pinv, CHOLMOD) and Gauss-Newton;
- `native.io`: pose-graph file formats (g2o, TORO, iSAM, GTSAM) in and out;
- `native.figures`: plots and summary tables; `native.simulate`: the project's datasets;
  `native.timing`: timing helpers;
- `native.linear`, `native.nonlinear`, `native.benchmark`: the course's entry points
  (``python -m native.linear ...``).
"""

from .course.bearing_range import ZeroRangeError as ZeroRangeError
from .course.bearing_range import bearing_range as bearing_range
from .course.bearing_range import bearing_range_D_pose_landmark as bearing_range_D_pose_landmark
from .course.bearing_range import wrap_angle as wrap_angle
from .course.initialization import initial_state as initial_state
from .course.linear_system import PriorWeight as PriorWeight
from .course.linear_system import assemble_whitened_system as assemble_whitened_system
from .course.linear_system import build_linear_system as build_linear_system
from .course.linearization import cost as cost
from .course.linearization import linearize as linearize
from .course.noise import sqrt_information as sqrt_information
from .course.noise import whiten as whiten
from .figures.summary import rmse as rmse
from .figures.summary import solve_table as solve_table
from .pose_graph.solver import PoseGraphSolverConfig as PoseGraphSolverConfig
from .pose_graph.solver import solve_pose_graph as solve_pose_graph
from .schema.dataset import Dataset as Dataset
from .schema.dataset import DatasetError as DatasetError
from .schema.dataset import IterationRecord as IterationRecord
from .schema.dataset import Result as Result
from .schema.dataset import StateLayout as StateLayout
from .schema.dataset import from_arrays as from_arrays
from .schema.dataset import load as load
from .schema.dataset import save as save
from .schema.pose_graph import FactorTable as FactorTable
from .schema.pose_graph import PoseGraph as PoseGraph
from .schema.pose_graph import PoseGraphError as PoseGraphError
from .schema.pose_graph import PoseGraphEstimate as PoseGraphEstimate
from .solvers.cholmod import SymbolicCache as SymbolicCache
from .solvers.gauss_newton import GaussNewtonConfig as GaussNewtonConfig
from .solvers.gauss_newton import gauss_newton as gauss_newton
from .solvers.registry import METHODS as METHODS
from .solvers.registry import SolverName as SolverName
from .solvers.registry import available_methods as available_methods
from .solvers.registry import solve as solve
from .solvers.solution import LinearSolution as LinearSolution
from .solvers.solution import ProblemTooLarge as ProblemTooLarge
from .solvers.solution import SolverUnavailable as SolverUnavailable


def __getattr__(name: str) -> object:
    # `solve_linear` lives in the course entry point `native.linear`; importing it here
    # eagerly would make ``python -m native.linear`` warn that the module is already in
    # sys.modules, so it is resolved on first use (PEP 562).
    if name == "solve_linear":
        from .linear import solve_linear

        return solve_linear
    raise AttributeError(f"module 'native' has no attribute {name!r}")
