"""Messages on hostile or broken inputs: a SyntaxError names the file and line, checks that
could not run are counted as skipped, no message repeats the dataset name."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
from conftest import DATA_DIR
from helpers import npz_arrays, run_cli, tiny_dataset, write_npz
from homework.variants import CORRECT

from compare.homework.sandbox import bubblewrap as sandbox
from compare.homework.sandbox.runner import Worker


def _sandbox_flags() -> list[str]:
    """``--unsandboxed`` where this machine cannot create the sandbox (what is tested here
    does not depend on it)."""
    try:
        sandbox.probe()
    except sandbox.SandboxError:
        return ["--unsandboxed"]
    return []


def _broken_linear(tmp_path: Path) -> Path:
    folder = tmp_path / "student"
    shutil.copytree(CORRECT, folder)
    lines = (folder / "linear.py").read_text().splitlines()
    lines.insert(20, "def broken(:")
    (folder / "linear.py").write_text("\n".join(lines) + "\n")
    return folder


def test_a_syntax_error_names_the_file_and_the_line(tmp_path: Path) -> None:
    folder = _broken_linear(tmp_path)
    with Worker(folder, sandbox=not _sandbox_flags()) as worker:
        out = worker.import_module("linear", ["create_linear_system"])
    assert not out.ok
    assert "SyntaxError" in str(out.error)
    assert out.where == "linear.py:21", out.where


def test_checks_that_could_not_run_are_counted_as_skipped(tmp_path: Path, capsys) -> None:
    folder = _broken_linear(tmp_path)
    card_path = tmp_path / "card.json"
    data = ["--data", str(DATA_DIR / "sim_linear.npz"), "--checks", "linear"]
    code, printed, _ = run_cli(
        capsys, "homework", folder, *data, "--quiet", "--json", card_path, *_sandbox_flags()
    )
    assert code == 1, printed
    assert "SyntaxError: invalid syntax at linear.py:21" in printed
    card = json.loads(card_path.read_text())
    # each system build that failed (the dataset, and the coverage probe's dataset) leaves
    # its comparison with GTSAM skipped, counted as such
    assert card["counts"] == {"pass": 0, "fail": 2, "skip": 2}, card["counts"]
    skipped = [ln for ln in card["lines"] if ln["verdict"] == "skip"]
    assert [ln["check"].split(" on ")[0] for ln in skipped] == ["blocks vs GTSAM"] * 2
    assert "2 failed, 2 skipped" in printed


def test_a_solver_error_names_the_dataset_once(tmp_path: Path, capsys) -> None:
    arrays = npz_arrays(tiny_dataset("bearing_range", np.random.default_rng(2)))
    observations = arrays["observations"]
    first = int(observations[0, 1])
    observations[observations[:, 1] == first, 3] = 1e-300  # the landmark starts on the robot
    path = write_npz(tmp_path / "zero_range.npz", arrays)
    code, _, err = run_cli(capsys, "solve", path, "--method", "default")
    # valid input no solver can linearize: exit 4 (compare.errors.EXIT_NUMERICS), one line
    assert code == 4, err
    assert len(err.strip().splitlines()) == 1, err
    assert "zero_range: observation 0" in err
    assert "coincides with the robot" in err
    assert err.count("zero_range") == 1, err
