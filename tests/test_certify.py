"""The certificate (`compare.certify`): the relaxed cost against its definition, its
gradient and Hessian by finite differences, the certificate at optima (native's, and
GTSAM's and g2o's own files), local minima refused and escaped on public files, what is not
applicable, and the command's exit codes, JSON and ``--output``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from public_data import data_path, spec
from verify_clients import client, g2o_optimize

from compare.certify import certify_estimate, certify_point, not_applicable, relaxation
from compare.certify.local_search import certificate_matrix, descend, multipliers, normalize
from compare.cli import main
from native import io
from native.pose_graph.initialization import initial_values
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from native.schema.pose_graph import PoseGraph


@pytest.fixture(scope="module")
def landmark_graph() -> PoseGraph:
    return io.read(data_path("simulation-pose-landmark.g2o"))


def _relaxed_by_definition(graph: PoseGraph, poses: np.ndarray, landmarks: np.ndarray) -> float:
    """The relaxed cost edge by edge: ``kappa (2 - 2 cos phi) + tau ||t_j - t_i - R_i t||²``
    and ``tau ||l - t_i - R_i z||²`` with SE-Sync's weights."""
    total = 0.0
    rp = graph.relative_pose
    for k in range(rp.size):
        i, j = rp.i[k], rp.j[k]
        info = rp.information[k]
        tau = 2.0 / np.trace(np.linalg.inv(info[:2, :2]))
        phi = poses[j, 2] - poses[i, 2] - rp.z[k, 2]
        c, s = np.cos(poses[i, 2]), np.sin(poses[i, 2])
        e = poses[j, :2] - poses[i, :2] - np.array([[c, -s], [s, c]]) @ rp.z[k, :2]
        total += info[2, 2] * (2.0 - 2.0 * np.cos(phi)) + tau * e @ e
    xy = graph.landmark_xy
    for k in range(xy.size):
        i, j = xy.i[k], xy.j[k]
        tau = 2.0 / np.trace(np.linalg.inv(xy.information[k]))
        c, s = np.cos(poses[i, 2]), np.sin(poses[i, 2])
        e = landmarks[j] - poses[i, :2] - np.array([[c, -s], [s, c]]) @ xy.z[k]
        total += tau * e @ e
    return float(total)


def test_relaxed_cost_is_its_definition(landmark_graph: PoseGraph) -> None:
    rng = np.random.default_rng(3)
    poses, landmarks = initial_values(landmark_graph)
    poses = poses + rng.normal(0, 0.3, poses.shape)
    rel = relaxation(landmark_graph)
    got = rel.cost(rel.lift(poses, landmarks))
    want = _relaxed_by_definition(landmark_graph, poses, landmarks)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    back_poses, back_landmarks = rel.poses_of(rel.lift(poses, landmarks)[:, 0])
    np.testing.assert_allclose(np.cos(back_poses[:, 2] - poses[:, 2]), 1.0, rtol=1e-14)
    np.testing.assert_allclose(back_landmarks, landmarks, rtol=0, atol=0)


@pytest.mark.parametrize("rank", [1, 2, 3])
def test_riemannian_gradient_and_hessian_by_finite_differences(
    landmark_graph: PoseGraph, rank: int
) -> None:
    """``d/dt f(R(U + t xi)) = <2 S U, xi>`` and, at a stationary point, the second
    derivative is ``2 <xi, S xi>`` (the Hessian the local search and the escape use)."""
    rel = relaxation(landmark_graph)
    rng = np.random.default_rng(rank)
    U = normalize(rel, rng.standard_normal((rel.n_rows, rank)))
    xi = rng.standard_normal(U.shape)
    rot = rel.rotation_rows
    blocks = U[rot].reshape(rel.n_poses, -1)
    step = xi[rot].reshape(rel.n_poses, -1)
    step -= np.sum(step * blocks, axis=1)[:, None] * blocks  # tangent at U
    xi[rot] = step.reshape(-1, rank)
    S = certificate_matrix(rel, multipliers(rel, U))
    h = 1e-6
    fd = (rel.cost(normalize(rel, U + h * xi)) - rel.cost(normalize(rel, U - h * xi))) / (2 * h)
    np.testing.assert_allclose(fd, 2.0 * np.sum((S @ U) * xi), rtol=1e-6)
    st = descend(rel, U)
    assert st.converged, st
    U = st.U
    S = certificate_matrix(rel, multipliers(rel, U))
    blocks = U[rot].reshape(rel.n_poses, -1)
    step = xi[rot].reshape(rel.n_poses, -1)
    step -= np.sum(step * blocks, axis=1)[:, None] * blocks
    xi[rot] = step.reshape(-1, rank)
    h = 1e-4
    second = (
        rel.cost(normalize(rel, U + h * xi))
        - 2 * rel.cost(U)
        + rel.cost(normalize(rel, U - h * xi))
    ) / h**2
    np.testing.assert_allclose(second, 2.0 * np.sum(xi * (S @ xi)), rtol=1e-4)


def test_native_optimum_is_certified_globally_optimal(landmark_graph: PoseGraph) -> None:
    best = solve_pose_graph(landmark_graph, PoseGraphSolverConfig(optimizer="lm"))
    report = certify_estimate(landmark_graph, best.poses, best.landmarks, label="native")
    print(report.verdict, report.certificate)
    assert report.verdict == "globally optimal"
    c = report.certificate
    assert c.certified, c
    assert c.lambda_min >= -c.eta, c
    assert report.agrees
    # the multipliers make S x = 0 at the stationary point, up to its stationarity
    rel = relaxation(landmark_graph)
    S = certificate_matrix(rel, multipliers(rel, report.stationary.U))
    assert np.linalg.norm(S @ report.stationary.U) <= c.eta_parts["stationarity"] * np.sqrt(c.scale)


def _local_minimum(graph: PoseGraph, seed: int, spread: float, optimizer: str) -> object:
    """Native ``optimizer`` from the file's start with every heading perturbed by
    N(0, spread²) [rad]: a converged run whose chi2 is far above the optimum's."""
    rng = np.random.default_rng(seed)
    poses, landmarks = initial_values(graph)
    poses = poses.copy()
    poses[:, 2] += rng.normal(0.0, spread, len(poses))
    config = PoseGraphSolverConfig(optimizer=optimizer, max_iterations=300)  # type: ignore[arg-type]
    run = solve_pose_graph(graph, config, initial=(poses, landmarks))
    assert run.converged, run.notes
    return run


@pytest.mark.parametrize(
    ("name", "seed", "spread", "optimizer"),
    [
        ("simulation-pose-landmark.g2o", 2, 1.5, "gn"),
        ("w100.graph", 1, 1.0, "lm"),
    ],
)
def test_local_minimum_is_refused_and_escaped(
    name: str, seed: int, spread: float, optimizer: str
) -> None:
    """A converged run from a bad start (a local minimum of chi2, far above the optimum) is
    refused; the escape reaches a certified point whose refinement agrees with native's
    optimum from the file's start by the agreement rule."""
    fmt, ignore, _ = spec(name)
    graph = io.read(data_path(name), fmt=fmt, ignore_tags=ignore)
    best = solve_pose_graph(graph, PoseGraphSolverConfig(optimizer="lm"))
    local = _local_minimum(graph, seed, spread, optimizer)
    assert local.cost > 2 * best.cost  # type: ignore[attr-defined]
    report = certify_estimate(graph, local.poses, local.landmarks, label="local")  # type: ignore[attr-defined]
    print(report.verdict, report.chi2_estimate, report.chi2_refined, report.timings)
    assert report.verdict in ("not optimal", "not certified")
    assert report.lower_found
    assert report.final_certificate.certified
    from compare.checks.agreement import agree
    from compare.problem import Estimate, pose_graph_problem
    from compare.verify.pose_graph import in_gauge_of

    problem = pose_graph_problem(graph, best.poses)
    refined = in_gauge_of(Estimate.of(best), Estimate.of(report.refined))  # best's pose 0
    verdict = agree(refined, best, problem)
    print(verdict.pretty_str())
    assert verdict.passed


def test_bearing_range_is_not_applicable() -> None:
    graph = io.read(data_path("victoria_park.txt"), fmt="gtsam")
    reason = not_applicable(graph)
    assert reason is not None
    assert "bearing-range" in reason


def test_cli_not_applicable_and_course_models(capsys: pytest.CaptureFixture[str]) -> None:
    path = str(data_path("victoria_park.txt"))
    assert main(["certify", path, "--format", "gtsam"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "not applicable" in err[0], err
    assert "bearing-range" in err[0], err
    linear = Path(__file__).resolve().parents[1] / "data" / "sim_linear.npz"
    if linear.exists():
        assert main(["certify", str(linear)]) == 0
        assert "globally optimal: linear least squares" in capsys.readouterr().out
        assert main(["certify", str(linear), "--output", "x.npz"]) == 2
        assert "solve --output" in capsys.readouterr().err
    bearing = Path(__file__).resolve().parents[1] / "data" / "sim_bearing_range.npz"
    if bearing.exists():
        assert main(["certify", str(bearing)]) == 2
        assert "not applicable" in capsys.readouterr().err


def test_cli_local_minimum_json_and_output(tmp_path: Path, landmark_graph: PoseGraph) -> None:
    """Exit 1 for a local minimum; the JSON carries the verdict, lambda_min, eta, both chi2
    and the seconds; ``--output`` writes the lower chi2 as g2o, which certifies (exit 0)."""
    local = _local_minimum(landmark_graph, 2, 1.5, "gn")
    est = tmp_path / "local.npz"
    from native.io.estimates import npz_bytes

    est.write_bytes(npz_bytes(landmark_graph, local.poses, local.landmarks))  # type: ignore[attr-defined]
    src = str(data_path("simulation-pose-landmark.g2o"))
    out, doc_path = tmp_path / "best.g2o", tmp_path / "c.json"
    code = main(["certify", src, str(est), "--output", str(out), "--json", str(doc_path)])
    assert code == 1
    doc = json.loads(doc_path.read_text())
    assert doc["schema"] == "slam-xcheck.certify/1"
    assert doc["verdict"] == "not optimal"
    assert doc["lower_found"]
    assert doc["chi2_certified"] < doc["chi2_estimate"]
    for key in ("lambda_min", "eta", "seconds"):
        assert key in doc
    assert main(["certify", src, str(out)]) == 0


def test_cli_bad_inputs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = str(data_path("simulation-pose-landmark.g2o"))
    assert main(["certify", src, "--max-rank", "1"]) == 2
    assert main(["certify", src, str(tmp_path / "missing.g2o")]) == 2
    assert main(["certify", src, "--output", str(tmp_path)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3, lines


@pytest.mark.parametrize("name", ["intel-freiburg.g2o", "manhattan-sesync.g2o"])
def test_gtsam_writeg2o_estimate_is_certified(tmp_path: Path, name: str) -> None:
    """GTSAM's own LM from its LAGO initialization (``gtsam.lago.initialize``, GTSAM's
    planar counterpart of chordal initialization), written with ``gtsam.writeG2o``:
    certified globally optimal. (LAGO accepts only diagonal noise models: it is run on a
    copy of the graph with each factor's marginal standard deviations.)"""
    gtsam = client("gtsam")
    src = data_path(name)
    graph, initial = gtsam.readG2o(str(src), False)
    diagonal = gtsam.NonlinearFactorGraph()
    for k in range(graph.size()):
        f = graph.at(k)
        R = f.noiseModel().R()
        sigmas = np.sqrt(np.diag(np.linalg.inv(R.T @ R)))
        noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        diagonal.add(gtsam.BetweenFactorPose2(f.keys()[0], f.keys()[1], f.measured(), noise))
    prior = gtsam.PriorFactorPose2(
        0, initial.atPose2(0), gtsam.noiseModel.Diagonal.Sigmas(np.full(3, 1e-6))
    )
    diagonal.add(prior)
    graph.add(prior)
    start = gtsam.lago.initialize(diagonal)
    result = gtsam.LevenbergMarquardtOptimizer(graph, start).optimize()
    out = tmp_path / "gtsam.g2o"
    gtsam.writeG2o(graph, result, str(out))
    assert main(["certify", str(src), str(out)]) == 0


def test_g2o_estimate_is_certified(tmp_path: Path) -> None:
    """Real g2o (g2opy: load, Gauss-Newton, save) in its own residual convention."""
    src = data_path("simulation-pose-landmark.g2o")
    out = tmp_path / "g2o.g2o"
    g2o_optimize(src, out, 20)
    assert main(["certify", str(src), str(out), "--convention", "g2o"]) == 0


def test_certificate_of_a_rank_two_point_is_rank_two(landmark_graph: PoseGraph) -> None:
    """A lifted optimum ([x, 0] at the certified x) is certified at rank 2 as well: the
    certificate does not depend on the rank of the point, only on ``S``."""
    best = solve_pose_graph(landmark_graph, PoseGraphSolverConfig(optimizer="lm"))
    rel = relaxation(landmark_graph)
    x = descend(rel, rel.lift(best.poses, best.landmarks)).U
    lifted = np.hstack([x, np.zeros_like(x)])
    c1, c2 = certify_point(rel, x), certify_point(rel, lifted)
    assert c1.certified
    assert c2.certified
    assert c2.rank == 2
    np.testing.assert_allclose(c2.lambda_min, c1.lambda_min, atol=c1.eta + c2.eta)


def test_compare_flags_a_local_minimum_both_backends_agree_on(
    tmp_path: Path, landmark_graph: PoseGraph, capsys: pytest.CaptureFixture[str]
) -> None:
    """The brief's case: both solvers start in the basin of a local minimum (the file's
    vertices are a bad start) and agree there; the ``global`` row refuses it and names the
    lower chi2, so ``compare`` exits 1 with that diagnosis."""
    from dataclasses import replace

    rng = np.random.default_rng(2)
    poses, landmarks = initial_values(landmark_graph)
    poses = poses.copy()
    poses[:, 2] += rng.normal(0.0, 1.5, len(poses))
    bad = tmp_path / "bad_start.g2o"
    io.write(replace(landmark_graph, poses=poses, landmarks=landmarks), bad, "g2o")
    code = main(["compare", str(bad), "--marginals", "0", "--lm"])
    out = capsys.readouterr().out
    print(out)
    assert code == 1
    assert "the backends agree, at a point that is not the global optimum" in out
    assert "a lower chi2 was found" in out


@pytest.mark.parametrize(
    ("start", "final", "agrees", "lower", "verdict"),
    [
        (True, True, True, False, "globally optimal"),
        (True, True, False, True, "not optimal"),
        (True, True, False, False, "certified"),
        (False, True, True, False, "globally optimal"),  # escaped, refined back to it
        (False, True, False, True, "not optimal"),
        (False, True, False, False, "not certified"),  # the estimate's own basin failed
        (False, False, False, True, "not certified"),  # budget: lower found, not certified
    ],
)
def test_verdicts(start: bool, final: bool, agrees: bool, lower: bool, verdict: str) -> None:
    from dataclasses import replace

    from compare.certify.run import _verdict

    rel = relaxation(io.read(data_path("simulation-pose-landmark.g2o")))
    U = np.zeros((rel.n_rows, 1))
    U[rel.rotation_rows] = np.tile([[1.0], [0.0]], (rel.n_poses, 1))
    base = certify_point(rel, U)
    a, b = replace(base, certified=start), replace(base, certified=final)
    assert _verdict(a, b, agrees, lower) == verdict


def _covariance_reading(graph: PoseGraph) -> PoseGraph:
    """victoria_park's iSAM lines with their six (three) noise numbers read as the upper
    triangle of a covariance, as GTSAM reads that file's noise (σ = 1 cm, 2 mm, 2 mrad on
    odometry; iSAM's own square-root-information reading makes them σ = 10 km): the graph
    the issue measured (native LM from the odometry at chi2 646,386; the certified 6,184.12).
    The reader gives ``Omega = Rᵀ R`` with ``R`` those numbers; they are read back from it."""
    from dataclasses import replace

    def table(t):  # type: ignore[no-untyped-def]
        R = np.swapaxes(np.linalg.cholesky(t.information), -1, -2)
        upper = np.triu(R)
        cov = upper + np.swapaxes(upper, -1, -2) - upper * np.eye(t.dim)
        return replace(t, information=np.linalg.inv(cov))

    return replace(
        graph, relative_pose=table(graph.relative_pose), landmark_xy=table(graph.landmark_xy)
    )


@pytest.mark.slow
def test_victoria_park_local_minimum_is_refused_and_escaped() -> None:
    """The issue's 7,000-pose landmark graph (landmark-in-frame factors): native LM from the
    file's odometry converges at a local minimum (chi2 ~6.5e5); the certificate refuses it
    (lambda_min ~ -292), the staircase certifies a rank-2 point whose rounding is certified
    at rank 1, and its refinement is chi2 6,184.12, as the issue's independent certificate
    found."""
    graph = _covariance_reading(io.read(data_path("victoria_park.txt"), fmt="isam"))
    local = solve_pose_graph(graph, PoseGraphSolverConfig(optimizer="lm", max_iterations=500))
    assert local.converged, local.notes
    report = certify_estimate(graph, local.poses, local.landmarks, label="native LM")
    print(report.verdict, report.chi2_estimate, report.chi2_refined, report.timings)
    assert report.verdict == "not optimal"
    assert not report.certificate.certified
    assert report.final_certificate.certified
    assert report.chi2_estimate > 100 * report.chi2_refined
    np.testing.assert_allclose(report.chi2_refined, 6184.12, rtol=1e-6)


def test_a_point_that_is_not_finite_is_a_numerical_failure(landmark_graph: PoseGraph) -> None:
    from compare.errors import NumericalFailure

    rel = relaxation(landmark_graph)
    with pytest.raises(NumericalFailure, match="not finite"):
        certify_point(rel, np.full((rel.n_rows, 1), np.nan))
