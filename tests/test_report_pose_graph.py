"""The report's pose-graph section: every figure written and linked, the ellipses only with
marginals, GTSAM's natural-order factor only on small graphs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pose_graph_helpers import random_pose_graph

from compare.checks.pose_graph import compare_pose_graph
from compare.report import pose_graph as report_pose_graph
from compare.report import write_report
from compare.tolerances import Tolerances


@pytest.fixture(scope="module")
def comparison():  # type: ignore[no-untyped-def]
    graph, _, _ = random_pose_graph(np.random.default_rng(11))
    return compare_pose_graph(graph, Tolerances())


def test_report_of_a_pose_graph_has_every_figure(comparison, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    path = write_report([comparison], tmp_path, command="slam-xcheck compare g.g2o")
    text = path.read_text()
    name = comparison.graph.name
    assert "## Pose graphs" in text
    assert f"## {name}" in text
    assert "**Diagnosis:** everything agrees" in text
    for figure in ("estimate", "difference", "ellipses", "factors", "cost"):
        png = tmp_path / f"{name}_{figure}.png"
        assert png.stat().st_size > 0, figure
        assert f"]({name}_{figure}.png)" in text
    assert "χ² consistency" not in text  # the .npz summary only with .npz datasets


def test_ellipses_need_marginals() -> None:
    graph, _, _ = random_pose_graph(np.random.default_rng(12))
    result = compare_pose_graph(graph, Tolerances(), marginals=0)
    assert result.marginal_blocks == {}
    assert report_pose_graph.ellipse_figure(result) is None


def test_natural_ordering_only_on_small_graphs(
    comparison,
    monkeypatch: pytest.MonkeyPatch,  # type: ignore[no-untyped-def]
) -> None:
    asked: list[str] = []
    real = report_pose_graph.pose_graph_factor

    def record(graph, poses, landmarks, ordering):  # type: ignore[no-untyped-def]
        asked.append(ordering)
        return real(graph, poses, landmarks, ordering)

    monkeypatch.setattr(report_pose_graph, "pose_graph_factor", record)
    report_pose_graph.factors_figure(comparison)
    assert asked == ["colamd", "metis", "natural"]
    asked.clear()
    monkeypatch.setattr(report_pose_graph, "NATURAL_MAX_COLS", comparison.graph.layout.n_cols - 1)
    report_pose_graph.factors_figure(comparison)
    assert asked == ["colamd", "metis"]
