"""Pose-graph faults: each is caught by the per-factor linearization check and named by kind
and block; without a fault the harness is native's own linearization (the deeper checks'
agreement is in tests/test_agreement_pose_graph.py)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA_DIR
from helpers import assert_one_line_error, run_cli
from pose_graph_helpers import random_pose_graph
from public_data import data_path

from compare.checks.pose_graph import compare_pose_graph
from compare.errors import UsageError
from compare.faults import FAULTS
from compare.faults.pose_graph import (
    POSE_GRAPH_FAULTS,
    fault_verdict,
    faulty_linearize,
    faulty_side,
    graph_problem,
    misread_information,
    solve_with_fault,
)
from compare.problem import course_problem
from compare.tolerances import Tolerances
from native import io
from native.pose_graph.initialization import initial_values
from native.pose_graph.linearization import linearize, whiten
from native.pose_graph.solver import solve_pose_graph
from native.schema.dataset import load

EXPECTED_BLOCK = {
    "between_transposed": "∂e/∂θ_i",
    "heading_unwrapped": "residual",
    "jr_inverse_dropped": "∂e/∂θ_i",
    "landmark_xy_sign": "∂e/∂x_i",
    "information_order": "Ω",
    "gauge_wrong_pose": "structure",
}


def test_fault_harness_without_fault_is_native_linearize() -> None:
    graph, _, _ = random_pose_graph(np.random.default_rng(3))
    poses, landmarks = initial_values(graph)
    A, b = linearize(whiten(graph, poses), poses, landmarks)
    A_h, b_h = faulty_linearize(None, graph, poses, landmarks, poses)
    np.testing.assert_allclose(A_h.toarray(), A.toarray(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(b_h, b, rtol=0, atol=1e-12)
    ours = solve_with_fault(None, graph, "cholmod", (poses, landmarks))
    native = solve_pose_graph(graph, initial=(poses, landmarks))
    np.testing.assert_allclose(ours.cost, native.cost, rtol=1e-12)


def test_misread_information_reads_toro_positions() -> None:
    omega = np.array([[[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, 6.0]]])
    out = misread_information(omega)[0]
    # g2o's list (1 2 3 4 5 6) read as TORO's xx xy yy θθ xθ yθ
    np.testing.assert_array_equal(out, [[1.0, 2.0, 5.0], [2.0, 3.0, 6.0], [5.0, 6.0, 4.0]])


@pytest.mark.parametrize("name", list(POSE_GRAPH_FAULTS))
@pytest.mark.parametrize("file", ["simulation-pose-landmark.g2o", "intel-freiburg.g2o"])
def test_pose_graph_fault_caught_and_named(name: str, file: str) -> None:
    graph = io.read(data_path(file))
    fault = POSE_GRAPH_FAULTS[name]
    problem = graph_problem(graph)
    if not fault.applies_to(problem):
        pytest.skip(fault.why_not(problem))
    result = compare_pose_graph(graph, Tolerances(), native=faulty_side(fault, graph), marginals=0)
    verdict = fault_verdict(fault, result)
    print(result.table())
    assert not result.passed
    assert result.linearization is not None
    assert set(result.linearization.differing) == set(fault.factor_kinds), verdict
    assert "DETECTED" in verdict
    kinds = [k for k in result.linearization.kinds if not k.passed]
    assert any(EXPECTED_BLOCK[name] in b for k in kinds for b in k.blocks), kinds[0].summary()
    assert result.diagnosis.startswith(kinds[0].summary())


def test_landmark_fault_on_a_graph_without_landmarks_is_refused() -> None:
    graph = io.read(data_path("intel-sesync.g2o"))
    fault = POSE_GRAPH_FAULTS["landmark_xy_sign"]
    why = fault.why_not(graph_problem(graph))
    assert why.startswith("it needs landmark_in_frame factors, and intel-sesync has"), why
    with pytest.raises(UsageError, match="does not apply to intel-sesync: it needs landmark_in"):
        faulty_side(fault, graph)


def test_pose_graph_faults_are_the_catalogues_pose_entries() -> None:
    """One catalogue: the pose-graph faults are its entries with SE(2) pose variables."""
    assert list(POSE_GRAPH_FAULTS) == [n for n, f in FAULTS.items() if f.variables == "pose"]
    assert all(POSE_GRAPH_FAULTS[n] is FAULTS[n] for n in POSE_GRAPH_FAULTS)
    graph, _, _ = random_pose_graph(np.random.default_rng(2))
    problem = graph_problem(graph)
    for name, fault in FAULTS.items():
        assert fault.applies_to(problem) == (fault.variables == "pose"), name


def test_course_fault_on_a_pose_graph_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """A course fault on a .g2o file is a one-line error before any solving (it once ran the
    unmodified code and printed 'everything agrees')."""
    path = data_path("intel-freiburg.g2o")
    code, out, err = run_cli(capsys, "compare", path, "--inject", "jacobian_sign")
    assert_one_line_error(
        code,
        err,
        "fault jacobian_sign does not apply to intel-freiburg",
        "mistake of the course's code",
        "SE(2) poses with headings",
    )
    assert "comparing" not in err  # refused before any work
    assert out == ""


def test_pose_graph_fault_on_a_course_file_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """``compare data/sim_linear.npz --inject heading_unwrapped`` once ran without any fault and
    exited 0 ("everything agrees"); now it is refused before any solving, exit 2."""
    code, out, err = run_cli(
        capsys, "compare", DATA_DIR / "sim_linear.npz", "--inject", "heading_unwrapped"
    )
    assert_one_line_error(
        code,
        err,
        "fault heading_unwrapped does not apply to sim_linear",
        "mistake of pose-graph code",
        "robot positions without heading",
    )
    assert out == ""


def test_every_refusal_names_fault_dataset_and_reason(capsys: pytest.CaptureFixture[str]) -> None:
    """Every inapplicable (fault, file) pair among a course file and two graphs is refused."""
    files = [DATA_DIR / "sim_linear.npz", data_path("intel-sesync.g2o")]
    problems = [course_problem(load(files[0])), graph_problem(io.read(files[1]))]
    refused = 0
    for name, fault in FAULTS.items():
        for path, problem in zip(files, problems, strict=True):
            if fault.applies_to(problem):
                continue
            refused += 1
            code, _, err = run_cli(capsys, "compare", path, "--inject", name, "--marginals", "0")
            assert_one_line_error(code, err, f"fault {name} does not apply to {problem.name}: ")
    assert refused == 2 + 6 + 8 + 1  # bearing faults; pose faults; course faults; landmark_xy


def test_cli_inject_pose_graph_fault(capsys: pytest.CaptureFixture[str]) -> None:
    path = data_path("simulation-pose-landmark.g2o")
    code, out, err = run_cli(capsys, "compare", path, "--inject", "landmark_xy_sign", "-v")
    assert code == 1, out + err
    assert "fault landmark_xy_sign on simulation-pose-landmark: DETECTED" in out
    assert "landmark-xy factors: ∂e/∂x_i differs" in out
    assert "time: gtsam" in out
    code, _, err = run_cli(
        capsys, "compare", data_path("intel-sesync.g2o"), "--inject", "landmark_xy_sign"
    )
    assert_one_line_error(code, err, "it needs landmark_in_frame factors, and intel-sesync has")


def test_cli_list_faults_lists_every_fault_once(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, "compare", "--list-faults")
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split()[:3] == ["fault", "applies", "to"]
    for name, fault in FAULTS.items():
        (line,) = [x for x in lines if x.split()[0] == name]
        assert fault.where() in line
    for name in POSE_GRAPH_FAULTS:
        (line,) = [x for x in lines if x.split()[0] == name]
        assert "pose variables" in line


def test_heading_unwrapped_near_two_pi_is_a_finding_not_a_warning() -> None:
    """On manhattan-sesync many unwrapped heading errors sit at ±2π exactly, where logmap's
    V(w) is singular: the faulty blocks are inf/NaN (under filterwarnings=error a warning
    would raise), and the check still names the relative-pose factors."""
    graph = io.read(data_path("manhattan-sesync.g2o"))
    fault = POSE_GRAPH_FAULTS["heading_unwrapped"]
    result = compare_pose_graph(graph, Tolerances(), native=faulty_side(fault, graph), marginals=0)
    assert "DETECTED" in fault_verdict(fault, result)


def test_a_fault_that_cannot_show_has_no_effect() -> None:
    """example.graph has no pair of headings across ±π: the unwrapped code computes the
    same numbers, every check passes and the verdict says why."""
    graph = io.read(data_path("example.graph"), "gtsam")
    fault = POSE_GRAPH_FAULTS["heading_unwrapped"]
    result = compare_pose_graph(graph, Tolerances(), native=faulty_side(fault, graph), marginals=0)
    assert result.passed, result.table()
    verdict = fault_verdict(fault, result)
    assert "NO EFFECT" in verdict
    assert fault.shows_when in verdict
