"""The correct course implementation passes every line: on the project's datasets with every
method, and on the course files."""

from __future__ import annotations

import pytest
from conftest import DATA_DIR
from homework.variants import CORRECT

import native
from compare.homework.check import HomeworkConfig, check_homework

COURSE_METHODS = ("default", "lu_colamd", "qr_colamd")
"""Methods run on the course files (``pinv`` of 2d_linear's 2200 x 2200 AᵀA alone takes
~30 s on this machine; every method runs on the project's datasets)."""


def test_correct_implementation_passes_every_line_on_project_data(tmp_path):
    datasets = [native.load(p) for p in sorted(DATA_DIR.glob("*.npz"))]
    assert {d.model for d in datasets} == {"linear", "bearing_range"}
    card = check_homework(CORRECT, datasets, HomeworkConfig(report_dir=tmp_path))
    print(card.pretty_str())
    assert card.passed, card.pretty_str()
    assert card.counts["skip"] == 0
    clean = card.pretty_str(width=100).splitlines()
    assert len(clean) <= 40, "\n".join(clean)  # a clean card fits on one screen
    assert clean[-1].startswith("environment: python")
    assert "scipy" in card.environment
    assert "sparseqr" in card.environment
    functions = {ln.function for ln in card.lines}
    for name in (
        "linear.create_linear_system",
        "solvers.solve_qr_colamd",
        "nonlinear.compute_meas_obs_jacobian",
        "nonlinear.init_states",
        "nonlinear.py (script)",
        "utils.py",
    ):
        assert name in functions
    # The figures named on the card exist: estimates vs GTSAM and the factors' spy plots.
    figures = [f for ln in card.lines for f in ln.figures]
    assert any("spy" in f or "-U" in f or "-R" in f for f in figures)
    assert any("nonlinear-script" in f for f in figures)
    for f in figures:
        assert (tmp_path / f).is_file(), f
    markdown = card.to_markdown()
    assert "## Figures" in markdown
    assert "sparseqr.rz was answered by the compatibility shim" in markdown


@pytest.mark.course
def test_correct_implementation_passes_every_line_on_course_file(course_file):
    dataset = native.load(course_file)
    card = check_homework(
        CORRECT,
        [dataset],
        HomeworkConfig(methods=COURSE_METHODS, groups=("linear", "nonlinear", "end_to_end")),
    )
    print(card.pretty_str())
    assert card.passed, card.pretty_str()
