"""``slam-xcheck compare`` and the no-argument main job: exit codes, table, JSON, report."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import COURSE_FILES, DATA_DIR, REPO, course_path
from helpers import assert_one_line_error, random_linear_dataset, run_cli

import slam_gtsam
from compare.checks.summary import SUMMARY_COLUMNS
from compare.cli import main
from compare.faults import FAULT_NAMES
from native.schema.dataset import save

QUICK = ("--methods", "lu_colamd", "qr_colamd", "--marginals", "10")
"""Two solver families and a few marginals: the CLI's paths, not the numerics (those are
the agreement and fault tests)."""

ROW = re.compile(
    r"^\s+((?:native|gtsam):\S+)" + r"\s+(\S+)" * 6 + r"\s+(ok.*|FAIL.*)$", re.MULTILINE
)
"""A row of the printed agreement table: label, decrement, separation, pose shape, landmark
shape, offset, relative cost (`compare.checks.summary.SUMMARY_COLUMNS`)."""


@pytest.fixture
def small_file(tmp_path: Path) -> Path:
    dataset = random_linear_dataset(
        np.random.default_rng(3), n_poses=12, n_landmarks=6, n_observations=40
    )
    return save(dataset, tmp_path / "small_linear.npz")


def test_compare_agrees_exit_0_and_json_holds_the_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = DATA_DIR / "sim_linear_loop.npz"
    json_path = tmp_path / "out" / "compare.json"
    code, out, err = run_cli(capsys, "compare", data, *QUICK, "--json", json_path)
    assert code == 0, out + err
    assert "AGREE" in out
    assert "everything agrees" in out
    assert "sim_linear_loop: agree" in err  # progress on stderr
    document = json.loads(json_path.read_text())
    assert document["passed"] is True
    (entry,) = document["datasets"]
    assert entry["name"] == "sim_linear_loop"
    printed = {m[0]: m[1:7] for m in ROW.findall(out)}
    versus = entry["matrix"]["versus_reference"]
    assert set(printed) == {a["a"] for a in versus}
    for agreement in versus:
        by_name = {c["name"]: c["value"] for c in agreement["criteria"]}
        values = [f"{by_name[name]:.2e}" for name, _ in SUMMARY_COLUMNS]
        assert list(printed[agreement["a"]]) == values, agreement["a"]
    labels = [r["backend"] + ":" + r["method"] for r in entry["matrix"]["results"]]
    assert labels[:2] == ["native:lu_colamd", "native:qr_colamd"]
    assert labels[2].startswith("gtsam:direct/")


def test_compare_injected_fault_exits_1_with_the_diagnosis(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = DATA_DIR / "sim_linear.npz"
    json_path = tmp_path / "fault.json"
    code, out, _ = run_cli(
        capsys, "compare", data, *QUICK, "--inject", "odometry_reversed", "--json", json_path
    )
    assert code == 1, out
    assert "DISAGREE" in out
    assert "native:lu_colamd[odometry_reversed]" in out
    assert "odometry factors differ (first: odometry 0, poses 0→1)" in out
    assert "the prior and landmark factors agree" in out
    document = json.loads(json_path.read_text())
    assert document["passed"] is False
    assert document["fault"]["name"] == "odometry_reversed"
    (entry,) = document["datasets"]
    assert entry["fault_status"] == "detected"
    assert entry["diagnosis"]["differing_kinds"] == ["odometry"]


def test_compare_fault_not_applicable_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    """A fault the dataset's model cannot have is refused before any work, in one line, exit 2
    (it used to run the unmodified code and print "everything agrees")."""
    code, out, err = run_cli(
        capsys, "compare", DATA_DIR / "sim_linear.npz", *QUICK, "--inject", "bearing_unwrapped"
    )
    assert code == 2, out + err
    (line,) = err.strip().splitlines()
    assert "bearing_unwrapped does not apply to sim_linear" in line
    assert "agrees" not in out


def test_compare_list_faults(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_cli(capsys, "compare", "--list-faults")
    assert code == 0
    for name in FAULT_NAMES:
        assert re.search(rf"^{name}\s", out, re.MULTILINE), name


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["compare", "missing.npz"], ["missing.npz", "no such file"]),
        (["compare"], ["no DATA given"]),
        (["compare", "{data}", "--inject", "sign"], ["unknown fault 'sign'", "jacobian_sign"]),
        (["compare", "{data}", "--methods", "svd"], ["unknown method 'svd'"]),
        (["compare", "{data}", "--tol", "shape=1e-3"], ["unknown tolerance shape"]),
        (["compare", "{data}", "--tol", "shape_abs=big"], ["'big' is not a number"]),
        (["compare", "{data}", "--tol", "shape_abs"], ["expected NAME=VALUE"]),
        (["compare", "{data}", "--gtsam-configs", "gn/amd"], ["ordering must be one of"]),
        (["compare", "{data}", "--gtsam-configs", "a/b/c/d"], ["OPTIMIZER/ORDERING"]),
        (["compare", "{data}", "--marginals", "-1"], ["--marginals must be >= 0"]),
        (["compare", "--tol", "shape_abs=1", "{data}"], ["put the DATA files before --tol"]),
        (["compare", "{data}", "--reference", "gtsam:nope"], ["unknown reference"]),
    ],
)
def test_compare_bad_input_exits_2_with_one_line(
    argv: list[str], fragments: list[str], small_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [a.replace("{data}", str(small_file)) for a in argv]
    code = main(argv)
    err = capsys.readouterr().err
    err = "\n".join(
        line for line in err.splitlines() if not line.startswith("slam-xcheck compare:")
    )
    assert_one_line_error(code, err, *fragments)


def test_compare_refuses_tolerance_overrides_in_one_line(
    small_file: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Every tolerance is derived: an old ``--tol`` or pyproject key is refused, exit 2, before
    any work, never silently ignored."""
    code, _, err = run_cli(capsys, "compare", small_file, *QUICK, "--tol", "shape_abs=1e-6")
    assert code == 2, err
    (line,) = err.strip().splitlines()
    assert "--tol: unknown tolerance shape_abs: every tolerance is derived" in line
    project = tmp_path / "project"
    project.mkdir()
    (project / "pyproject.toml").write_text("[tool.slam-xcheck.tolerances]\ncost_rel = 0.5\n")
    monkeypatch.chdir(project)
    code, _, err = run_cli(capsys, "compare", small_file, *QUICK)
    assert code == 2, err
    assert "unknown tolerance cost_rel" in err


def test_compare_gtsam_configurations(small_file: Path, capsys: pytest.CaptureFixture[str]) -> None:
    json_path = small_file.with_suffix(".json")
    code, out, _ = run_cli(
        capsys,
        "compare",
        small_file,
        "--methods",
        "cholmod",
        "--marginals",
        "0",
        "--gtsam-configs",
        "direct/natural/sequential_qr",
        "lm",
        "--json",
        json_path,
    )
    assert code == 0, out
    results = json.loads(json_path.read_text())["datasets"][0]["matrix"]["results"]
    assert [r["method"] for r in results if r["backend"] == "gtsam"] == [
        "direct/natural/sequential_qr",
        "lm/colamd/multifrontal_cholesky",
    ]
    code, out, _ = run_cli(
        capsys,
        "compare",
        small_file,
        "--methods",
        "cholmod",
        "--marginals",
        "0",
        "--all-gtsam",
        "--json",
        json_path,
    )
    assert code == 0, out
    results = json.loads(json_path.read_text())["datasets"][0]["matrix"]["results"]
    n_gtsam = sum(r["backend"] == "gtsam" for r in results)
    assert n_gtsam == len(slam_gtsam.configurations("linear"))


def test_compare_report_directory(
    small_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = tmp_path / "report"
    code, out, _ = run_cli(
        capsys,
        "compare",
        small_file,
        DATA_DIR / "sim_bearing_range.npz",
        *QUICK,
        "--report",
        report,
    )
    assert code == 0, out
    text = (report / "report.md").read_text()
    for heading in (
        "## Datasets and χ² consistency",
        "## small_linear",
        "## sim_bearing_range",
        "### Agreement matrix",
        "### Timing",
        "## Why QR on A is better conditioned than LU or Cholesky on AᵀA",
    ):
        assert heading in text, heading
    assert "| method | average seconds |" in text
    for png in re.findall(r"\]\(([^)]+\.png)\)", text):
        assert (report / png).read_bytes().startswith(b"\x89PNG"), png
    assert "sim_bearing_range_cost.png" in text  # cost per iteration: bearing-range only
    assert "small_linear_cost.png" not in text


def test_compare_exit_code_in_a_real_process(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "compare",
            "compare",
            str(DATA_DIR / "sim_linear.npz"),
            *QUICK,
            "--inject",
            "missing_prior",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "prior factors differ" in proc.stdout


def test_main_job_without_arguments(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = run_cli(capsys)
    assert code == 0, out + err
    assert "running: slam-xcheck compare" in err
    for name in ("sim_linear", "sim_linear_loop", "sim_bearing_range"):
        assert f"{name} (" in out
    assert "3 dataset(s): everything agrees" in out
    report = tmp_path / "out" / "report" / "report.md"
    assert report.is_file()
    assert f"wrote {Path('out') / 'report' / 'report.md'}" in out
    assert (report.parent / "chi2.png").is_file()
    assert (REPO / "data").resolve() == DATA_DIR.resolve()


def test_compare_course_files_agree(capsys: pytest.CaptureFixture[str]) -> None:
    paths = [course_path(name) for name in COURSE_FILES]
    code, out, _ = run_cli(capsys, "compare", *paths)
    assert code == 0, out
    assert "3 dataset(s): everything agrees" in out
    assert "pinv left out: N = 2200 > 1000 columns" in out


def test_compare_leaves_spqr_out_on_the_reference_blas_with_a_note(
    small_file: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import compare.checks.matrix as matrix

    if not {"qr", "qr_colamd"} <= set(matrix.available_methods()):
        pytest.skip("sparseqr is not installed")
    reference = "/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0"
    monkeypatch.setattr(matrix, "_mapped_blas", lambda: [reference])
    code, out, err = run_cli(capsys, "compare", small_file, "--marginals", "3")
    assert code == 0, out + err
    labels = {m[0] for m in ROW.findall(out)}
    assert "native:lu_colamd" in labels
    assert not labels & {"native:qr", "native:qr_colamd"}, labels
    assert f"qr left out: SPQR calls the reference BLAS here ({reference})" in out
    assert "--methods ... qr_colamd runs it" in out
    code, out, _ = run_cli(capsys, "compare", small_file, "--methods", "qr", "--marginals", "3")
    assert code == 0, out
    assert "native:qr " in out  # asked for by name: it runs
    assert "left out" not in out
