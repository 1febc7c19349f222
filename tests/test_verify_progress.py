"""``verify``'s work, once, said: the reference's path (native from the file's start, then
GTSAM from its optimum; from the estimate when the estimate is not converged, which no
reference changes), and a `Progress` line for every phase (threshold 0 here; the CLI's is
one second). No timing is asserted."""

from __future__ import annotations

import io as text_io

import numpy as np
from public_data import data_path

from compare.verify.pose_graph import (
    PoseGraphVerifyConfig,
    arrays_estimate,
    optimum,
    verify_pose_graph,
)
from compare.verify.progress import Progress
from native import io
from native.pose_graph import se2
from native.pose_graph.solver import solve_pose_graph

NAME = "simulation-pose-landmark.g2o"


def _lines(stream: text_io.StringIO) -> list[str]:
    return stream.getvalue().splitlines()


def test_a_stationary_estimate_gets_the_file_starts_reference_with_progress() -> None:
    graph = io.read(data_path(NAME))
    best = solve_pose_graph(graph)
    stream = text_io.StringIO()
    report = verify_pose_graph(
        graph,
        arrays_estimate(graph, best.poses, best.landmarks),
        progress=Progress(stream, after=0.0, every=0.0),
    )
    lines = _lines(stream)
    print("\n".join(lines))
    assert report.verdict == "optimal"
    assert report.optimum.startswith("gtsam:gn/"), report.optimum
    path = next(n for n in report.notes if n.startswith("reference path"))
    assert "native:gn/cholmod from the file's start" in path
    phases = [line.removesuffix(" ...") for line in lines if line.endswith(" ...")]
    assert phases == [
        "verify: linearizing and factorizing at the estimate",
        "verify: reference: native gn/cholmod from the file's start",
        "verify: reference: GTSAM gn from native:gn/cholmod's optimum",
        "verify: linearizing and factorizing at the reference",
    ]
    for phase in phases:
        assert f"{phase.removeprefix('verify: ')}: done in " in stream.getvalue()
    assert any(": iteration 1, chi2 " in line for line in lines), lines


def test_an_unconverged_estimate_is_the_references_start() -> None:
    """Its verdict is not converged whatever the reference; the reference is the optimum
    nearest it, the same one the file's start leads to here (a small perturbation)."""
    graph = io.read(data_path(NAME))
    best = solve_pose_graph(graph)
    poses = best.poses.copy()
    poses[7] = se2.retract(poses[7:8], np.array([[0.05, -0.03, 0.01]]))[0]
    stream = text_io.StringIO()
    estimate = arrays_estimate(graph, poses, best.landmarks)
    report = verify_pose_graph(graph, estimate, progress=Progress(stream, after=0.0))
    print(report.pretty_str())
    assert report.verdict == "not converged"
    assert "the reference started from the estimate" in report.notes[0]
    assert "reference: GTSAM gn from the estimate ..." in stream.getvalue()
    assert "native gn/cholmod from the file's start" not in stream.getvalue()
    file_start = optimum(graph, PoseGraphVerifyConfig())
    from_file = verify_pose_graph(graph, estimate, reference=file_start)
    assert from_file.verdict == report.verdict, "the reference's start changes no verdict"
    assert from_file.rule.estimate == report.rule.estimate


def test_progress_is_quiet_for_short_phases() -> None:
    stream = text_io.StringIO()
    progress = Progress(stream, after=60.0)
    with progress.phase("short"):
        progress.iteration(1, 2.0)
    assert stream.getvalue() == ""
