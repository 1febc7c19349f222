"""GTSAM's and SuiteSparse's exceptions on valid graphs: one honest line, the file's vertex
id, exit code 4 pointing to ``--lm`` (never 2, never an empty message)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from helpers import run_cli, tiny_dataset

from native import io
from slam_gtsam import GtsamError, IndeterminantSystem, solve_pose_graph_gtsam
from slam_gtsam.errors import first_line
from slam_gtsam.pose_graph import PoseGraphGtsamConfig, marginals_gtsam

GTSAM_INDETERMINANT = (
    "\nIndeterminate linear system detected while working near variable\n8 (Symbol: 8).\n\n"
    "Thrown when a linear system is ill-posed.  The most common cause for this\nerror is ..."
)
"""The message of GTSAM 4.3's IndeterminantLinearSystemException as Python sees it."""


def weak_link_graph(path: Path, weak: float = 1e-30, first_id: int = 100) -> Path:
    """A 10-pose chain whose middle odometry edge has information ``weak``: valid (every
    information matrix is positive definite), but its normal equations span 32 orders of
    magnitude, so Cholesky meets a non-positive pivot. Ids start at ``first_id`` so that a
    message naming GTSAM's key instead of the file's id shows."""
    lines = [f"VERTEX_SE2 {first_id + t} {t}.0 0 0" for t in range(10)]
    for t in range(9):
        w = weak if t == 4 else 100.0
        lines.append(f"EDGE_SE2 {first_id + t} {first_id + t + 1} 1 0 0 {w} 0 0 {w} 0 {w}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_first_line_skips_the_empty_first_line_and_joins_the_sentence() -> None:
    text = first_line(RuntimeError(GTSAM_INDETERMINANT))
    assert text == "Indeterminate linear system detected while working near variable 8 (Symbol: 8)."
    assert first_line(RuntimeError("")) == "RuntimeError"


def test_indeterminant_names_the_iteration_and_the_file_vertex(tmp_path: Path) -> None:
    graph = io.read(weak_link_graph(tmp_path / "weak.g2o"))
    with pytest.raises(IndeterminantSystem) as info:
        solve_pose_graph_gtsam(graph)
    message = str(info.value)
    print(message)
    assert "\n" not in message
    assert message.startswith("weak: GTSAM gn/colamd/multifrontal_cholesky iteration 1: ")
    assert "pose vertex 10" in message  # the file's id (10x), not GTSAM's key (0..9)
    assert "--lm" in message


def test_levenberg_marquardt_solves_the_weak_link_graph(tmp_path: Path) -> None:
    graph = io.read(weak_link_graph(tmp_path / "weak.g2o"))
    estimate = solve_pose_graph_gtsam(graph, PoseGraphGtsamConfig(optimizer="lm"))
    assert estimate.cost < 1e-12, estimate.cost  # the measurements are consistent


@pytest.mark.parametrize(
    "argv",
    [
        ("solve", "--backend", "gtsam"),
        ("compare",),
        ("solve",),  # native: CHOLMOD's "not positive definite" (SuiteSparse)
    ],
    ids=["solve-gtsam", "compare", "solve-native-cholmod"],
)
def test_cli_exits_4_with_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, argv: tuple[str, ...]
) -> None:
    path = weak_link_graph(tmp_path / "weak.g2o")
    code, _, err = run_cli(capsys, argv[0], path, *argv[1:])
    print(err)
    assert code == 4, err
    lines = [line for line in err.strip().splitlines() if " comparing ..." not in line]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("slam-xcheck: cannot solve reliably: weak: "), lines[0]
    assert lines[0].rstrip(": ") == lines[0], lines[0]
    assert "--lm" in lines[0], lines[0]


def test_marginals_of_an_indeterminant_system_are_one_line(tmp_path: Path) -> None:
    graph = io.read(weak_link_graph(tmp_path / "weak.g2o", weak=1e-300))
    poses = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    with pytest.raises(GtsamError) as info:
        marginals_gtsam(graph, poses, np.zeros((0, 2)))
    print(info.value)
    assert "\n" not in str(info.value)
    assert "Marginals" in str(info.value)


def test_course_solve_maps_an_indeterminant_system_to_exit_4(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``solve --backend gtsam`` on a course dataset: GTSAM's indeterminant system on a
    validated dataset is a `NumericalFailure` (exit 4), its other errors stay input errors."""
    import slam_gtsam
    from compare.cli.solve import solve_gtsam
    from compare.errors import NumericalFailure, UsageError

    dataset = tiny_dataset("bearing_range", np.random.default_rng(21))

    def indeterminant(*args: object, **kwargs: object) -> None:
        raise IndeterminantSystem(f"{dataset.name}: GTSAM Gauss-Newton: indeterminant ...")

    monkeypatch.setattr(slam_gtsam, "solve", indeterminant)
    with pytest.raises(NumericalFailure, match="indeterminant"):
        solve_gtsam(dataset, slam_gtsam.GtsamConfig(), 1)

    def other(*args: object, **kwargs: object) -> None:
        raise GtsamError(f"{dataset.name}: GTSAM Gauss-Newton: something else")

    monkeypatch.setattr(slam_gtsam, "solve", other)
    with pytest.raises(UsageError, match="something else"):
        solve_gtsam(dataset, slam_gtsam.GtsamConfig(), 1)
