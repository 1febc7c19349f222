"""Each broken course implementation is caught, with the right diagnosis, and an equivalent
but different one is not flagged."""

from __future__ import annotations

import pytest
from conftest import DATA_DIR
from homework.variants import DENSE_STYLE, EQUIVALENT, EQUIVALENTS, VARIANTS, make_variant

import native
from compare.homework.check import HomeworkConfig, check_homework


@pytest.fixture(scope="module")
def datasets() -> list[native.Dataset]:
    """One anisotropic, correlated dataset per model (the course files' isotropic
    covariances would hide a covariance mix-up)."""
    return [
        native.load(DATA_DIR / "sim_linear.npz"),
        native.load(DATA_DIR / "sim_bearing_range.npz"),
    ]


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_broken_variant_is_caught_with_its_diagnosis(name, datasets, tmp_path):
    variant = VARIANTS[name]
    folder = make_variant(variant, tmp_path / name)
    card = check_homework(
        folder, datasets, HomeworkConfig(groups=variant.groups, methods=variant.methods)
    )
    print(card.pretty_str())
    assert not card.passed
    for function, check, words in variant.expect:
        lines = [ln for ln in card.failures() if ln.function == function and check in ln.check]
        assert lines, f"no failed line {function} / {check!r}:\n{card.pretty_str()}"
        assert any(words in d for ln in lines for d in (ln.detail, *ln.diagnosis)), (
            f"{function} / {check!r}: no diagnosis mentions {words!r}:\n{card.pretty_str()}"
        )
    # The card's first root cause names a broken function and its mistake.
    first = card.root_causes()[0]
    said = [words for function, _, words in variant.expect if function == first.function]
    assert any(words in first.what for words in said), (
        f"first root cause {first.function}: {first.what!r} is not one of {variant.expect}"
    )
    # Nothing else is blamed: every failed line is about the function the variant broke,
    # or (the student's own script breaking on it) is marked as its consequence.
    broken = {f for f, _, _ in variant.expect}
    others = [
        ln for ln in card.failures() if ln.function not in broken and not set(ln.caused_by) & broken
    ]
    assert not others, "\n".join(f"{ln.function}: {ln.check}: {ln.detail}" for ln in others)


def test_equivalent_variant_passes_with_remarks(datasets, tmp_path):
    folder = make_variant(EQUIVALENT, tmp_path / "equivalent")
    card = check_homework(
        folder, datasets, HomeworkConfig(groups=EQUIVALENT.groups, methods=("default",))
    )
    print(card.pretty_str())
    assert card.passed, card.pretty_str()
    remarks = " ".join(d for ln in card.lines for d in ln.diagnosis)
    assert "prior b = 0" in remarks
    assert "Σ_odom^(-1/2) (the course errata's weight" in remarks
    assert "bearings outside [-π, π]" in remarks


@pytest.mark.parametrize("name", sorted(EQUIVALENTS))
def test_mathematically_equivalent_variant_passes_and_says_why(name, datasets, tmp_path):
    variant = EQUIVALENTS[name]
    folder = make_variant(variant, tmp_path / name)
    card = check_homework(
        folder, datasets, HomeworkConfig(groups=variant.groups, methods=variant.methods)
    )
    print(card.pretty_str())
    assert card.passed, card.pretty_str()
    for function, check, words in variant.expect:
        lines = [ln for ln in card.lines if ln.function == function and check in ln.check]
        assert lines, f"no line {function} / {check!r}:\n{card.pretty_str()}"
        assert any(words in d for ln in lines for d in ln.diagnosis), (
            f"{function} / {check!r}: no remark mentions {words!r}:\n{card.pretty_str()}"
        )


def test_course_template_style_dense_system_passes(datasets, tmp_path):
    folder = make_variant(DENSE_STYLE, tmp_path / "dense")
    card = check_homework(
        folder, datasets[:1], HomeworkConfig(groups=DENSE_STYLE.groups, methods=("lu",))
    )
    print(card.pretty_str())
    assert card.passed, card.pretty_str()


def test_absent_files_are_skipped_and_said(datasets, tmp_path):
    folder = make_variant(VARIANTS["wrong_covariance"], tmp_path / "partial")
    (folder / "nonlinear.py").unlink()
    card = check_homework(folder, datasets[1:], HomeworkConfig(groups=("nonlinear", "end_to_end")))
    assert card.passed
    assert {(ln.function, ln.verdict) for ln in card.lines} == {
        ("nonlinear.py", "skip"),
        ("nonlinear.py (script)", "skip"),
    }
    assert "not in the folder: nonlinear.py (their checks were skipped)" in card.notes


def test_a_main_only_global_is_reported_once_and_the_math_still_judged(datasets, tmp_path):
    variant = VARIANTS["main_only_global"]
    folder = make_variant(variant, tmp_path / "main_only")
    card = check_homework(folder, datasets[:1], HomeworkConfig(groups=variant.groups))
    print(card.pretty_str(verbose=True))
    own = [ln for ln in card.failures() if not ln.caused_by]
    assert [(ln.function, ln.check) for ln in own] == [
        ("linear.create_linear_system", "runs without the script's globals")
    ]
    judged = [ln for ln in card.lines if "(with `sigma_landmark` supplied)" in ln.check]
    assert {ln.check.split(" (with")[0] for ln in judged} >= {"observation blocks vs GTSAM"}
    assert all(ln.verdict == "pass" for ln in judged), card.pretty_str(verbose=True)
    # The student's own script runs without the global too, and breaks on it: a failure
    # that the function's line explains.
    (script_line,) = [ln for ln in card.lines if ln.function == "linear.py (script)"]
    assert script_line.failed
    assert "NameError" in script_line.detail
    assert script_line.caused_by == ("linear.create_linear_system",)
    (cause,) = card.root_causes()
    assert cause.explains == 3  # its own line, the isolation check's and the script's
