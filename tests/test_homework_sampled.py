"""A mistake in every block of a large system is diagnosed on an even sample of them, and
the card says so."""

from __future__ import annotations

from conftest import course_path
from homework.variants import VARIANTS, make_variant

import native
from compare.homework.check import HomeworkConfig, check_homework
from compare.homework.checks.linear import MAX_DIAGNOSED


def test_a_large_systems_blocks_are_diagnosed_on_a_sample(tmp_path):
    loop = native.load(course_path("2d_linear_loop"))
    assert loop.n_observations > MAX_DIAGNOSED
    folder = make_variant(VARIANTS["wrong_column"], tmp_path / "student")
    card = check_homework(folder, [loop], HomeworkConfig(groups=("linear",)))
    print(card.pretty_str())
    (cause,) = card.root_causes()
    assert cause.what.startswith("wrong column: landmark index off by one")
    (line,) = [ln for ln in card.failures() if ln.dataset == loop.name]
    sample = f"{MAX_DIAGNOSED} of the {loop.n_observations} failing observation blocks"
    assert sample in line.diagnosis[0]
    assert f"{MAX_DIAGNOSED} of {MAX_DIAGNOSED} sampled observation block(s)" in line.diagnosis[0]
