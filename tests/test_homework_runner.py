"""The worker process: isolation of the student's code, timeouts, stand-ins, global names."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from homework.variants import CORRECT

from compare.homework.checks.isolation import check_isolation
from compare.homework.sandbox.runner import Item, Stash, Worker

QUICK_TIMEOUT = 3.0
"""Seconds before the endless loop below is killed (a real call takes milliseconds)."""


def _folder(tmp_path: Path, **files: str) -> Path:
    folder = tmp_path / "student"
    folder.mkdir()
    for source in CORRECT.glob("*.py"):
        shutil.copy(source, folder / source.name)
    for name, text in files.items():
        (folder / f"{name}.py").write_text(textwrap.dedent(text))
    return folder


def test_calls_batches_and_stash_in_the_child(tmp_path):
    noisy = (CORRECT / "utils.py").read_text() + "\nprint('hello from the student')\n"
    folder = _folder(tmp_path, utils=noisy)
    with Worker(folder) as worker:
        assert worker.files == ("linear", "solvers", "nonlinear", "utils")
        x = np.arange(24.0)
        out = worker.call(
            "nonlinear",
            "odometry_estimation",
            Item(np.stack([x, 2 * x])),
            Item(np.array([0, 3])),
            map=2,
        )
        assert out.ok, out.error
        np.testing.assert_allclose(out.value, [[2.0, 2.0], [4.0, 4.0]])
        built = worker.call("nonlinear", "warp2pi", 7.0, keep="angle")
        again = worker.call("nonlinear", "warp2pi", Stash("angle"))
        assert again.ok, again.error
        np.testing.assert_allclose(again.value, built.value)
        np.testing.assert_allclose(built.value, 7.0 - 2 * np.pi)
        failed = worker.call(
            "nonlinear",
            "odometry_estimation",
            Item(np.zeros((2, 4))),
            Item(np.array([0, 5])),
            map=2,
        )
        assert not failed.ok
        assert failed.item == 1
        assert "returned shape (0,)" in failed.error


def test_timeout_kills_the_child_and_the_next_call_gets_a_new_one(tmp_path):
    solvers = (
        (CORRECT / "solvers.py")
        .read_text()
        .replace(
            "def solve_default(A, b):\n",
            "def solve_default(A, b):\n    while True:\n        pass\n",
        )
    )
    folder = _folder(tmp_path, solvers=solvers)
    with Worker(folder, timeout=QUICK_TIMEOUT) as worker:
        A = np.eye(3)
        stuck = worker.call("solvers", "solve_default", A, np.ones(3))
        assert stuck.timed_out
        assert stuck.error == f"timed out after {QUICK_TIMEOUT:g} s"
        fine = worker.call("solvers", "solve_pinv", sp.csr_matrix(A), np.ones(3))
        assert fine.ok, fine.error
        np.testing.assert_allclose(fine.value[0], np.ones(3))
        assert worker.restarts == 1


def test_memory_limit_is_a_failed_call_not_a_dead_parent(tmp_path):
    hungry = (CORRECT / "utils.py").read_text() + textwrap.dedent(
        """
        def allocate():
            return np.ones((1 << 40,))
        """
    )
    folder = _folder(tmp_path, utils=hungry)
    with Worker(folder, memory_limit=4 * 2**30) as worker:
        out = worker.call("utils", "allocate")
        assert not out.ok
        assert "MemoryError" in out.error


def test_script_only_modules_are_stood_in_and_plots_never_block(tmp_path):
    linear = "import ipdb\nimport tyro\nfrom tqdm import tqdm\n" + (
        CORRECT / "linear.py"
    ).read_text().replace(
        "    n_odom = len(odoms)\n",
        "    n_odom = len(odoms)\n    ipdb.set_trace()\n    plt.figure()\n"
        "    plt.show()\n    for _ in tqdm(range(2)):\n        pass\n",
    )
    folder = _folder(tmp_path, linear=linear)
    with Worker(folder, timeout=20) as worker:
        out = worker.call(
            "linear",
            "create_linear_system",
            np.zeros((2, 2)),
            np.array([[0.0, 0.0, 1.0, 2.0]]),
            np.eye(2),
            np.eye(2),
            3,
            1,
        )
        assert out.ok, out.error
        assert out.value[0].shape == (8, 8)
        assert set(worker.supplied) == {"ipdb", "tyro", "tqdm"}
        assert worker.supplied["tyro"] == "linear.py"


def test_a_function_reaching_for_a_script_global_is_reported(tmp_path):
    linear = (
        (CORRECT / "linear.py")
        .read_text()
        .replace(
            "    N = n_poses * 2 + n_landmarks * 2\n",
            "    N = n_poses * 2 + len(gt_landmarks) * 2\n",
        )
    )
    folder = _folder(tmp_path, linear=linear)
    with Worker(folder) as worker:
        (line,) = check_isolation(worker, ["linear"])
    assert line.verdict == "fail"
    text = " ".join(line.diagnosis)
    assert "reaches for 'gt_landmarks'" in text
    assert "only the script's __main__ block does" in text


def test_import_that_exits_is_a_failed_import(tmp_path):
    folder = _folder(tmp_path, utils="import sys\nsys.exit(3)\n")
    with Worker(folder) as worker:
        out = worker.import_module("utils", ["vectorize_state"], fresh=True)
    assert not out.ok
    assert "sys.exit(3)" in out.error


def test_the_students_process_imports_neither_gtsam_nor_the_checker(tmp_path):
    probe = (CORRECT / "utils.py").read_text() + textwrap.dedent(
        """
        import sys

        def loaded():
            return [m for m in ("gtsam", "slam_gtsam", "compare", "native") if m in sys.modules]
        """
    )
    folder = _folder(tmp_path, utils=probe)
    with Worker(folder) as worker:
        out = worker.call("utils", "loaded")
    assert out.ok, out.error
    assert out.value == ()
