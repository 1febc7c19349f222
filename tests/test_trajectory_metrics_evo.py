"""ATE/RPE equal evo's own numbers for the same TUM files: its Python API (every statistic,
to 1e-9 relative) and its ``evo_ape`` / ``evo_rpe`` commands (to the 6 decimals they print)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from verify_clients import client

from native.pose_graph import se2
from native.pose_graph.trajectory_metrics import (
    ErrorStats,
    ate,
    ate_rotation,
    rpe,
    rpe_pairs,
    write_tum,
)

evo_metrics = client("evo.core.metrics")
evo_sync = client("evo.core.sync")
evo_files = client("evo.tools.file_interface")

STATS = ("rmse", "mean", "median", "std", "min", "max")
API_RTOL = 1e-9
"""evo computes in SE(3) matrices (its own Umeyama SVD, quaternion-to-matrix conversion):
agreement to ~1e-12 relative is what double precision leaves; 1e-9 is the stated bound."""
CLI_ATOL = 1.5e-6
"""``evo_ape``/``evo_rpe`` print 6 decimals: half a unit of the last printed place, plus margin."""


def _trajectories(seed: int, n: int = 73) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    truth = np.zeros((n, 3))
    for k in range(1, n):
        truth[k] = se2.compose(truth[k - 1], [1.0, 0.1 * rng.normal(), 0.4 * rng.normal()])
    drift = np.cumsum(rng.normal(0, [0.03, 0.03, 0.01], (n, 3)), axis=0)
    estimate = se2.compose(np.broadcast_to([2.0, -1.0, 0.7], truth.shape), truth + drift)
    return truth, estimate


def _evo(ref_path: Path, est_path: Path):  # type: ignore[no-untyped-def]
    ref = evo_files.read_tum_trajectory_file(str(ref_path))
    est = evo_files.read_tum_trajectory_file(str(est_path))
    return evo_sync.associate_trajectories(ref, est)


def _assert_stats(ours: ErrorStats, theirs: dict[str, float], what: str) -> None:
    for s in STATS:
        mine, other = getattr(ours, s), float(theirs[s])
        print(f"{what} {s}: ours {mine:.15g}, evo {other:.15g}")
        np.testing.assert_allclose(mine, other, rtol=API_RTOL, atol=1e-13, err_msg=f"{what} {s}")


@pytest.fixture
def tum_files(tmp_path: Path) -> tuple[Path, Path, np.ndarray, np.ndarray]:
    truth, estimate = _trajectories(7)
    return (
        write_tum(tmp_path / "ref.tum", truth),
        write_tum(tmp_path / "est.tum", estimate),
        truth,
        estimate,
    )


def test_ate_equals_evo_ape_with_alignment(tum_files) -> None:  # type: ignore[no-untyped-def]
    ref_path, est_path, truth, estimate = tum_files
    ref, est = _evo(ref_path, est_path)
    est.align(ref, correct_scale=False)  # what evo_ape -a does
    for relation, ours in (
        (evo_metrics.PoseRelation.translation_part, ate(estimate, truth)),
        (evo_metrics.PoseRelation.rotation_angle_rad, ate_rotation(estimate, truth)),
    ):
        ape = evo_metrics.APE(relation)
        ape.process_data((ref, est))
        _assert_stats(ours, ape.get_all_statistics(), f"APE {relation.value}")


@pytest.mark.parametrize("delta", [1, 5, 8])
def test_rpe_equals_evo_rpe_over_frames(tum_files, delta: int) -> None:  # type: ignore[no-untyped-def]
    ref_path, est_path, truth, estimate = tum_files
    ref, est = _evo(ref_path, est_path)
    trans, rot = rpe(estimate, truth, delta)
    for relation, ours in (
        (evo_metrics.PoseRelation.translation_part, trans),
        (evo_metrics.PoseRelation.rotation_angle_rad, rot),
    ):
        metric = evo_metrics.RPE(relation, delta, evo_metrics.Unit.frames, all_pairs=False)
        metric.process_data((ref, est))
        assert len(metric.error) == ours.n == len(rpe_pairs(len(truth), delta)[0])
        _assert_stats(ours, metric.get_all_statistics(), f"RPE({delta}) {relation.value}")


def _command(name: str) -> str:
    found = shutil.which(name) or str(Path(sys.executable).with_name(name))
    if not Path(found).exists():
        (pytest.fail if os.environ.get("CI") == "true" else pytest.skip)(f"{name} not installed")
    return found


def _printed_stats(output: str) -> dict[str, float]:
    return {m[0]: float(m[1]) for m in re.findall(r"^\s*(\w+)\s+([-+0-9.e]+)\s*$", output, re.M)}


def test_evo_commands_print_our_numbers(tum_files) -> None:  # type: ignore[no-untyped-def]
    ref_path, est_path, truth, estimate = tum_files
    runs = [
        (["evo_ape", "tum", ref_path, est_path, "-a"], ate(estimate, truth)),
        (
            ["evo_ape", "tum", ref_path, est_path, "-a", "-r", "angle_rad"],
            ate_rotation(estimate, truth),
        ),
        (
            ["evo_rpe", "tum", ref_path, est_path, "--delta", "4", "--delta_unit", "f"],
            rpe(estimate, truth, 4)[0],
        ),
        (
            [
                "evo_rpe",
                "tum",
                ref_path,
                est_path,
                "--delta",
                "4",
                "--delta_unit",
                "f",
                "-r",
                "angle_rad",
            ],
            rpe(estimate, truth, 4)[1],
        ),
    ]
    for argv, ours in runs:
        done = subprocess.run(
            [_command(str(argv[0])), *map(str, argv[1:]), "--no_warnings"],
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )
        printed = _printed_stats(done.stdout)
        for s in STATS:
            label = " ".join(map(str, [argv[0], *argv[4:]]))
            print(f"{label} {s}: ours {getattr(ours, s):.7f}, printed {printed[s]}")
            np.testing.assert_allclose(getattr(ours, s), printed[s], rtol=0, atol=CLI_ATOL)
