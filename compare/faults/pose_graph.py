"""Pose-graph faults: typical mistakes of an SE(2) implementation, injected compare-side.

Each fault is a small alternative to one step of native's pose-graph linearization, built
from native's public building blocks (`native.pose_graph.se2`, `native.pose_graph.factors`);
native's files are never touched. `faulty_linearize` with no fault is native's
`native.pose_graph.linearization.linearize` (tested); `solve_with_fault` runs Gauss-Newton
on the faulty linearization with native's linear solvers (`native.solvers.registry.solve`)
and its stopping rules. GTSAM is never modified: it is the reference.

The pose-graph part of the catalogue (`compare.faults.catalogue.FAULTS`, the entries with
``pose`` variables: `POSE_GRAPH_FAULTS`), with the factor kind the diagnosis names::

    between_transposed   relative_pose   h = R_i (t_j - t_i) instead of R_iᵀ (t_j - t_i)
    heading_unwrapped    relative_pose   θ_j - θ_i - z_θ not wrapped to [-π, π)
    jr_inverse_dropped   relative_pose   ∂e/∂ξ = I instead of J_r⁻¹(e) (heading coupling lost)
    landmark_xy_sign     landmark_xy     ∂e_x/∂x_i = +1 instead of -1
    information_order    relative_pose   Ω's upper triangle (g2o order) read in TORO's order
    gauge_wrong_pose     prior           the gauge prior holds pose 1, not pose 0

Every one is caught by the per-factor linearization check at the start point
(`compare.checks.pose_graph_linearization`), which names the kind and the block.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse

from native.pose_graph import factors, se2
from native.pose_graph.initialization import initial_values
from native.pose_graph.linearization import sqrt_information
from native.schema.pose_graph import PoseGraph, PoseGraphError, PoseGraphEstimate
from native.schema.results import IterationRecord
from native.solvers.registry import solve

from ..checks.pose_graph import PoseGraphComparison
from ..checks.pose_graph_depth import PoseGraphSide
from ..problem import Problem, pose_graph_problem
from .catalogue import FAULTS, Fault, UnknownFault
from .catalogue import check_applies as check_fault

POSE_GRAPH_FAULTS: dict[str, Fault] = {n: f for n, f in FAULTS.items() if f.variables == "pose"}
"""The pose-graph part of the catalogue (`compare.faults.FAULTS`), in display order."""

PoseGraphFault = Fault
"""The catalogue's one record type (kept for code that named the pose-graph faults' own)."""

G2O_ORDER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
"""Entries of g2o's ``I11 I12 I13 I22 I23 I33``."""
TORO_ORDER = ((0, 0), (0, 1), (1, 1), (2, 2), (0, 2), (1, 2))
"""Entries of TORO's ``inf_ff inf_fs inf_ss inf_rr inf_fr inf_sr``."""


def get_pose_graph_fault(name: str) -> Fault:
    """The entry ``name`` of the pose-graph faults; `compare.faults.UnknownFault` otherwise."""
    try:
        return POSE_GRAPH_FAULTS[name]
    except KeyError:
        raise UnknownFault(
            f"unknown pose-graph fault {name!r}; choose one of {', '.join(POSE_GRAPH_FAULTS)}"
        ) from None


def misread_information(information: np.ndarray) -> np.ndarray:
    """Informations (k, 3, 3) written in g2o's order and read back in TORO's."""
    flat = np.stack([information[:, r, c] for r, c in G2O_ORDER], axis=1)
    out = np.empty_like(information)
    for n, (r, c) in enumerate(TORO_ORDER):
        out[:, r, c] = out[:, c, r] = flat[:, n]
    return out


def faulty_information(fault: Fault | None, graph: PoseGraph) -> dict[str, np.ndarray]:
    """Per kind, the information matrices the (faulty) code whitens with."""
    rp = graph.relative_pose.information
    if fault is not None and fault.name == "information_order":
        rp = misread_information(rp)
    out = {
        "relative_pose": rp,
        "landmark_xy": graph.landmark_xy.information,
        "bearing_range": graph.bearing_range.information,
    }
    if graph.gauge == "prior" and graph.n_poses:
        out["prior"] = np.eye(3)[None] / graph.prior_sigma**2
    return out


def _relative_pose(
    name: str | None,
    pose_i: np.ndarray,
    pose_j: np.ndarray,
    z: np.ndarray,
    derivative: factors.Derivative,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Relative-pose residual and Jacobians with fault ``name`` (None: native's own). An
    unwrapped heading error near ±2π makes logmap's V(w) singular: inf and NaN there are
    the fault's effect, not warnings."""
    if name not in ("between_transposed", "heading_unwrapped", "jr_inverse_dropped"):
        e, Ji, Jj = factors.relative_pose(pose_i, pose_j, z, derivative=derivative)
        assert Ji is not None
        assert Jj is not None
        return e, Ji, Jj
    with np.errstate(all="ignore"):
        return _faulty_relative_pose(name, pose_i, pose_j, z, derivative)


def _faulty_relative_pose(
    name: str,
    pose_i: np.ndarray,
    pose_j: np.ndarray,
    z: np.ndarray,
    derivative: factors.Derivative,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_relative_pose` of one of the three relative-pose faults."""
    hx = se2.between(pose_i, pose_j)
    if name == "between_transposed":
        hx[:, :2] = se2.transform_from(
            np.column_stack([0 * pose_i[:, :2], pose_i[:, 2]]), pose_j[:, :2] - pose_i[:, :2]
        )
    error = se2.between(z, hx)
    e = se2.logmap(error)
    if name == "heading_unwrapped":
        w = pose_j[:, 2] - pose_i[:, 2] - z[:, 2]
        outside = (w < -math.pi) | (w >= math.pi)
        e[outside] = _logmap_unwrapped(error[outside, :2], w[outside])
        hx[:, 2] = pose_j[:, 2] - pose_i[:, 2]
    if name == "jr_inverse_dropped":
        M = np.broadcast_to(np.eye(3), (e.shape[0], 3, 3))
    elif derivative == "gtsam":
        M = factors.gtsam_logmap_derivative(e)
    else:
        M = se2.right_jacobian_inverse(e)
    return e, -M @ se2.adjoint(se2.inverse(hx)), np.array(M)


def _logmap_unwrapped(t: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``logmap`` of poses ``(t, w)`` keeping the angle ``w`` as is (|w| >= π here)."""
    a, b = np.sin(w) / w, (1.0 - np.cos(w)) / w
    det = a * a + b * b
    v = np.column_stack([a * t[:, 0] + b * t[:, 1], -b * t[:, 0] + a * t[:, 1]]) / det[:, None]
    return np.column_stack([v, w])


def faulty_blocks(
    fault: Fault | None,
    graph: PoseGraph,
    poses: np.ndarray,
    landmarks: np.ndarray,
    poses0: np.ndarray,
    derivative: factors.Derivative = "exact",
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per kind in row order: ``(kind, e (k, d), J (k, d, w), first col, second col,
    information (k, d, d))`` of the (faulty) code, columns in layout order."""
    name = None if fault is None else fault.name
    layout = graph.layout
    info = faulty_information(fault, graph)
    out = []
    if graph.gauge == "prior" and graph.n_poses:
        held = 1 if name == "gauge_wrong_pose" else 0
        e, J = factors.pose_prior(poses[held], poses0[held])
        col = layout.pose_columns(np.array([held]))
        out.append(("prior", e[None], J[None], col, np.array([-1]), info["prior"]))
    rp = graph.relative_pose
    e, Ji, Jj = _relative_pose(name, poses[rp.i], poses[rp.j], rp.z, derivative)
    J = np.concatenate([Ji, Jj], axis=2)
    first, second = layout.pose_columns(rp.i), layout.pose_columns(rp.j)
    out.append(("relative_pose", e, J, first, second, info["relative_pose"]))
    for kind, table, fn in (
        ("landmark_xy", graph.landmark_xy, factors.landmark_xy),
        ("bearing_range", graph.bearing_range, factors.bearing_range),
    ):
        e, Jp, Jl = fn(poses[table.i], landmarks[table.j], table.z)
        assert Jp is not None
        assert Jl is not None
        if kind == "landmark_xy" and name == "landmark_xy_sign":
            Jp = Jp.copy()
            Jp[:, 0, 0] = -Jp[:, 0, 0]
        J = np.concatenate([Jp, Jl], axis=2)
        first, second = layout.pose_columns(table.i), layout.landmark_columns(table.j)
        out.append((kind, e, J, first, second, info[kind]))
    return out


def _whitening(information: np.ndarray) -> np.ndarray:
    """Upper ``R`` (k, d, d) with ``RᵀR = Ω``; NaN blocks where Ω is not positive definite."""
    try:
        return sqrt_information(_Table(information))  # type: ignore[arg-type]
    except PoseGraphError:  # some block is not positive definite: one by one
        out = np.full(information.shape, np.nan)
        for k, omega in enumerate(information):
            try:
                out[k] = np.linalg.cholesky(omega).T
            except np.linalg.LinAlgError:
                continue
        return out


@dataclass(frozen=True)
class _Table:
    """Just the information of a factor table (what `sqrt_information` reads)."""

    information: np.ndarray


def faulty_linearize(
    fault: Fault | None,
    graph: PoseGraph,
    poses: np.ndarray,
    landmarks: np.ndarray,
    poses0: np.ndarray,
    derivative: factors.Derivative = "exact",
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """Whitened ``A (n_rows, n_cols)``, ``b (n_rows,)`` of the (faulty) code at ``(poses,
    landmarks)``, rows and columns as `native.pose_graph.linearization.linearize` (pose
    0's columns left out with a fixed gauge); the gauge prior holds ``poses0``."""
    rows, cols, vals, rhs = [], [], [], []
    row0 = 0
    for _, e, J, first, second, info in faulty_blocks(
        fault, graph, poses, landmarks, poses0, derivative
    ):
        k, d = e.shape
        w = J.shape[2]
        R = np.broadcast_to(_whitening(info), (k, d, d))
        with np.errstate(invalid="ignore"):  # NaN whitening (information_order) stays NaN
            A_k = R @ J
        local = np.concatenate(
            [first[:, None] + np.arange(3), second[:, None] + np.arange(w - 3)], axis=1
        )
        r = row0 + d * np.arange(k)[:, None, None] + np.arange(d)[None, :, None]
        rows.append(np.broadcast_to(r, (k, d, w)).ravel())
        cols.append(np.broadcast_to(local[:, None, :], (k, d, w)).ravel())
        vals.append(A_k.ravel())
        with np.errstate(invalid="ignore"):
            rhs.append(-np.einsum("kij,kj->ki", R, e).ravel())
        row0 += k * d
    row, col, val = (np.concatenate(x) for x in (rows, cols, vals))
    shift = 3 if graph.gauge == "fixed" and graph.n_poses else 0
    keep = (col >= shift) & (val != 0.0)
    A = scipy.sparse.coo_array(
        (val[keep], (row[keep], col[keep] - shift)), shape=(row0, graph.layout.n_cols - shift)
    ).tocsr()
    return A, np.concatenate(rhs)


def solve_with_fault(
    fault: Fault | None,
    graph: PoseGraph,
    method: str,
    initial: tuple[np.ndarray, np.ndarray],
    *,
    max_iterations: int = 100,
    cost_tolerance: float = 1e-13,
) -> PoseGraphEstimate:
    """Gauss-Newton on the (faulty) linearization from ``initial``, native's stopping rules
    (`native.pose_graph.solver.PoseGraphSolverConfig`'s defaults): a step that raises the
    cost ends the run at the previous iterate. A faulty system that cannot be solved (NaN
    whitening, a singular matrix) ends the run with NaN estimate and cost."""
    poses0 = np.array(initial[0], dtype=float)
    poses, landmarks = poses0.copy(), np.array(initial[1], dtype=float)
    label = "gn/" + method + ("" if fault is None else f"[{fault.name}]")
    A, b = faulty_linearize(fault, graph, poses, landmarks, poses0)
    initial_cost = current = float(b @ b)
    trace: list[IterationRecord] = []
    converged, notes = False, [] if fault is None else [f"fault injected: {fault.title}"]
    shift = 3 if graph.gauge == "fixed" and graph.n_poses else 0
    try:
        while len(trace) < max_iterations:
            if not np.all(np.isfinite(A.data)) or not np.all(np.isfinite(b)):
                raise FloatingPointError("the whitened system has NaN entries")
            delta = np.concatenate([np.zeros(shift), solve(A, b, method).x])
            d_poses, d_landmarks = graph.layout.split(delta)
            trial = se2.retract(poses, d_poses), landmarks + d_landmarks
            A_t, b_t = faulty_linearize(fault, graph, *trial, poses0)
            cost = float(b_t @ b_t)
            accepted = current - cost >= -cost_tolerance * current
            trace.append(
                IterationRecord(
                    len(trace) + 1,
                    current,
                    cost if accepted else current,
                    float(np.linalg.norm(delta)),
                    bool(accepted),
                    trial_cost=cost,
                )
            )
            if not accepted:
                notes.append(f"Gauss-Newton step {len(trace)} raised the cost")
                break
            change, (poses, landmarks), (A, b) = current - cost, trial, (A_t, b_t)
            previous, current = current, cost
            if abs(change) <= cost_tolerance * previous:
                converged = True
                break
    except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
        return _failed(graph, label, initial_cost, exc)
    return PoseGraphEstimate(
        "native",
        label,
        poses,
        landmarks,
        current,
        initial_cost,
        len(trace),
        converged,
        tuple(trace),
        notes=tuple(notes),
    )


def _failed(
    graph: PoseGraph, label: str, initial_cost: float, exc: BaseException
) -> PoseGraphEstimate:
    """A NaN estimate standing for a faulty run that raised ``exc``."""
    message = " ".join(str(exc).split()) or type(exc).__name__
    return PoseGraphEstimate(
        "native",
        label,
        np.full((graph.n_poses, 3), np.nan),
        np.full((graph.n_landmarks, 2), np.nan),
        float("nan"),
        initial_cost,
        0,
        False,
        notes=(f"failed: {type(exc).__name__}: {message}",),
    )


def graph_problem(graph: PoseGraph, anchor: np.ndarray | None = None) -> Problem:
    """``graph`` as the problem both sides are judged in, the gauge prior holding pose 0 at
    ``anchor[0]`` (default: the common start, `native.pose_graph.initialization.initial_values`)."""
    if anchor is None:
        anchor = initial_values(graph)[0] if graph.n_poses else np.zeros((0, 3))
    return pose_graph_problem(graph, anchor)


def check_applies(fault: Fault, graph: PoseGraph) -> None:
    """Raise `UsageError` naming why ``fault`` cannot occur on ``graph``, if it cannot."""
    check_fault(fault, graph_problem(graph, np.zeros((graph.n_poses, 3))))


def faulty_side(fault: Fault, graph: PoseGraph) -> PoseGraphSide:
    """The native side with ``fault`` injected, for `compare.checks.pose_graph.compare_pose_graph`.

    Raises
    ------
    UsageError
        The fault cannot occur on ``graph`` (no factors of its kind, a fixed gauge).
    """
    check_applies(fault, graph)
    poses0 = initial_values(graph)[0]

    def run(method: str, initial: tuple[np.ndarray, np.ndarray]) -> PoseGraphEstimate:
        return solve_with_fault(fault, graph, method, initial)

    def lin(
        poses: np.ndarray, landmarks: np.ndarray, derivative: factors.Derivative
    ) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        return faulty_linearize(fault, graph, poses, landmarks, poses0, derivative)

    return PoseGraphSide(run, lin, faulty_information(fault, graph), fault.name)


def fault_verdict(fault: Fault, comparison: PoseGraphComparison) -> str:
    """One line: whether the checks caught ``fault`` and the linearization named its kinds."""
    lin = comparison.linearization
    named = () if lin is None else lin.differing
    if comparison.passed:
        why = f"; it shows only with {fault.shows_when}" if fault.shows_when else ""
        status = f"NO EFFECT (every check passes: the fault changes nothing here{why})"
    elif set(named) == set(fault.factor_kinds):
        status = "DETECTED"
    else:
        status = f"MISDIAGNOSED (named {', '.join(named) or 'no factor kind'})"
    kinds = ", ".join(k.replace("_", "-") for k in fault.factor_kinds)
    expected = f"[expected: {kinds} factors, {fault.block}]"
    return f"fault {fault.name} on {comparison.graph.name}: {status} {expected}"
