"""Start-up: parsing arguments imports nothing heavy (issue 23, item 1).

Each command runs in a fresh interpreter that prints, after ``slam-xcheck``'s own
``main``, which of the heavy modules it loaded; the names the parsers offer without
importing their owners (`compare.cli.choices`) are checked against those owners.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from compare.cli import choices

REPO = Path(__file__).resolve().parents[1]

HEAVY = (
    "numpy",
    "scipy",
    "scipy.sparse",
    "scipy.sparse.linalg",
    "sksparse",
    "gtsam",
    "slam_gtsam",
    "matplotlib",
    "compare.checks",
    "native.solvers.registry",
)
"""Modules that ``--version`` and ``solve --help`` must not load."""

_PROBE = """
import json, sys
from compare.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "loaded": [m for m in %r if m in sys.modules]}))
"""


def _loaded(*argv: str) -> tuple[int, list[str], str]:
    """Exit code, the `HEAVY` modules ``slam-xcheck argv`` loaded, and its output."""
    return _probe(argv, HEAVY)


@pytest.mark.parametrize(
    "argv", [("--version",), ("--help",), ("solve", "--help")], ids=lambda a: " ".join(a)
)
def test_parsing_loads_nothing_heavy(argv: tuple[str, ...]) -> None:
    code, loaded, out = _loaded(*argv)
    assert code in (0, None), out
    assert loaded == [], f"slam-xcheck {' '.join(argv)} loaded {loaded}"


def test_solve_help_still_lists_every_method_and_gtsam_option() -> None:
    _code, _loaded_modules, out = _loaded("solve", "--help")
    text = " ".join(out.split())
    for name in (*choices.METHODS, *choices.GTSAM_ORDERINGS, *choices.GTSAM_LINEAR_SOLVERS):
        assert name in text, f"{name} missing from solve --help"


def test_a_subcommand_loads_what_it_runs() -> None:
    """The probe can see heavy modules: a real solve loads the registry."""
    data = REPO / "data" / "sim_linear.npz"
    _code, loaded, out = _loaded("solve", str(data), "--method", "lu_colamd")
    assert "native.solvers.registry" in loaded, out


UNUSED_BY_A_POSE_GRAPH_SOLVE = (
    "scipy.linalg",
    "scipy.sparse.linalg",
    "scipy.sparse.csgraph",
    "gtsam",
    "slam_gtsam",
    "matplotlib",
    "compare.checks",
)
"""What ``solve FILE.g2o --method cholmod`` runs without (issue 30, item 1): CHOLMOD needs
numpy, scipy.sparse and scikit-sparse only."""

UNUSED_BY_A_POSE_GRAPH_VERIFY = (
    "scipy.linalg",
    "scipy.sparse.linalg",
    "scipy.sparse.csgraph",
    "matplotlib",
    "compare.checks.matrix",
    "compare.checks.diagnostics",
    "native.io.course_state",
)
"""What ``verify FILE.g2o ESTIMATE`` runs without: GTSAM's reference and the rule's
CHOLMOD decrement, not the course matrix, figures or SciPy's LU/iterative solvers."""


def _probe(argv: tuple[str, ...], modules: tuple[str, ...]) -> tuple[int, list[str], str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE % (modules,), *argv],
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=300,
    )
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    return report["code"], report["loaded"], proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def small_estimate(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """simulation-pose-pose.g2o and native's estimate of it (written by ``solve``)."""
    from public_data import data_path

    problem = data_path("simulation-pose-pose.g2o")
    estimate = tmp_path_factory.mktemp("startup") / "estimate.g2o"
    code, _, out = _probe(("solve", str(problem), "--output", str(estimate)), ())
    assert code == 0, out
    return problem, estimate


def test_pose_graph_solve_loads_only_what_cholmod_runs(small_estimate: tuple[Path, Path]) -> None:
    problem, _ = small_estimate
    modules = (*UNUSED_BY_A_POSE_GRAPH_SOLVE, "sksparse.cholmod", "scipy.sparse")
    code, loaded, out = _probe(("solve", str(problem), "--method", "cholmod"), modules)
    assert code == 0, out
    assert sorted(loaded) == ["scipy.sparse", "sksparse.cholmod"], out


def test_pose_graph_verify_loads_only_what_it_runs(small_estimate: tuple[Path, Path]) -> None:
    problem, estimate = small_estimate
    modules = (*UNUSED_BY_A_POSE_GRAPH_VERIFY, "gtsam", "sksparse.cholmod")
    code, loaded, out = _probe(("verify", str(problem), str(estimate)), modules)
    assert code == 0, out
    assert sorted(loaded) == ["gtsam", "sksparse.cholmod"], out


def test_choices_equal_their_owners() -> None:
    import slam_gtsam
    from compare.checks.matrix import MARGINAL_VARIABLES, PINV_MAX_COLS
    from native.pose_graph.factors import CONVENTIONS
    from native.schema.dataset import MODELS
    from native.schema.pose_graph import FORMATS, GAUGES
    from native.solvers.gauss_newton import GaussNewtonConfig
    from native.solvers.registry import METHODS

    assert choices.METHODS == METHODS
    assert choices.MODELS == MODELS
    assert choices.FORMATS == FORMATS
    assert choices.GAUGES == GAUGES
    assert choices.CONVENTIONS == CONVENTIONS
    assert choices.GTSAM_OPTIMIZERS == slam_gtsam.OPTIMIZERS
    assert choices.GTSAM_ORDERINGS == slam_gtsam.ORDERINGS
    assert choices.GTSAM_LINEAR_SOLVERS == slam_gtsam.LINEAR_SOLVERS
    assert GaussNewtonConfig.max_iterations == choices.GAUSS_NEWTON_MAX_ITERATIONS
    assert choices.PINV_MAX_COLS == PINV_MAX_COLS
    assert choices.MARGINAL_VARIABLES == MARGINAL_VARIABLES


def test_verify_choices_equal_their_owners() -> None:
    from typing import get_args

    from compare.verify.differences import ALIGNS
    from compare.verify.ground_truth import BUILTIN
    from compare.verify.options import Initial
    from native.io.estimates import ESTIMATE_FORMATS

    assert choices.ESTIMATE_FORMATS == ESTIMATE_FORMATS
    assert choices.GROUND_TRUTH_BUILTIN == BUILTIN
    assert choices.ALIGNS == ALIGNS
    assert get_args(Initial) == choices.INITIALS


def test_homework_choices_equal_their_owners() -> None:
    from compare.homework.check import CHECK_GROUPS, GAUSS_NEWTON_ITERATIONS, PINV_MAX_UNKNOWNS
    from compare.homework.checks.solvers import METHODS
    from compare.homework.sandbox.runner import DEFAULT_MEMORY_LIMIT, DEFAULT_TIMEOUT

    assert choices.HOMEWORK_METHODS == METHODS
    assert choices.HOMEWORK_CHECK_GROUPS == CHECK_GROUPS
    assert choices.HOMEWORK_GAUSS_NEWTON_ITERATIONS == GAUSS_NEWTON_ITERATIONS
    assert choices.HOMEWORK_PINV_MAX_UNKNOWNS == PINV_MAX_UNKNOWNS
    assert choices.HOMEWORK_TIMEOUT == DEFAULT_TIMEOUT
    assert choices.HOMEWORK_MEMORY_LIMIT == DEFAULT_MEMORY_LIMIT


@pytest.mark.parametrize("command", ["compare", "homework", "bench", "verify", "certify"])
def test_other_helps_load_no_gtsam_nor_linear_algebra(command: str) -> None:
    code, loaded, out = _loaded(command, "--help")
    assert code in (0, None), out
    heavy = {"scipy.sparse.linalg", "gtsam", "slam_gtsam", "matplotlib", "compare.checks"}
    assert not heavy.intersection(loaded), f"slam-xcheck {command} --help loaded {loaded}"


def test_lazy_packages_keep_their_public_names() -> None:
    import compare
    import compare.bench
    import native

    for package in (native, compare, compare.bench):
        for name in package.__all__:
            assert getattr(package, name) is not None, f"{package.__name__}.{name}"
        assert set(package.__all__) <= set(dir(package))
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        _ = native.nonexistent  # type: ignore[attr-defined]


def test_version_prints_on_stdout(capsys: pytest.CaptureFixture[str]) -> None:
    from compare.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("slam-xcheck "), out
    assert out.strip() != "slam-xcheck"


def test_version_is_the_installed_distributions() -> None:
    """The direct METADATA read gives what importlib.metadata gives."""
    from importlib.metadata import PackageNotFoundError, version

    from compare.cli import _version

    try:
        expected = version("slam-xcheck")
    except PackageNotFoundError:
        pytest.skip("slam-xcheck is not installed")
    assert _version() == expected
