"""``verify`` against real clients: estimates written by GTSAM (``gtsam.writeG2o`` after its
optimizer) and by g2o itself (g2opy: load, optimize, save) are optimal in their own
conventions; g2o stopped after two iterations is not converged by the decrease it then
makes; a perturbed estimate names the perturbed poses first; a second local minimum is
stationary elsewhere; `assert_optimal` and its TypeErrors."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from public_data import data_path
from verify_clients import client, g2o_optimize

from compare.verify import VerifyOptions, assert_optimal, verify_files
from compare.verify.pose_graph import arrays_estimate, verify_pose_graph
from native import io
from native.io.estimates import match, read_estimate
from native.pose_graph import se2
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from native.schema.pose_graph import FactorTable, PoseGraph

FILES = ("simulation-pose-landmark.g2o", "intel-freiburg.g2o")


@pytest.mark.parametrize("name", FILES)
def test_g2o_own_estimate_is_optimal_in_g2o_convention(tmp_path: Path, name: str) -> None:
    src = data_path(name)
    out = tmp_path / "g2o.g2o"
    g2o_optimize(src, out, 20)
    report = verify_files(src, out, VerifyOptions(convention="g2o"))
    print(report.pretty_str())
    assert report.verdict == "optimal"
    assert report.precision.significant_digits == 6, "g2o's save writes 6 significant digits"
    assert "judged against that precision" in report.pretty_str()


@pytest.mark.parametrize("name", FILES)
def test_g2o_stopped_after_two_iterations_is_not_converged(tmp_path: Path, name: str) -> None:
    src = data_path(name)
    out = tmp_path / "g2o2.g2o"
    before, after = g2o_optimize(src, out, 2)
    report = verify_files(src, out, VerifyOptions(convention="g2o"))
    print(report.pretty_str(), f"\ng2o's third iteration: {before:.9g} -> {after:.9g}")
    assert report.verdict == "not converged"
    decrease = report.first_order.predicted_decrease
    assert f"lower chi2 by {decrease:.6g}" in report.verdict_line()
    # the Gauss-Newton model's decrease is the one g2o's next (GN) step achieves
    np.testing.assert_allclose(decrease, before - after, rtol=0.05)
    np.testing.assert_allclose(decrease, report.gap, rtol=0.05)


@pytest.mark.parametrize("name", ["intel-freiburg.g2o", "simulation-pose-pose.g2o"])
def test_gtsam_writeg2o_estimate_is_optimal(tmp_path: Path, name: str) -> None:
    """(Pose-only files: ``gtsam.readG2o`` drops ``EDGE_SE2_XY`` lines silently.)"""
    gtsam = client("gtsam")
    src = data_path(name)
    graph, initial = gtsam.readG2o(str(src), False)
    keys = initial.keys()  # gtsam.Values is not iterable
    first = min(int(k) for k in keys if _is_pose(initial, k))
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)
    graph.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), noise))
    result = gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize()
    out = tmp_path / "gtsam.g2o"
    gtsam.writeG2o(graph, result, str(out))
    report = verify_files(src, out)
    print(report.pretty_str())
    assert report.verdict == "optimal"
    assert not report.precision.full_precision


def _is_pose(values, key) -> bool:  # type: ignore[no-untyped-def]
    try:
        values.atPose2(key)
    except RuntimeError:
        return False
    return True


def test_perturbed_poses_are_named_first() -> None:
    graph = io.read(data_path("intel-sesync.g2o"))
    best = solve_pose_graph(graph)
    poses = best.poses.copy()
    poses[[411, 1207]] = se2.retract(poses[[411, 1207]], np.array([[0.3, -0.2, 0.05]] * 2))
    report = verify_pose_graph(graph, arrays_estimate(graph, poses))
    print(report.pretty_str())
    assert report.verdict == "not converged"
    assert {w.id for w in report.differences.worst[:2]} == {411, 1207}
    assert report.differences.worst[2].position < 0.1 * report.differences.worst[1].position


def _mirror_graph() -> PoseGraph:
    """Two poses 2 m apart ranging one landmark at (1, 1); bearings weak: the mirror image
    (1, -1) is a second local minimum."""
    truth = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    landmark = np.array([1.0, 1.0])
    local = se2.transform_to(truth, landmark)
    z = np.column_stack([np.arctan2(local[:, 1], local[:, 0]), np.hypot(*local.T)])
    return PoseGraph(
        pose_ids=np.arange(2),
        landmark_ids=np.array([2]),
        poses=truth,
        landmarks=np.array([[1.0, 0.8]]),
        relative_pose=FactorTable(
            [0], [1], se2.between(truth[:1], truth[1:]), [np.diag([1e4, 1e4, 1e4])]
        ),
        landmark_xy=FactorTable.empty(2),
        bearing_range=FactorTable([0, 1], [0, 0], z, np.array([np.diag([1e-2, 1e2])] * 2)),
    )


def test_a_second_local_minimum_is_stationary_elsewhere() -> None:
    graph = _mirror_graph()
    mirrored = replace(graph, landmarks=np.array([[1.0, -0.8]]))
    other = solve_pose_graph(mirrored, PoseGraphSolverConfig(cost_tolerance=1e-15))
    report = verify_pose_graph(graph, arrays_estimate(graph, other.poses, other.landmarks))
    print(report.pretty_str())
    assert other.landmarks[0, 1] < 0
    assert report.verdict == "stationary elsewhere"
    assert report.rule.separation > 100 * report.rule.separation_tolerance
    assert "a different local minimum" in report.verdict_line()


def test_assert_optimal_takes_arrays_estimates_and_paths(tmp_path: Path) -> None:
    path = data_path("simulation-pose-landmark.g2o")
    graph = io.read(path)
    best = solve_pose_graph(graph)
    assert assert_optimal(graph, best).optimal
    assert assert_optimal(path, (best.poses, best.landmarks)).optimal
    moved = best.poses.copy()
    moved[5, 0] += 0.5
    with pytest.raises(AssertionError, match="verdict: not converged"):
        assert_optimal(graph, (moved, best.landmarks))


def test_assert_optimal_misuse_is_a_clear_type_error() -> None:
    graph = io.read(data_path("simulation-pose-landmark.g2o"))
    best = solve_pose_graph(graph)
    with pytest.raises(TypeError, match="the problem comes first"):
        assert_optimal(best, graph)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"a problem: pass the problem first"):
        assert_optimal(graph, graph)
    with pytest.raises(TypeError, match=r"poses must have shape \(41, 3\)"):
        assert_optimal(graph, (best.poses[:-1], best.landmarks))
    with pytest.raises(TypeError, match=r"landmarks must have shape \(36, 2\)"):
        assert_optimal(graph, (best.poses, best.landmarks[:3]))
    with pytest.raises(TypeError, match="must be numbers, got dict"):
        assert_optimal(graph, ({"x": 1}, best.landmarks))
    with pytest.raises(TypeError, match="unexpected keyword argument 'tolerance'"):
        assert_optimal(graph, best, tolerance=1.0)


def test_a_rigidly_moved_estimate_is_optimal_and_its_differences_are_the_gauge() -> None:
    from compare.verify.pose_graph import PoseGraphVerifyConfig

    graph = io.read(data_path("simulation-pose-landmark.g2o"))
    best = solve_pose_graph(graph)
    T = np.array([3.0, -2.0, 0.7])
    poses = se2.compose(np.broadcast_to(T, best.poses.shape), best.poses)
    landmarks = se2.transform_from(np.broadcast_to(T, (graph.n_landmarks, 3)), best.landmarks)
    estimate = arrays_estimate(graph, poses, landmarks)
    for align, expected in (("pose0", 1e-8), ("se2", 1e-8), ("none", 1.0)):
        report = verify_pose_graph(graph, estimate, PoseGraphVerifyConfig(align=align))  # type: ignore[arg-type]
        d = report.differences
        print(f"align {align}: {d.max_position:.3g} m, {d.max_heading:.3g} rad, landmarks", end="")
        print(f" {d.max_landmark:.3g} m")
        assert report.verdict == "optimal", "chi2 is gauge-free"
        if align == "none":
            assert d.max_position > expected
        else:
            assert max(d.max_position, d.max_heading, d.max_landmark) < expected


def test_an_unconverged_reference_is_said() -> None:
    from compare.verify.pose_graph import PoseGraphVerifyConfig

    graph = io.read(data_path("intel-freiburg.g2o"))
    best = solve_pose_graph(graph)
    config = PoseGraphVerifyConfig(max_iterations=1, lm_max_iterations=1)
    report = verify_pose_graph(graph, arrays_estimate(graph, best.poses), config)
    print(report.pretty_str())
    assert not report.reference_converged
    assert report.to_json_dict()["reference_converged"] is False
    assert "the reference solver did not converge" in report.verdict_line()
    assert "gtsam:gn/colamd/multifrontal_cholesky did not converge" in report.pretty_str()
    rows = {c.name: c for c in report.rule.criteria}
    assert rows["reference optimality"].result == "FAIL"
    assert rows["separation"].result == "info", "no optimum to be separated from"
    assert report.verdict == "optimal", "judged by its own decrement"


def test_the_rule_rows_decide_the_verdict() -> None:
    """The rows of `compare.verify.verdict.Rule` on constructed figures: the file-rounding
    term widens the optimality and separation rows; a reference off the optimum is named
    when it converged by its own rule and a FAIL row when it did not, without changing the
    estimate's verdict."""
    from compare.checks.optimality import Optimality
    from compare.verify.verdict import Rule

    tau2 = 1e-10  # chi2 rounding: tau = 1e-5 σ
    at = Optimality("optimum", 100.0, 1e-9, 1e-6, tau2)
    est = Optimality("estimate", 100.0, 3e-5, 1e-6, tau2)
    assert Rule(est, at, 1e-6, 0.0).verdict == "not converged"
    widened = Rule(est, at, 1e-6, 5e-5)
    assert widened.optimality_tolerance == pytest.approx(1e-5 + 5e-5)
    assert widened.verdict == "optimal", "the file's digits explain λ"
    far = Rule(Optimality("e", 100.0, 1e-9, 1e-6, tau2), at, 1.0, 5e-5)
    assert far.verdict == "stationary elsewhere"
    assert far.separation_tolerance == pytest.approx(1e-9 + 1e-9 + 1e-5 + 5e-5)
    off = Optimality("gtsam", 100.0, 2e-5, 1e-6, tau2)
    named = Rule(Optimality("e", 100.0, 1e-9, 1e-6, tau2), off, 2e-5, 0.0)
    rows = {c.name: c for c in named.criteria}
    assert rows["reference optimality"].result == "named"
    assert "gtsam is not at the exact optimum (named)" in rows["reference optimality"].detail
    assert named.verdict == "optimal"
    unconverged = Rule(Optimality("e", 100.0, 1e-9, 1e-6, tau2), off, 2e-5, 0.0, False)
    unconverged_rows = {c.name: c for c in unconverged.criteria}
    assert unconverged_rows["reference optimality"].result == "FAIL"
    assert unconverged.verdict == "optimal", "the reference's row does not judge the estimate"
    far_from_unconverged = Rule(Optimality("e", 100.0, 1e-9, 1e-6, tau2), off, 1.0, 0.0, False)
    assert unconverged_rows["separation"].result == "info", "no optimum to be separated from"
    assert far_from_unconverged.verdict == "optimal"
    nan = Optimality("e", math.nan, math.nan, math.nan, math.nan)
    assert Rule(nan, at, math.nan, 0.0).verdict == "not converged"
    assert rows["cost"].result == "info"


def test_gauge_fixed_problem_is_the_fixed_graph_sliced() -> None:
    """The problem verify judges in is `compare.problem.pose_graph_problem` of the graph with
    pose 0 fixed (its linearization cut from the prior-gauge system), and the full-column
    rows are the prior-gauge system's measurement rows."""
    from compare.problem import Estimate, pose_graph_problem
    from compare.verify.pose_graph import gauge_fixed_problem

    graph = io.read(data_path("simulation-pose-landmark.g2o"))
    best = solve_pose_graph(graph)
    est = Estimate(best.poses, best.landmarks, "native")
    problem, A_all = gauge_fixed_problem(graph, est, "gtsam")
    fixed = replace(graph, gauge="fixed")
    reference = pose_graph_problem(fixed, best.poses)
    moved = Estimate(se2.retract(best.poses, np.full(best.poses.shape, 0.01)), best.landmarks)
    for e in (est, moved):
        A, b = problem.linearize(e)
        A_ref, b_ref = reference.linearize(e)
        assert A.shape == A_ref.shape == (fixed.n_rows, 3 * (graph.n_poses - 1) + 72)
        np.testing.assert_allclose(A.toarray(), A_ref.toarray(), rtol=1e-14, atol=1e-12)
        np.testing.assert_allclose(b, b_ref, rtol=1e-14, atol=1e-12)
    assert A_all.shape == (fixed.n_rows, graph.layout.n_cols)
    A, _ = problem.linearize(est)
    np.testing.assert_allclose(A_all[:, 3:].toarray(), A.toarray(), rtol=1e-14, atol=1e-12)


def _residual(problem, poses: np.ndarray, landmarks: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    from compare.problem import Estimate

    return problem.linearize(Estimate(poses, landmarks))[1]


def test_file_rounding_is_the_componentwise_bound_in_the_file_coordinates() -> None:
    """``rho = || |A C| q ||`` equals the same bound on the Jacobian of the whitened residual
    in the file's coordinates (x, y, θ of every pose, pose 0 included; x, y of every
    landmark) by central differences; no rounding ``|u| <= q`` exceeds it, and a sign pattern
    of a single row attains that row's share."""
    from compare.problem import Estimate
    from compare.verify.optimality import file_rounding, tangent_D_coordinates
    from compare.verify.pose_graph import gauge_fixed_problem

    graph = _mirror_graph()
    rng = np.random.default_rng(7)
    poses = graph.poses + rng.normal(scale=0.1, size=graph.poses.shape)
    poses[:, 2] += np.array([2.0, -1.0])  # headings far from 0: R(θ)ᵀ is no identity
    landmarks = graph.landmarks + 0.1
    problem, A_all = gauge_fixed_problem(graph, Estimate(poses, landmarks), "gtsam")
    q = rng.uniform(1e-4, 1e-3, size=graph.layout.n_cols)
    C = tangent_D_coordinates(poses, graph.n_landmarks)
    rho = file_rounding(A_all, C, q)

    x = np.concatenate([poses.ravel(), landmarks.ravel()])
    n = poses.size
    h = 1e-6
    columns = []
    for j in range(x.size):
        step = np.zeros_like(x)
        step[j] = h
        hi, lo = x + step, x - step
        r_hi = _residual(problem, hi[:n].reshape(-1, 3), hi[n:].reshape(-1, 2))
        r_lo = _residual(problem, lo[:n].reshape(-1, 3), lo[n:].reshape(-1, 2))
        columns.append((r_hi - r_lo) / (2 * h))
    J = np.column_stack(columns)  # d r / d (file coordinates), every variable
    np.testing.assert_allclose(abs(A_all @ C).toarray(), np.abs(J), rtol=1e-6, atol=1e-6)
    oracle = float(np.linalg.norm(np.abs(J) @ q))
    print(f"rho {rho:.6e} σ, central differences {oracle:.6e} σ")
    np.testing.assert_allclose(rho, oracle, rtol=1e-6)
    u = rng.uniform(-1.0, 1.0, size=(200, q.size)) * q
    worst = float(np.linalg.norm(u @ J.T, axis=1).max())
    assert worst <= rho, (worst, rho)
    row = int(np.argmax(np.abs(J) @ q))
    attained = np.sign(J[row]) * q
    np.testing.assert_allclose(abs(J[row] @ attained), np.abs(J[row]) @ q, rtol=1e-12)


def _g2o_vertices(graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray, digits: int) -> str:
    lines = [
        f"VERTEX_SE2 {int(i)} " + " ".join(f"{v:.{digits}g}" for v in p)
        for i, p in zip(graph.pose_ids, poses, strict=True)
    ]
    lines += [
        f"VERTEX_XY {int(i)} " + " ".join(f"{v:.{digits}g}" for v in p)
        for i, p in zip(graph.landmark_ids, landmarks, strict=True)
    ]
    return "\n".join(lines) + "\n"


def test_a_truncated_optimum_is_optimal_and_ten_half_units_off_is_not(tmp_path: Path) -> None:
    """The optimum written with 4 significant digits is optimal against that precision (its
    λ and separation within ``rho = || |A| q ||``); the same digits moved by 10 half-units
    each (5 units in the last place, random signs: a file those digits can hold) are not
    converged."""
    src = data_path("simulation-pose-landmark.g2o")
    graph = io.read(src)
    best = solve_pose_graph(graph)
    truncated = tmp_path / "truncated.g2o"
    truncated.write_text(_g2o_vertices(graph, best.poses, best.landmarks, 4))
    ok = verify_files(src, truncated)
    print(ok.pretty_str())
    assert ok.precision.significant_digits == 4
    assert ok.verdict == "optimal"
    assert ok.rule.separation <= ok.rule.file_rounding, "a rounded optimum lies within rho"
    assert ok.first_order.decrement <= ok.rule.file_rounding

    read = match(graph, read_estimate(truncated))
    rng = np.random.default_rng(0)
    signs = rng.choice([-1.0, 1.0], size=read.rounding.shape)
    x = np.concatenate([read.poses.ravel(), read.landmarks.ravel()]) + 10 * read.rounding * signs
    n = read.poses.size
    moved = tmp_path / "moved.g2o"
    moved.write_text(_g2o_vertices(graph, x[:n].reshape(-1, 3), x[n:].reshape(-1, 2), 4))
    off = verify_files(src, moved)
    print(off.pretty_str())
    assert off.precision.significant_digits == 4
    np.testing.assert_allclose(off.rule.file_rounding, ok.rule.file_rounding, rtol=0.05)
    assert off.verdict == "not converged"
    assert off.first_order.decrement > 2 * off.rule.optimality_tolerance


def test_a_truncated_course_optimum_is_optimal_and_ten_half_units_off_is_not(
    tmp_path: Path,
) -> None:
    """The course model, prior kept (no gauge): GTSAM's optimum of 2d_nonlinear written with 5
    significant digits is optimal against that precision; moved by 10 half-units each it is
    not converged."""
    from conftest import course_path

    from compare.verify.course import course_optimum
    from native.io.course_state import read_state
    from native.schema.dataset import load

    problem = course_path("2d_nonlinear")
    dataset = load(problem)
    best, _ = course_optimum(dataset, "unit")
    x = dataset.layout.join(best.trajectory, best.landmarks)
    truncated = tmp_path / "x5.csv"
    np.savetxt(truncated, x, fmt="%.5g")
    ok = verify_files(problem, truncated)
    print(ok.pretty_str())
    assert ok.precision.significant_digits == 5
    assert ok.verdict == "optimal"
    assert ok.rule.separation <= ok.rule.file_rounding
    x5, q, _ = read_state(truncated, dataset.layout)
    signs = np.random.default_rng(1).choice([-1.0, 1.0], size=q.shape)
    moved = tmp_path / "moved.csv"
    np.savetxt(moved, x5 + 10 * q * signs, fmt="%.5g")
    off = verify_files(problem, moved)
    print(off.pretty_str())
    assert off.precision.significant_digits == 5
    assert off.verdict == "not converged"
    assert off.first_order.decrement > 2 * off.rule.optimality_tolerance
