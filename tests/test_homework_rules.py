"""Each rule of docs/homework-rules.md, on a variant generated from the correct implementation:
the card's verdict and the cause (or remark) it names."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import DATA_DIR
from homework.variants import CORRECT, RULE_VARIANTS, make_variant

import native
from compare.homework.check import HomeworkConfig, check_homework


@pytest.fixture(scope="module")
def datasets() -> list[native.Dataset]:
    """One anisotropic, correlated dataset per model."""
    return [
        native.load(DATA_DIR / "sim_linear.npz"),
        native.load(DATA_DIR / "sim_bearing_range.npz"),
    ]


def _config(name: str) -> HomeworkConfig:
    rule = RULE_VARIANTS[name]
    config = HomeworkConfig(groups=rule.variant.groups, methods=rule.variant.methods)
    if rule.memory_limit is not None:
        config = dataclasses.replace(config, memory_limit=int(rule.memory_limit * 2**30))
    if rule.timeout is not None:
        config = dataclasses.replace(config, timeout=rule.timeout)
    return config


@pytest.mark.parametrize("name", sorted(RULE_VARIANTS))
def test_rule_variant_has_its_verdict_and_named_cause(name, datasets, tmp_path):
    rule = RULE_VARIANTS[name]
    folder = make_variant(rule.variant, tmp_path / name)
    card = check_homework(folder, datasets, _config(name))
    print(card.pretty_str(verbose=True))
    assert card.passed is rule.passes, card.pretty_str(verbose=True)
    for function, check, words in rule.said:
        lines = [ln for ln in card.lines if ln.function == function and check in ln.check]
        assert lines, f"no line {function} / {check!r}:\n{card.pretty_str(verbose=True)}"
        if not rule.passes:
            lines = [ln for ln in lines if ln.failed]
            assert lines, f"{function} / {check!r} did not fail:\n{card.pretty_str(verbose=True)}"
        assert any(words in t for ln in lines for t in (ln.detail, *ln.diagnosis)), (
            f"{function} / {check!r}: nothing says {words!r}:\n{card.pretty_str(verbose=True)}"
        )
    if not rule.passes:  # the named cause is what the card leads with
        function, _, words = rule.said[0]
        first = card.root_causes()[0]
        assert first.function == function or function in first.what, first


def test_correct_implementation_passes_with_its_own_loop_and_the_starters(datasets, tmp_path):
    """The correct files' nonlinear.py runs the starter's loop (x = x + dx); with a
    flattening loop of their own they pass as well (R1)."""
    own = RULE_VARIANTS["column_solve_flattening_loop"].variant
    flattening = dataclasses.replace(own, edits=own.edits[1:])  # only the loop changed
    for folder in (CORRECT, make_variant(flattening, tmp_path / "flattening")):
        card = check_homework(
            folder, datasets[1:], HomeworkConfig(groups=("end_to_end",), methods=("qr",))
        )
        assert card.passed, card.pretty_str(verbose=True)
        (line,) = [ln for ln in card.lines if ln.function == "nonlinear.py (script)"]
        assert line.check.startswith("python nonlinear.py sim_bearing_range.npz --method qr")
