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

Every public name is imported on first use (PEP 562, `native.lazy_exports`): ``import native``
loads neither scipy's linear algebra nor the solvers until one of them is asked for.
"""

from typing import TYPE_CHECKING

from .lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "ZeroRangeError": (".course.bearing_range", "ZeroRangeError"),
    "bearing_range": (".course.bearing_range", "bearing_range"),
    "bearing_range_D_pose_landmark": (".course.bearing_range", "bearing_range_D_pose_landmark"),
    "wrap_angle": (".course.bearing_range", "wrap_angle"),
    "initial_state": (".course.initialization", "initial_state"),
    "PriorWeight": (".course.linear_system", "PriorWeight"),
    "assemble_whitened_system": (".course.linear_system", "assemble_whitened_system"),
    "build_linear_system": (".course.linear_system", "build_linear_system"),
    "cost": (".course.linearization", "cost"),
    "linearize": (".course.linearization", "linearize"),
    "sqrt_information": (".course.noise", "sqrt_information"),
    "whiten": (".course.noise", "whiten"),
    "rmse": (".figures.summary", "rmse"),
    "solve_table": (".figures.summary", "solve_table"),
    "PoseGraphSolverConfig": (".pose_graph.solver", "PoseGraphSolverConfig"),
    "solve_pose_graph": (".pose_graph.solver", "solve_pose_graph"),
    "Dataset": (".schema.dataset", "Dataset"),
    "DatasetError": (".schema.dataset", "DatasetError"),
    "IterationRecord": (".schema.dataset", "IterationRecord"),
    "Result": (".schema.dataset", "Result"),
    "StateLayout": (".schema.dataset", "StateLayout"),
    "from_arrays": (".schema.dataset", "from_arrays"),
    "load": (".schema.dataset", "load"),
    "save": (".schema.dataset", "save"),
    "FactorTable": (".schema.pose_graph", "FactorTable"),
    "PoseGraph": (".schema.pose_graph", "PoseGraph"),
    "PoseGraphError": (".schema.pose_graph", "PoseGraphError"),
    "PoseGraphEstimate": (".schema.pose_graph", "PoseGraphEstimate"),
    "GaussNewtonConfig": (".solvers.gauss_newton", "GaussNewtonConfig"),
    "gauss_newton": (".solvers.gauss_newton", "gauss_newton"),
    "METHODS": (".solvers.registry", "METHODS"),
    "LinearSolution": (".solvers.registry", "LinearSolution"),
    "ProblemTooLarge": (".solvers.registry", "ProblemTooLarge"),
    "SolverName": (".solvers.registry", "SolverName"),
    "SolverUnavailable": (".solvers.registry", "SolverUnavailable"),
    "SymbolicCache": (".solvers.registry", "SymbolicCache"),
    "available_methods": (".solvers.registry", "available_methods"),
    "solve": (".solvers.registry", "solve"),
    "solve_linear": (".linear", "solve_linear"),
}
"""Public name -> (module, attribute). ``solve_linear`` lives in the course entry point
`native.linear`, which ``python -m native.linear`` must be able to run as ``__main__``
without finding it already imported."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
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
    from .linear import solve_linear as solve_linear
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
    from .solvers.gauss_newton import GaussNewtonConfig as GaussNewtonConfig
    from .solvers.gauss_newton import gauss_newton as gauss_newton
    from .solvers.registry import METHODS as METHODS
    from .solvers.registry import LinearSolution as LinearSolution
    from .solvers.registry import ProblemTooLarge as ProblemTooLarge
    from .solvers.registry import SolverName as SolverName
    from .solvers.registry import SolverUnavailable as SolverUnavailable
    from .solvers.registry import SymbolicCache as SymbolicCache
    from .solvers.registry import available_methods as available_methods
    from .solvers.registry import solve as solve
