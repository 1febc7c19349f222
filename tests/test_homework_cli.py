"""``slam-xcheck homework``: exit codes 0/1/2, the JSON card and the Markdown report."""

from __future__ import annotations

import json

import pytest
from conftest import DATA_DIR
from homework.variants import CORRECT, VARIANTS, make_variant

from compare.cli import main

QUICK = ["--checks", "linear", "--method", "default", "--quiet"]


def test_correct_folder_exits_0_and_writes_json_and_report(tmp_path, capsys):
    out = tmp_path / "card.json"
    report = tmp_path / "report"
    code = main(
        [
            "homework",
            str(CORRECT),
            "--data",
            str(DATA_DIR / "sim_linear.npz"),
            "--checks",
            "linear",
            "solvers",
            "end_to_end",
            "--method",
            "default",
            "qr",
            "--json",
            str(out),
            "--report",
            str(report),
            "--quiet",
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "PASS:" in printed
    card = json.loads(out.read_text())
    assert card["passed"] is True
    assert card["datasets"] == ["sim_linear"]
    assert {ln["verdict"] for ln in card["lines"]} == {"pass"}
    text = (report / "report.md").read_text()
    assert "| PASS | `linear.create_linear_system`" in text
    figures = [f for ln in card["lines"] for f in ln["figures"]]
    assert figures
    assert all((report / f).is_file() for f in figures)


def test_broken_folder_exits_1_with_the_diagnosis(tmp_path, capsys):
    folder = make_variant(VARIANTS["wrong_covariance"], tmp_path / "student")
    code = main(["homework", str(folder), "--data", str(DATA_DIR / "sim_linear.npz"), *QUICK])
    printed = capsys.readouterr().out
    assert code == 1
    assert "FAIL" in printed
    # the card wraps to the terminal's width: compare the words, not the line breaks
    assert "whitened with Σ_landmark instead of Σ_odom" in " ".join(printed.split())


def test_unusable_folder_or_data_exits_2(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["homework", str(empty), *QUICK]) == 2
    assert "none of linear.py" in capsys.readouterr().err
    assert main(["homework", str(tmp_path / "missing"), *QUICK]) == 2
    assert "not a folder" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_text("not a zip")
    assert main(["homework", str(CORRECT), "--data", str(bad), *QUICK]) == 2
    assert "bad.npz: not an .npz file" in capsys.readouterr().err


def test_verbose_and_failures_only_choose_the_lines_printed(tmp_path, capsys):
    folder = make_variant(VARIANTS["wrong_covariance"], tmp_path / "student")
    data = ["--data", str(DATA_DIR / "sim_linear.npz")]
    assert main(["homework", str(folder), *data, *QUICK]) == 1
    collapsed = capsys.readouterr().out
    assert collapsed.splitlines()[2] == "root causes:"
    assert "PASS  linear.create_linear_system  3 checks" in collapsed
    assert main(["homework", str(folder), *data, *QUICK, "--verbose"]) == 1
    verbose = capsys.readouterr().out
    assert "prior rows 0–1" in verbose
    assert main(["homework", str(folder), *data, *QUICK, "--failures-only"]) == 1
    only = capsys.readouterr().out
    assert "PASS" not in only
    assert "whitened with Σ_landmark instead of Σ_odom" in " ".join(only.split())
    with pytest.raises(SystemExit) as exc:
        main(["homework", str(folder), *data, *QUICK, "--verbose", "--failures-only"])
    assert exc.value.code == 2
