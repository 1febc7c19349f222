"""The reference side for planar pose graphs: a `native.schema.pose_graph.PoseGraph` as a GTSAM
factor graph, solved by GTSAM's optimizers; and GTSAM's own reading of the file.

Factors are GTSAM's C++ ones: ``BetweenFactorPose2`` (relative pose),
``BearingRangeFactor2D`` (bearing-range), ``PriorFactorPose2`` (gauge ``prior``) or
``NonlinearEqualityPose2`` (gauge ``fixed``), each with
``noiseModel.Gaussian.Information(Omega)``. The wrapper has no pose-to-point factor
(``PoseToPointFactor`` is not wrapped), so the landmark-in-robot-frame factor is a
``gtsam.CustomFactor`` whose error and Jacobians are GTSAM's C++ ``Pose2.transformTo(point,
H_pose, H_point)`` minus the measurement: the math is GTSAM's, only the glue is Python. It
costs a Python call per factor per linearization (~10 us each; 257 factors on
simulation-pose-landmark).

Keys: pose i -> i, landmark j -> n_poses + j, so GTSAM's sorted-key order is the native
column order (`native.schema.pose_graph.PoseGraphLayout`). Imports only the schema modules of
`native` (`native.schema.pose_graph`, `native.schema.dataset`), never its math.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import gtsam
import numpy as np
import scipy.sparse

from native.schema import IterationRecord, PoseGraph, PoseGraphEstimate

from .config import ORDERINGS, GtsamConfig
from .errors import pose_graph_errors
from .optimize import make_optimizer, optimizer_params
from .values import check_rows

Iterated = Callable[[int, np.ndarray, np.ndarray], None]
"""``(iteration, poses (n, 3), landmarks (m, 2)) -> None``: sees GTSAM's iterate after each
``iterate()`` of `solve_pose_graph_gtsam`."""

POSE_GRAPH_OPTIMIZERS: tuple[str, ...] = ("gn", "lm", "dogleg")
"""GTSAM optimizers that apply to a pose graph."""

GTSAM_STEP_NOISE = 1e-9
"""Relative error increase up to which GTSAM's last iteration counts as converged: its
``Pose2::Logmap`` cancellation makes the error noisy at ~1e-10 relative near the optimum
(intel-freiburg: +3e-11 at GN's last step), so a larger increase is a real one."""


def pose_key(graph: PoseGraph, i: int) -> int:
    """GTSAM key of pose index ``i``."""
    return int(i)


def landmark_key(graph: PoseGraph, j: int) -> int:
    """GTSAM key of landmark index ``j`` (after every pose)."""
    return graph.n_poses + int(j)


def _landmark_xy_factor(
    key_pose: int, key_point: int, z: np.ndarray, noise: gtsam.noiseModel.Base
) -> gtsam.CustomFactor:
    """``pose.transformTo(point) - z`` as a CustomFactor over GTSAM's own Jacobians."""
    measured = np.array(z, dtype=float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Any | None) -> np.ndarray:
        pose = values.atPose2(this.keys()[0])
        point = values.atPoint2(this.keys()[1])
        if H is None:
            return np.asarray(pose.transformTo(point)) - measured
        H_pose = np.zeros((2, 3), order="F")
        H_point = np.zeros((2, 2), order="F")
        local = pose.transformTo(point, H_pose, H_point)
        H[0] = H_pose
        H[1] = H_point
        return np.asarray(local) - measured

    return gtsam.CustomFactor(noise, [key_pose, key_point], error)


def initial_values(
    graph: PoseGraph, poses: np.ndarray | None = None, landmarks: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Start ``(poses (n, 3), landmarks (m, 2))``: the given arrays, else the file's, else
    chained with GTSAM's ``Pose2.compose`` in file order (as ``load2D`` does) and landmarks
    from their first measurement (``transformFrom``)."""
    if poses is None:
        poses = graph.poses
    if poses is None:
        poses_g: dict[int, gtsam.Pose2] = {0: gtsam.Pose2()}
        table = graph.relative_pose
        changed = True
        while changed and len(poses_g) < graph.n_poses:
            changed = False
            for i, j, z in zip(table.i, table.j, table.z, strict=True):
                zp = gtsam.Pose2(*z)
                if int(i) in poses_g and int(j) not in poses_g:
                    poses_g[int(j)] = poses_g[int(i)].compose(zp)
                    changed = True
                elif int(j) in poses_g and int(i) not in poses_g:
                    poses_g[int(i)] = poses_g[int(j)].compose(zp.inverse())
                    changed = True
        poses = np.zeros((graph.n_poses, 3))
        for i, p in poses_g.items():
            poses[i] = (p.x(), p.y(), p.theta())
    if landmarks is None:
        landmarks = graph.landmarks
    if landmarks is None:
        landmarks = np.zeros((graph.n_landmarks, 2))
        seen: set[int] = set()
        for table, bearing_range in ((graph.landmark_xy, False), (graph.bearing_range, True)):
            for i, j, z in zip(table.i, table.j, table.z, strict=True):
                if int(j) in seen:
                    continue
                local = z[1] * np.array([math.cos(z[0]), math.sin(z[0])]) if bearing_range else z
                landmarks[j] = gtsam.Pose2(*poses[i]).transformFrom(np.asarray(local, dtype=float))
                seen.add(int(j))
    return np.array(poses, dtype=float), np.array(landmarks, dtype=float)


def build_graph(graph: PoseGraph, poses0: np.ndarray) -> gtsam.NonlinearFactorGraph:
    """The factor graph of ``graph``; the gauge holds pose 0 at ``poses0[0]``.

    Factor order: gauge, relative poses, landmark-xy, bearing-range (the native row order).
    """
    fg = gtsam.NonlinearFactorGraph()
    if graph.n_poses:
        anchor = gtsam.Pose2(*poses0[0])
        if graph.gauge == "prior":
            sigma = gtsam.noiseModel.Isotropic.Sigma(3, graph.prior_sigma)
            fg.add(gtsam.PriorFactorPose2(pose_key(graph, 0), anchor, sigma))
        else:
            fg.add(gtsam.NonlinearEqualityPose2(pose_key(graph, 0), anchor))
    info = gtsam.noiseModel.Gaussian.Information
    rp = graph.relative_pose
    for i, j, z, omega in zip(rp.i, rp.j, rp.z, rp.information, strict=True):
        fg.add(
            gtsam.BetweenFactorPose2(
                pose_key(graph, i), pose_key(graph, j), gtsam.Pose2(*z), info(omega)
            )
        )
    xy = graph.landmark_xy
    for i, j, z, omega in zip(xy.i, xy.j, xy.z, xy.information, strict=True):
        fg.add(_landmark_xy_factor(pose_key(graph, i), landmark_key(graph, j), z, info(omega)))
    br = graph.bearing_range
    for i, j, z, omega in zip(br.i, br.j, br.z, br.information, strict=True):
        fg.add(
            gtsam.BearingRangeFactor2D(
                pose_key(graph, i), landmark_key(graph, j), gtsam.Rot2(z[0]), z[1], info(omega)
            )
        )
    return fg


def to_values(graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray) -> gtsam.Values:
    """``gtsam.Values`` of the arrays."""
    values = gtsam.Values()
    for i, p in enumerate(np.asarray(poses, dtype=float)):
        values.insert(pose_key(graph, i), gtsam.Pose2(*p))
    for j, q in enumerate(np.asarray(landmarks, dtype=float)):
        values.insert(landmark_key(graph, j), np.asarray(q, dtype=float))
    return values


def from_values(graph: PoseGraph, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
    """``(poses (n, 3), landmarks (m, 2))`` of ``values``.

    Bulk extraction (`gtsam.utilities.extractPose2`/``extractPoint2``, C++ loops over the
    sorted `Values`), as `slam_gtsam.values.state_from_values`: pose keys ``0 .. n-1`` and
    landmark keys after them make the sorted order the index order.
    """
    poses = np.asarray(gtsam.utilities.extractPose2(values), dtype=float).reshape(-1, 3)
    landmarks = np.asarray(gtsam.utilities.extractPoint2(values), dtype=float).reshape(-1, 2)
    check_rows("Pose2", poses, graph.n_poses)
    check_rows("Point2", landmarks, graph.n_landmarks)
    return poses, landmarks


def _ordering(name: str, graph: PoseGraph, fg: gtsam.NonlinearFactorGraph) -> gtsam.Ordering:
    if name == "colamd":
        return gtsam.Ordering.ColamdNonlinearFactorGraph(fg)
    if name == "metis":
        return gtsam.Ordering.MetisNonlinearFactorGraph(fg)
    ordering = gtsam.Ordering()
    for k in range(graph.n_poses + graph.n_landmarks):
        ordering.push_back(k)
    return ordering


@dataclass(frozen=True)
class PoseGraphGtsamConfig:
    """How `solve_pose_graph_gtsam` runs GTSAM."""

    optimizer: str = "gn"
    """``gn``, ``lm`` or ``dogleg``."""
    ordering: str = "colamd"
    """``colamd``, ``metis`` or ``natural`` (the native column order)."""
    linear_solver: str = "multifrontal_cholesky"
    """`slam_gtsam.config.LINEAR_SOLVERS`."""
    max_iterations: int = 100
    """Iteration cap."""
    relative_error_tol: float = 1e-14
    """GTSAM's relative error-decrease stopping rule. Tight (GTSAM's default is 1e-5) so
    that both backends are compared at the optimum; an error increase always stops."""
    lambda_initial: float = 1e-5
    """LM's ``lambdaInitial`` (GTSAM's default)."""
    lambda_lower_bound: float = 0.0
    """LM's ``lambdaLowerBound`` (GTSAM's default 0: no floor); ``compare --lm`` sets the
    native solver's floor here so that both sides damp alike."""
    lambda_upper_bound: float = 1e5
    """LM's ``lambdaUpperBound`` (GTSAM's default): LM gives up when lambda reaches it."""

    def __post_init__(self) -> None:
        if self.optimizer not in POSE_GRAPH_OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {POSE_GRAPH_OPTIMIZERS}")
        if self.ordering not in ORDERINGS:
            raise ValueError(f"ordering must be one of {ORDERINGS}")

    @property
    def label(self) -> str:
        """``optimizer/ordering/linear_solver``."""
        return f"{self.optimizer}/{self.ordering}/{self.linear_solver}"


def _lambda(optimizer: gtsam.NonlinearOptimizer) -> float:
    """LM's lambda before its next ``iterate()``."""
    return float(cast(gtsam.LevenbergMarquardtOptimizer, optimizer).lambda_())


def _iterate(
    graph: PoseGraph,
    config: PoseGraphGtsamConfig,
    optimizer: gtsam.NonlinearOptimizer,
    params: gtsam.NonlinearOptimizerParams,
    on_iterate: Iterated | None = None,
) -> tuple[list[IterationRecord], bool, list[str]]:
    """GTSAM's ``iterate()`` until ``checkConvergence`` or the cap: (trace, converged,
    notes); ``on_iterate`` sees each iterate."""
    error = optimizer.error()
    trace: list[IterationRecord] = []
    converged = False
    notes: list[str] = []
    while optimizer.iterations() < config.max_iterations:
        damping = _lambda(optimizer) if config.optimizer == "lm" else None
        t0 = time.perf_counter()
        with pose_graph_errors(graph, f"{config.label} iteration {len(trace) + 1}"):
            optimizer.iterate()
        new_error = optimizer.error()
        if on_iterate is not None:
            on_iterate(len(trace) + 1, *from_values(graph, optimizer.values()))
        trace.append(
            IterationRecord(
                iteration=len(trace) + 1,
                cost_before=2 * error,
                cost_after=2 * new_error,
                step_norm=math.nan,
                accepted=not new_error > error,
                damping=damping,
                timings={"iterate": time.perf_counter() - t0},
                trial_cost=2 * new_error,
            )
        )
        if gtsam.checkConvergence(params, error, new_error):
            converged = new_error <= error * (1 + GTSAM_STEP_NOISE)
            if not converged:
                notes.append(f"GTSAM {config.optimizer} stopped on an error increase")
            break
        error = new_error
    return trace, converged, notes


def solve_pose_graph_gtsam(
    graph: PoseGraph,
    config: PoseGraphGtsamConfig | None = None,
    *,
    initial: tuple[np.ndarray, np.ndarray] | None = None,
    on_iterate: Iterated | None = None,
) -> PoseGraphEstimate:
    """Optimize ``graph`` with GTSAM from ``initial`` (default `initial_values`);
    ``on_iterate(k, poses, landmarks)`` is called with the iterate after each iteration
    (the points a per-iteration check steps from, `compare.checks.iterations`).

    Returns
    -------
    PoseGraphEstimate
        ``backend='gtsam'``; ``cost`` is ``2 graph.error``; ``iterations`` GTSAM's.

    Raises
    ------
    slam_gtsam.errors.IndeterminantSystem
        GTSAM found the linearized system indeterminant (one line: the iteration, the
        vertex, ``--lm``).
    slam_gtsam.errors.GtsamError
        Any other GTSAM exception, by its first line.
    """
    config = config or PoseGraphGtsamConfig()
    t_start = time.perf_counter()
    poses0, landmarks0 = initial if initial is not None else initial_values(graph)
    fg = build_graph(graph, np.asarray(poses0, dtype=float))
    values = to_values(graph, poses0, landmarks0)
    t_built = time.perf_counter()
    with pose_graph_errors(graph, f"computing the {config.ordering} ordering"):
        ordering = _ordering(config.ordering, graph, fg)
    shared = GtsamConfig(
        optimizer=config.optimizer,  # type: ignore[arg-type]
        ordering=config.ordering,  # type: ignore[arg-type]
        linear_solver=config.linear_solver,  # type: ignore[arg-type]
        max_iterations=config.max_iterations,
        relative_error_tol=config.relative_error_tol,
    )
    params = optimizer_params(shared, ordering)
    if config.optimizer == "lm":
        lm_params = cast(gtsam.LevenbergMarquardtParams, params)
        lm_params.setlambdaInitial(config.lambda_initial)
        lm_params.setlambdaLowerBound(config.lambda_lower_bound)
        lm_params.setlambdaUpperBound(config.lambda_upper_bound)
    with pose_graph_errors(graph, f"{config.label} at the start"):
        optimizer = make_optimizer(shared, fg, values, params)
    initial_error = optimizer.error()
    trace, converged, notes = _iterate(graph, config, optimizer, params, on_iterate)
    t_end = time.perf_counter()
    if not converged and not notes:
        notes.append(
            f"stopped after max_iterations = {config.max_iterations}: try more iterations "
            f"(--max-iterations {2 * config.max_iterations}) or --initial chordal"
        )
    poses, landmarks = from_values(graph, optimizer.values())
    return PoseGraphEstimate(
        backend="gtsam",
        method=config.label,
        poses=poses,
        landmarks=landmarks,
        cost=2.0 * fg.error(optimizer.values()),
        initial_cost=2.0 * initial_error,
        iterations=int(optimizer.iterations()),
        converged=converged,
        trace=tuple(trace),
        timings={"build": t_built - t_start, "optimize": t_end - t_built, "total": t_end - t_start},
        notes=tuple(notes),
    )


def linearize_pose_graph(
    graph: PoseGraph,
    poses: np.ndarray,
    landmarks: np.ndarray,
    poses0: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """GTSAM's whitened linearization of `build_graph` at ``(poses, landmarks)``, in bulk.

    Parameters
    ----------
    graph : PoseGraph
    poses : ndarray, shape (n_poses, 3)
    landmarks : ndarray, shape (n_landmarks, 2)
    poses0 : ndarray, shape (n_poses, 3), optional
        Where the gauge holds pose 0 (``poses0[0]``); default ``poses``.

    Returns
    -------
    rows, cols, values : ndarray, shape (nnz,)
        0-based triplets of the whitened ``A`` (``gtsam.GaussianFactorGraph.sparseJacobian_``):
        rows in factor order (gauge, relative poses, landmark-xy, bearing-range; 3, 3, 2, 2
        rows each), columns in `native.schema.pose_graph.PoseGraphLayout` order (the sorted
        keys). Entries with ``|value| <= 1e-12`` are left out by GTSAM.
    b : ndarray, shape (n_gtsam_rows,)
        The whitened right-hand side, ``-R e`` (the native sign).
    """
    anchor = poses if poses0 is None else poses0
    fg = build_graph(graph, np.asarray(anchor, dtype=float))
    linear = fg.linearize(to_values(graph, poses, landmarks))
    triplets = np.asarray(linear.sparseJacobian_())
    rows = triplets[0].astype(np.int64) - 1
    cols = triplets[1].astype(np.int64) - 1
    n_rows = (3 if graph.n_poses else 0) + graph.n_rows - (3 if graph.gauge == "prior" else 0)
    is_b = cols == graph.layout.n_cols
    b = np.zeros(n_rows)
    b[rows[is_b]] = triplets[2][is_b]
    keep = ~is_b
    return rows[keep], cols[keep], triplets[2][keep], b


def pose_graph_factor(
    graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray, ordering: str = "colamd"
) -> scipy.sparse.csr_array:
    """GTSAM's triangular factor ``R`` of the graph linearized at ``(poses, landmarks)``,
    eliminated (multifrontal Cholesky) with ``ordering`` (``colamd``, ``metis`` or
    ``natural``): rows and columns in elimination order, 3 per pose, 2 per landmark
    (`slam_gtsam.factor.triangular_factor`)."""
    from types import SimpleNamespace

    from .factor import triangular_factor

    fg = build_graph(graph, np.asarray(poses, dtype=float))
    linear = fg.linearize(to_values(graph, poses, landmarks))
    order = _ordering(ordering, graph, fg)
    bayes = linear.eliminateMultifrontal(order)
    # triangular_factor reads only the variables' dimensions: 3 per pose as bearing-range
    dims = SimpleNamespace(
        model="bearing_range", n_poses=graph.n_poses, n_landmarks=graph.n_landmarks
    )
    return triangular_factor(dims, bayes, order)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------
# GTSAM's own reading of the file
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LoaderComparison:
    """Our reading of a file against GTSAM's loader (`gtsam.readG2o` / `gtsam.load2D`)."""

    loader: str
    """``readG2o`` or ``load2D``."""
    counts: dict[str, tuple[int, int]]
    """Per factor kind (``relative_pose``, ``bearing_range``, ``landmark_xy``): (ours,
    GTSAM's). GTSAM's loaders drop lines they do not know (``EDGE_SE2_XY``) silently."""
    n_values: tuple[int, int]
    """Variables with initial values: (ours, GTSAM's)."""
    max_error_difference: dict[str, float]
    """Per kind present on both sides: max over factors of |our error - GTSAM's error| at
    the file's initial values, relative to max(1, |error|)."""
    max_value_difference: float
    """Max |ours - GTSAM's| over the initial poses and landmarks both have [m, rad]."""


def loader_for(graph: PoseGraph) -> str | None:
    """GTSAM's loader whose reading of ``graph``'s format is the same as ours, or None."""
    return {"g2o": "readG2o", "gtsam": "load2D"}.get(graph.source_format or "")


def compare_with_gtsam_loader(graph: PoseGraph, path: str | Path | None = None) -> LoaderComparison:
    """Read ``graph``'s file with GTSAM's own loader and compare, factor by factor.

    Raises
    ------
    ValueError
        No GTSAM loader reads ``graph``'s format as we do (`loader_for`).
    """
    loader = loader_for(graph)
    path = Path(path if path is not None else graph.path or "")
    if loader is None:
        raise ValueError(f"no GTSAM loader reads format {graph.source_format!r} as we do")
    fg, values = gtsam.readG2o(str(path), False) if loader == "readG2o" else gtsam.load2D(str(path))
    kinds: dict[str, list[Any]] = {"relative_pose": [], "bearing_range": [], "landmark_xy": []}
    for k in range(fg.size()):
        f = fg.at(k)
        if isinstance(f, gtsam.BetweenFactorPose2):
            kinds["relative_pose"].append(f)
        elif isinstance(f, gtsam.BearingRangeFactor2D):
            kinds["bearing_range"].append(f)
    pose_of = {int(pid): i for i, pid in enumerate(graph.pose_ids)}
    lm_of = {int(lid): j for j, lid in enumerate(graph.landmark_ids)}

    def theirs_to_ours(key: int) -> int:
        if key in pose_of:
            return pose_of[key]
        sym = gtsam.Symbol(key)
        if chr(sym.chr()) == "l" and sym.index() in lm_of:
            return graph.n_poses + lm_of[sym.index()]
        if key in lm_of and loader == "readG2o":
            return graph.n_poses + lm_of[key]
        raise ValueError(f"GTSAM key {key} matches no pose or landmark of ours")

    ours_values = initial_values(graph)
    mine = build_graph(graph, ours_values[0])
    ours_v = to_values(graph, *ours_values)
    offset = 1  # the gauge factor
    ours_by_kind = {
        "relative_pose": range(offset, offset + graph.relative_pose.size),
        "landmark_xy": range(
            offset + graph.relative_pose.size,
            offset + graph.relative_pose.size + graph.landmark_xy.size,
        ),
    }
    start = offset + graph.relative_pose.size + graph.landmark_xy.size
    ours_by_kind["bearing_range"] = range(start, start + graph.bearing_range.size)
    max_value = 0.0
    keys = values.keys()  # gtsam.Values is not iterable
    for key in keys:
        ours_key = theirs_to_ours(int(key))
        if ours_key < graph.n_poses:
            p = values.atPose2(key)
            q = ours_v.atPose2(ours_key)
            d = [p.x() - q.x(), p.y() - q.y(), math.remainder(p.theta() - q.theta(), 2 * math.pi)]
        else:
            p2 = np.asarray(values.atPoint2(key))
            d = list(p2 - np.asarray(ours_v.atPoint2(ours_key)))
        max_value = max(max_value, float(np.max(np.abs(d))))
    differences: dict[str, float] = {}
    for kind, factors in kinds.items():
        ours_idx = ours_by_kind[kind]
        if not factors or len(factors) != len(ours_idx):
            continue
        worst = 0.0
        for f, k in zip(factors, ours_idx, strict=True):
            e_theirs = f.error(values)
            e_ours = mine.at(k).error(ours_v)
            worst = max(worst, abs(e_ours - e_theirs) / max(1.0, abs(e_ours)))
        differences[kind] = worst
    return LoaderComparison(
        loader=loader,
        counts={kind: (len(ours_by_kind[kind]), len(kinds[kind])) for kind in kinds},
        n_values=(graph.n_poses + graph.n_landmarks, int(values.size())),
        max_error_difference=differences,
        max_value_difference=max_value,
    )


def marginals_gtsam(
    graph: PoseGraph,
    poses: np.ndarray,
    landmarks: np.ndarray,
    pose_indices: np.ndarray | None = None,
    landmark_indices: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """GTSAM's ``Marginals`` at ``(poses, landmarks)``: covariances (p, 3, 3), (q, 2, 2) of
    the selected poses and landmarks (default all), in GTSAM's tangent coordinates."""
    values = to_values(graph, poses, landmarks)
    with pose_graph_errors(graph, "Marginals"):
        marginals = gtsam.Marginals(build_graph(graph, poses), values)
    pi = range(graph.n_poses) if pose_indices is None else pose_indices
    li = range(graph.n_landmarks) if landmark_indices is None else landmark_indices
    pose_cov = [marginals.marginalCovariance(pose_key(graph, int(i))) for i in pi]
    lm_cov = [marginals.marginalCovariance(landmark_key(graph, int(j))) for j in li]
    return (
        np.array(pose_cov, dtype=float).reshape(-1, 3, 3),
        np.array(lm_cov, dtype=float).reshape(-1, 2, 2),
    )
