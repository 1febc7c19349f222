"""``slam-xcheck homework --gradescope FILE [--weights FILE]``: Gradescope's results.json."""

from __future__ import annotations

import json

import pytest
from conftest import DATA_DIR
from helpers import assert_one_line_error, run_cli
from homework.variants import CORRECT, VARIANTS, make_variant

from compare.homework.gradescope import (
    WeightsError,
    card_score,
    line_group,
    load_weights,
    results_json,
)

QUICK = ["--data", DATA_DIR / "sim_linear.npz", "--method", "default", "--quiet"]


def _line(function: str, verdict: str = "pass", group: str | None = None) -> dict:
    line = {"function": function, "check": "c", "verdict": verdict, "dataset": "d"}
    line |= {"detail": "figures", "diagnosis": ["why"], "figures": [], "seconds": 0.1}
    return line if group is None else {**line, "group": group}


def test_line_groups_follow_the_function_or_the_cards_own_group():
    assert line_group(_line("linear.create_linear_system")) == "linear"
    assert line_group(_line("solvers.solve_qr")) == "solvers"
    assert line_group(_line("nonlinear.warp2pi")) == "nonlinear"
    assert line_group(_line("linear.py (script)")) == "end_to_end"
    assert line_group(_line("nonlinear.py")) == "isolation"
    assert line_group(_line("utils.vectorize_state / devectorize_state")) == "isolation"
    assert line_group(_line("linear.py", group="linear")) == "linear"


def test_weights_share_a_groups_points_among_its_lines():
    card = {
        "lines": [
            _line("linear.a"),
            _line("linear.b", "fail"),
            _line("solvers.s"),
            _line("nonlinear.n", "skip"),
        ],
        "counts": {"pass": 2, "fail": 1, "skip": 1},
        "notes": ["a note"],
        "seconds": 2.5,
    }
    weights = {"linear": 30.0, "solvers": 20.0, "nonlinear": 10.0}
    assert card_score(card, weights) == (35.0, 60.0)
    assert card_score(card) == (2.0, 4.0)
    doc = results_json(card, weights)
    assert doc["score"] == 35.0
    assert [(t["score"], t["max_score"]) for t in doc["tests"]] == [
        (15.0, 15.0),
        (0.0, 15.0),
        (20.0, 20.0),
        (0.0, 10.0),
    ]
    assert doc["tests"][1]["output"] == "FAIL: figures\nwhy"
    assert doc["tests"][0]["name"] == "linear.a: c [d]"
    assert {t["visibility"] for t in doc["tests"]} == {"visible"}
    assert doc["execution_time"] == 2.5
    assert "a note" in doc["output"]


def test_bad_weights_files_are_one_line_errors(tmp_path):
    bad = tmp_path / "w.toml"
    bad.write_text("lineaar = 3\n")
    with pytest.raises(WeightsError, match="unknown check group 'lineaar'"):
        load_weights(bad)
    bad.write_text("linear = -1\n")
    with pytest.raises(WeightsError, match="points must be >= 0"):
        load_weights(bad)
    bad.write_text("linear = [\n")
    with pytest.raises(WeightsError, match="not valid toml"):
        load_weights(bad)
    good = tmp_path / "w.json"
    good.write_text('{"linear": 30, "solvers": 20}')
    assert load_weights(good) == {"linear": 30.0, "solvers": 20.0}


def test_cli_writes_results_json_for_a_broken_folder(tmp_path, capsys):
    folder = make_variant(VARIANTS["wrong_covariance"], tmp_path / "student")
    weights = tmp_path / "weights.toml"
    weights.write_text("linear = 40\nsolvers = 10\n")
    results = tmp_path / "results" / "results.json"
    code, _, err = run_cli(
        capsys,
        "homework",
        folder,
        *QUICK,
        "--checks",
        "linear",
        "solvers",
        "--gradescope",
        results,
        "--weights",
        weights,
    )
    assert code == 1, err
    doc = json.loads(results.read_text())
    linear = [t for t in doc["tests"] if t["name"].startswith("linear.")]
    solvers = [t for t in doc["tests"] if t["name"].startswith("solvers.")]
    assert sum(t["max_score"] for t in linear) == pytest.approx(40.0)
    assert sum(t["max_score"] for t in solvers) == pytest.approx(10.0)
    failed = [t for t in linear if t["score"] == 0]
    assert failed
    assert any("whitened with Σ_landmark" in t["output"] for t in failed)
    assert doc["score"] == pytest.approx(sum(t["score"] for t in doc["tests"]))
    assert 10.0 <= doc["score"] < 50.0


def test_cli_gradescope_on_an_unusable_folder_scores_0_and_exits_2(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    results = tmp_path / "results.json"
    code, _, err = run_cli(capsys, "homework", empty, *QUICK, "--gradescope", results)
    assert_one_line_error(code, err, "none of linear.py")
    doc = json.loads(results.read_text())
    assert doc["score"] == 0.0
    assert "none of linear.py" in doc["output"]


def test_cli_bad_weights_exit_2(tmp_path, capsys):
    weights = tmp_path / "weights.json"
    weights.write_text('{"linear": "many"}')
    code, _, err = run_cli(
        capsys,
        "homework",
        CORRECT,
        *QUICK,
        "--gradescope",
        tmp_path / "r.json",
        "--weights",
        weights,
    )
    assert_one_line_error(code, err, "linear = 'many' is not a number of points")
