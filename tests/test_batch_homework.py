"""``slam-xcheck homework --batch``: a real 2-worker LocalCluster on loopback grading
generated submissions (correct, broken variants, a hanging one, a crashing one, partial,
empty); the gradebook against single-folder verdicts; skip on re-run; resume after a kill.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import DATA_DIR
from helpers import assert_one_line_error, run_cli
from homework.variants import CORRECT, VARIANTS, Variant, make_variant

from compare.batch import BatchError, read_roster
from compare.homework import HomeworkConfig, check_homework
from native.schema.dataset import load

_DOC = '    """Whitened (A, b) of the linear problem; A is (M, N) sparse, b is (M,)."""\n'
HANG = Variant((("linear.py", _DOC, _DOC + "    while True:\n        pass\n"),), ("linear",))
"""``create_linear_system`` never returns."""
CRASH = Variant((("linear.py", _DOC, _DOC + "    import os\n\n    os._exit(7)\n"),), ("linear",))
"""``create_linear_system`` kills its process."""

TIMEOUT = 3.0
"""Seconds per call of the student's code in these tests (the hanging one waits this)."""
DATA = DATA_DIR / "sim_linear.npz"
OPTIONS = ["--data", DATA, "--checks", "linear", "--method", "default"]
OPTIONS += ["--timeout", TIMEOUT, "--quiet"]
CONFIG = HomeworkConfig(methods=("default",), groups=("linear",), timeout=TIMEOUT)
"""The same options as `HomeworkConfig` (the single-folder oracle)."""


def _make_submissions(root: Path) -> Path:
    make_variant(Variant((), ("linear",)), root / "s01_correct")
    make_variant(VARIANTS["wrong_covariance"], root / "s02_wrong_cov")
    make_variant(VARIANTS["sign_flip"], root / "s03_sign_flip")
    make_variant(HANG, root / "s04_hang")
    make_variant(CRASH, root / "s05_crash")
    partial = make_variant(Variant((), ("linear",)), root / "s06_partial")
    (partial / "nonlinear.py").unlink()
    (root / "s07_empty").mkdir()
    (root / "s07_empty" / "notes.txt").write_text("forgot to upload\n")
    return root


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """One batch run on 2 workers: (submissions, output folder, process, seconds)."""
    root = tmp_path_factory.mktemp("batch")
    submissions = _make_submissions(root / "submissions")
    roster = root / "roster.csv"
    roster.write_text("id,name\ns01_correct,Ada Lovelace\ns99_absent,Nobody Here\n")
    weights = root / "weights.toml"
    weights.write_text("linear = 20\n")
    out = root / "grades"
    start = time.perf_counter()
    extra = ["--roster", roster, "--weights", weights]
    proc = _cli("--batch", submissions, "--jobs", 2, "--report", out, *extra, *OPTIONS)
    return submissions, out, proc, time.perf_counter() - start


def _cli(*argv: object, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "compare", "homework", *map(str, argv)]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False)


def _rows(out: Path) -> dict[str, dict]:
    document = json.loads((out / "gradebook.json").read_text())
    assert document["schema"] == "slam-xcheck.gradebook/1"
    return {r["id"]: r for r in document["rows"]}


def _without_times(rows: dict[str, dict]) -> dict[str, dict]:
    timed = ("seconds", "theirs_seconds", "ours_seconds")
    return {k: {f: v for f, v in r.items() if f not in timed} for k, r in rows.items()}


@pytest.mark.slow
def test_batch_rows_are_the_single_folder_verdicts(batch):
    submissions, out, proc, seconds = batch
    assert proc.returncode == 1, proc.stderr
    print(f"batch of 7 on 2 workers: {seconds:.1f} s")
    rows = _rows(out)
    assert sorted(rows) == [*sorted(p.name for p in submissions.iterdir()), "s99_absent"]
    dataset = load(DATA)
    for folder in sorted(submissions.iterdir()):
        row = rows[folder.name]
        if folder.name == "s07_empty":
            assert row["verdict"] == "error"
            assert "none of linear.py" in row["error"]
            continue
        card = check_homework(folder, [dataset], CONFIG).to_json_dict()
        failing = list(
            dict.fromkeys(ln["function"] for ln in card["lines"] if ln["verdict"] == "fail")
        )
        assert (row["passed"], row["failed"], row["skipped"]) == (
            card["counts"]["pass"],
            card["counts"]["fail"],
            card["counts"]["skip"],
        ), folder.name
        assert row["failing_functions"] == failing, folder.name
        committed = json.loads((out / "cards" / folder.name / "card.json").read_text())
        assert [ln["verdict"] for ln in committed["lines"]] == [
            ln["verdict"] for ln in card["lines"]
        ], folder.name
    assert rows["s01_correct"]["verdict"] == "pass"
    assert rows["s01_correct"]["name"] == "Ada Lovelace"
    assert rows["s02_wrong_cov"]["verdict"] == rows["s03_sign_flip"]["verdict"] == "fail"
    assert "timed out after 3 s" in rows["s04_hang"]["first_failure"]
    assert rows["s05_crash"]["verdict"] == "fail"
    assert "exited with status 7" in rows["s05_crash"]["first_failure"]
    assert rows["s06_partial"]["verdict"] == "incomplete"
    assert rows["s06_partial"]["missing_files"] == ["nonlinear.py"]
    assert rows["s99_absent"]["verdict"] == "missing"
    assert rows["s01_correct"]["score"] == rows["s01_correct"]["max_score"] == 20.0
    assert rows["s02_wrong_cov"]["max_score"] == 20.0
    assert 0 < rows["s02_wrong_cov"]["score"] < 20.0


@pytest.mark.slow
def test_gradebook_files_csv_and_worst_first_report(batch):
    _, out, _, _ = batch
    with (out / "gradebook.csv").open(newline="") as f:
        table = list(csv.DictReader(f))
    assert [r["id"] for r in table] == sorted(r["id"] for r in table)
    assert {r["id"]: r["verdict"] for r in table} == {
        k: r["verdict"] for k, r in _rows(out).items()
    }
    report = (out / "report.md").read_text()
    order = [line.split("|")[1].strip() for line in report.splitlines() if line.startswith("| [")]
    assert order[0] == "[s07_empty](cards/s07_empty/report.md)"
    assert order[-1] == "[s01_correct](cards/s01_correct/report.md)"
    for row in _rows(out).values():
        if row["card"]:
            assert (out / row["card"]).is_file(), row["card"]
    # The class overview: per root cause, how many students and who.
    with (out / "root_causes.csv").open(newline="") as f:
        causes = {r["cause"]: r for r in csv.DictReader(f)}
    by_id = {r["id"]: r for r in table}
    for student in ("s02_wrong_cov", "s03_sign_flip"):
        ids = by_id[student]["cause_ids"].split("; ")
        assert ids != [""], student
        for cause in ids:
            assert student in causes[cause]["ids"].split("; ")
            assert int(causes[cause]["students"]) == len(causes[cause]["ids"].split("; "))
    assert by_id["s01_correct"]["cause_ids"] == ""
    assert "## Common mistakes" in report
    overview = json.loads((out / "gradebook.json").read_text())["root_causes"]
    assert [c["cause"] for c in overview] == sorted(causes, key=lambda c: int(c[1:]))


@pytest.mark.slow
def test_second_run_skips_every_submission(batch):
    submissions, out, _, _ = batch
    before = _rows(out)
    roster = submissions.parent / "roster.csv"
    proc = _cli(
        "--batch", submissions, "--jobs", 1, "--report", out, "--roster", roster, *OPTIONS[:-1]
    )
    assert proc.returncode == 1, proc.stderr
    assert "(0 checked, 7 unchanged and skipped" in proc.stdout
    assert "7 submission(s) unchanged" in proc.stderr
    assert _rows(out) == before


@pytest.mark.slow
def test_killed_batch_resumes_to_the_same_gradebook(batch, tmp_path):
    submissions, out, _, _ = batch
    resumed = tmp_path / "resumed"
    command = [sys.executable, "-m", "compare", "homework", "--batch", str(submissions)]
    command += ["--jobs", "1", "--report", str(resumed), *map(str, OPTIONS)]
    proc = subprocess.Popen(
        command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((resumed / "results").glob("*.json"))) >= 2:
                break
            time.sleep(0.1)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    done = sorted(p.stem for p in (resumed / "results").glob("*.json"))
    assert 2 <= len(done) < 7, done
    for name in done:
        record = json.loads((resumed / "results" / f"{name}.json").read_text())
        assert record["id"] == name
        assert (resumed / "cards" / name / "report.md").is_file()
    weights = submissions.parent / "weights.toml"  # rescores the committed rows too
    rerun = _cli(
        "--batch", submissions, "--jobs", 2, "--report", resumed, "--weights", weights, *OPTIONS
    )
    assert rerun.returncode == 1, rerun.stderr
    assert f"{7 - len(done)} checked, {len(done)} unchanged and skipped" in rerun.stdout
    expected = {k: r for k, r in _without_times(_rows(out)).items() if k != "s99_absent"}
    got = _without_times(_rows(resumed))
    assert {k: {f: v for f, v in r.items() if f != "name"} for k, r in got.items()} == {
        k: {f: v for f, v in r.items() if f != "name"} for k, r in expected.items()
    }
    leftovers = [p.name for p in (resumed / "cards").iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_empty_folder_and_course_files_at_top_are_refused(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli(capsys, "homework", "--batch", empty, "--report", tmp_path / "o")
    assert_one_line_error(code, err, "no sub-folders")
    code, _, err = run_cli(capsys, "homework", "--batch", CORRECT, "--report", tmp_path / "o")
    assert_one_line_error(code, err, "holds course files itself")


def test_duplicate_roster_ids_are_refused(tmp_path, capsys):
    submissions = _one_submission(tmp_path)
    roster = tmp_path / "roster.csv"
    roster.write_text("id,name\na1,Ann\nb2,Bo\na1,Another Ann\n")
    code, _, err = run_cli(capsys, "homework", "--batch", submissions, "--roster", roster, *OPTIONS)
    assert_one_line_error(code, err, "duplicate id 'a1' (lines 2 and 4)")


def test_roster_reads_spreadsheet_exports_and_needs_an_id_column(tmp_path):
    roster = tmp_path / "roster.csv"
    roster.write_text("\ufeffID,Name,email\na1, Ann ,a@x\nb2,Bo,b@x\n", encoding="utf-8")
    assert read_roster(roster) == {"a1": "Ann", "b2": "Bo"}
    roster.write_text("student,name\na1,Ann\n")
    with pytest.raises(BatchError, match="no 'id' column"):
        read_roster(roster)


def _one_submission(tmp_path: Path) -> Path:
    submissions = tmp_path / "subs"
    make_variant(Variant((), ("linear",)), submissions / "a1")
    return submissions


def test_unreachable_scheduler_fails_fast_naming_it(tmp_path, capsys):
    submissions = _one_submission(tmp_path)
    start = time.perf_counter()
    code, _, err = run_cli(
        capsys,
        "homework",
        "--batch",
        submissions,
        "--scheduler",
        "tcp://127.0.0.1:9",
        "--report",
        tmp_path / "out",
        *OPTIONS,
    )
    seconds = time.perf_counter() - start
    assert_one_line_error(code, err, "cannot reach a Dask scheduler at tcp://127.0.0.1:9")
    assert seconds < 30, f"took {seconds:.1f} s"


@pytest.mark.slow
def test_unrelated_gradebook_is_refused_unless_forced(tmp_path, capsys):
    submissions = _one_submission(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "gradebook.csv").write_text("student,grade\nx,A\n")
    code, _, err = run_cli(capsys, "homework", "--batch", submissions, "--report", out, *OPTIONS)
    assert_one_line_error(code, err, "holds a gradebook this batch did not write", "--force")
    code, out_text, err = run_cli(
        capsys,
        "homework",
        "--batch",
        submissions,
        "--report",
        out,
        "--force",
        "--jobs",
        1,
        *OPTIONS,
    )
    assert code == 0, err
    assert "1 submission(s): 1 pass" in out_text
    other = tmp_path / "other"
    make_variant(Variant((), ("linear",)), other / "z9")
    code, _, err = run_cli(capsys, "homework", "--batch", other, "--report", out, *OPTIONS)
    assert_one_line_error(code, err, "holds the homework batch of", "not of")
