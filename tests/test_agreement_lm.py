"""``compare --lm`` / ``--max-iterations``: Levenberg-Marquardt on both backends, damped
alike, agrees at the same point of graphs that Gauss-Newton cannot solve from their start;
the ``global`` row says whether that point is the global optimum (on the drifting corridor
it is not: both reach a local minimum from the rotated start)."""

from __future__ import annotations

from pathlib import Path

import gtsam
import numpy as np
import pytest
from helpers import npz_arrays, run_cli, tiny_dataset, write_npz
from pose_graph_helpers import drifting_corridor

from compare.checks.pose_graph import compare_pose_graph
from compare.tolerances import Tolerances
from native import io
from native.schema.dataset import Model

pytestmark = pytest.mark.agreement


@pytest.fixture(scope="module")
def diverging_graph(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`drifting_corridor`: Gauss-Newton raises chi2 ~9x at its first step on both backends."""
    return io.write(drifting_corridor(), tmp_path_factory.mktemp("lm") / "diverging.g2o")


@pytest.fixture(scope="module")
def indeterminant_graph(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`drifting_corridor` with its weak link: GTSAM's Gauss-Newton raises an indeterminant
    system at its first iteration."""
    path = tmp_path_factory.mktemp("lm") / "indeterminant.g2o"
    return io.write(drifting_corridor(weak_link=10), path)


def test_agreement_lm_on_the_diverging_graph(
    capsys: pytest.CaptureFixture[str], diverging_graph: Path
) -> None:
    code, out, err = run_cli(capsys, "compare", diverging_graph)
    assert code == 0, out + err
    assert "Gauss-Newton diverges on both backends" in out  # without --lm: no optimum
    code, out, err = run_cli(capsys, "compare", diverging_graph, "--lm", "--max-iterations", 300)
    print(out)
    assert "reference gtsam:lm/colamd/multifrontal_cholesky" in out
    assert "native:lm/cholmod" in out
    assert "Levenberg-Marquardt schedules" in out
    assert "diverges" not in out
    # Both backends' LM, damped alike, reach the same point (chi2 ~6709) and agree on every
    # row; the certificate refuses it: the start's rotated headings led both into a local
    # minimum, and the escape finds the corridor's optimum (chi2 ~0.63). compare exits 1.
    assert code == 1, out + err
    assert "the backends agree, at a point that is not the global optimum" in out
    assert "a lower chi2 was found" in out
    code, out, err = run_cli(
        capsys, "compare", diverging_graph, "--lm", "--max-iterations", 300, "--no-certify"
    )
    assert code == 0, out + err
    assert "everything agrees" in out


def test_agreement_without_lm_an_indeterminant_graph_exits_4(
    capsys: pytest.CaptureFixture[str], indeterminant_graph: Path
) -> None:
    code, _, err = run_cli(capsys, "compare", indeterminant_graph)
    print(err)
    assert code == 4, err
    (line,) = [x for x in err.strip().splitlines() if " comparing ..." not in x]
    assert "indeterminant linear system" in line
    assert "iteration 1" in line
    assert "--lm" in line


def _tiny_npz(folder: Path, model: Model, seed: int) -> Path:
    dataset = tiny_dataset(model, np.random.default_rng(seed))
    return write_npz(folder / "tiny.npz", npz_arrays(dataset))


def test_agreement_lm_on_a_bearing_range_dataset(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    path = _tiny_npz(tmp_path, "bearing_range", 24)
    code, out, err = run_cli(capsys, "compare", path, "--lm", "--max-iterations", 200)
    print(out)
    assert code == 0, out + err
    assert "lm/" in out
    assert "the optima are compared" in out


def test_lm_options_refused_on_a_linear_dataset(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, _, err = run_cli(capsys, "compare", _tiny_npz(tmp_path, "linear", 25), "--lm")
    assert code == 2, err
    assert "bearing-range model and pose graphs" in err


@pytest.mark.slow
def test_agreement_lm_on_victoria_park() -> None:
    """GTSAM's own victoria_park (6,969 poses, 151 landmarks): Gauss-Newton raises chi2 at its
    first step on both backends; LM on both, damped alike, stops where the damped step no
    longer changes chi2. Native then polishes with Gauss-Newton steps to the exact optimum;
    GTSAM's LM stays short of it (one more exact step would lower its chi2 by ~2e-5, beyond
    chi2's rounding): the rule names GTSAM, with that figure, and the pair agrees."""
    graph = io.read(gtsam.findExampleDataFile("victoria_park"), "gtsam")
    comparison = compare_pose_graph(graph, Tolerances(), optimizer="lm", max_iterations=500)
    print(comparison.table())
    checks = {c.name: c for c in comparison.checks}
    assert comparison.reference.converged, comparison.reference.notes
    assert all(run.converged for run in comparison.runs)
    assert any("polished" in n for run in comparison.runs for n in run.notes)
    assert checks["optimality"].passed, checks["optimality"]
    assert checks["optimality"].value <= checks["optimality"].tolerance
    assert checks["separation"].passed, checks["separation"]
    assert checks["GTSAM's error"].passed, checks["GTSAM's error"]
    assert comparison.passed, comparison.table()
