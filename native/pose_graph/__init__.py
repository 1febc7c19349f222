"""Planar pose graphs with headings: SE(2), factors, linearization, the solver, starts, metrics.

The graph itself (`PoseGraph`, `FactorTable`) is schema (`native.schema.pose_graph`); this
package holds the math on it: `se2` (the group), `factors` (relative-pose, landmark-xy and
bearing-range residuals and Jacobians), `linearization` and `normal_equations` (whitened
blocks into ``AᵀA`` on a fixed structure), `solver` (Gauss-Newton and Levenberg-Marquardt),
the starts (`initialization` chains odometry, `chordal` relaxes rotations), `marginals`, and
`trajectory_metrics` (ATE/RPE, TUM files).
"""

from typing import TYPE_CHECKING

from ..lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "chordal_initialization": (".chordal", "chordal_initialization"),
    "initial_values": (".initialization", "initial_values"),
    "marginal_covariances": (".marginals", "marginal_covariances"),
    "PoseGraphSolverConfig": (".solver", "PoseGraphSolverConfig"),
    "solve_pose_graph": (".solver", "solve_pose_graph"),
}
"""Public name -> (module, attribute), imported on first use (`native.lazy_exports`): a
solve loads neither the chordal start nor the marginals' sparse linear algebra."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
    from .chordal import chordal_initialization as chordal_initialization
    from .initialization import initial_values as initial_values
    from .marginals import marginal_covariances as marginal_covariances
    from .solver import PoseGraphSolverConfig as PoseGraphSolverConfig
    from .solver import solve_pose_graph as solve_pose_graph
