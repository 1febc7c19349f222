"""The one writer of the CLI's files (`compare.cli.output`): schema tags, strict JSON,
atomic replacement, one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import DATA_DIR
from helpers import run_cli

from compare.cli import output
from compare.errors import UsageError


def test_every_document_kind_is_tagged_first_and_strict(tmp_path: Path) -> None:
    for kind, schema in output.SCHEMAS.items():
        path = tmp_path / f"{kind}.json"
        output.write_json(path, kind, {"value": float("nan"), "nested": [float("inf"), 1.5]})
        text = path.read_text()
        document = json.loads(text)
        assert next(iter(document)) == "schema"
        assert document == {"schema": schema, "value": None, "nested": [None, 1.5]}
        assert "NaN" not in text
        assert "Infinity" not in text
    with pytest.raises(ValueError, match="tagged"):
        output.with_schema("solve", {"schema": "slam-xcheck.bench/1"})


def test_a_failed_write_leaves_the_previous_file_whole(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "out.json"
    output.write_json(path, "solve", {"run": 1})

    def explode(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt  # an interrupt between writing and renaming

    monkeypatch.setattr(output.os, "replace", explode)
    with pytest.raises(KeyboardInterrupt):
        output.write_json(path, "solve", {"run": 2})
    assert json.loads(path.read_text())["run"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]  # no temporary left


def test_a_folder_where_a_file_is_expected_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="it is a folder"):
        output.write_text_atomic(tmp_path, "x")


def test_cli_documents_carry_their_schema(tmp_path: Path, capsys) -> None:
    data = DATA_DIR / "sim_linear.npz"
    solve = tmp_path / "solve.json"
    assert run_cli(capsys, "solve", data, "--method", "cholmod", "--json", solve)[0] == 0
    assert json.loads(solve.read_text())["schema"] == "slam-xcheck.solve/1"
    compare = tmp_path / "compare.json"
    argv = ["compare", data, "--methods", "cholmod", "--marginals", "0", "--json", compare]
    assert run_cli(capsys, *argv)[0] == 0
    document = json.loads(compare.read_text())
    assert document["schema"] == "slam-xcheck.compare/1"
    results = document["datasets"][0]["matrix"]["results"]
    assert {r["run"]["label"] for r in results} >= {"native:cholmod"}


QUICK = ("--methods", "cholmod", "--marginals", "0")


def test_report_over_an_existing_file_is_refused_before_any_work(tmp_path: Path, capsys) -> None:
    target = tmp_path / "report"
    target.write_text("not a folder")
    code, _, err = run_cli(capsys, "compare", DATA_DIR / "sim_linear.npz", "--report", target)
    assert code == 2, err
    assert err.strip().splitlines() == [
        f"slam-xcheck: error: --report {target}: it is a file, not a folder"
    ]
    assert target.read_text() == "not a folder"


def test_a_second_writer_of_the_same_report_is_refused(tmp_path: Path, capsys) -> None:
    target = tmp_path / "report"
    with output.report_folder(target):  # a run in progress holds the lock
        code, _, err = run_cli(capsys, "compare", DATA_DIR / "sim_linear.npz", "--report", target)
    assert code == 2, err
    assert "another slam-xcheck is writing this folder" in err
    assert len(err.strip().splitlines()) == 1


def test_report_is_replaced_whole_or_not_at_all(tmp_path: Path, capsys, monkeypatch) -> None:
    target = tmp_path / "report"
    data = DATA_DIR / "sim_linear.npz"
    assert run_cli(capsys, "compare", data, *QUICK, "--report", target)[0] == 0
    before = {p.name: p.read_bytes() for p in target.iterdir()}
    (target / "stale.txt").write_text("from an older run")

    import compare.report

    def interrupted(comparisons, directory, **kwargs):  # half a report, then Ctrl-C
        (Path(directory) / "report.md").write_text("half")
        raise KeyboardInterrupt

    monkeypatch.setattr(compare.report, "write_report", interrupted)
    code, _, err = run_cli(capsys, "compare", data, *QUICK, "--report", target)
    assert code == 130, err
    assert err.strip().splitlines()[-1] == "slam-xcheck: interrupted"
    assert {p.name: p.read_bytes() for p in target.iterdir() if p.name != "stale.txt"} == before
    monkeypatch.undo()
    assert run_cli(capsys, "compare", data, *QUICK, "--report", target)[0] == 0
    assert not (target / "stale.txt").exists()  # the new report replaced the old one whole
    assert (target / "report.md").read_text().startswith("# slam-xcheck report")
    leftovers = [p.name for p in tmp_path.iterdir() if p.name not in ("report", ".report.lock")]
    assert not leftovers, leftovers
