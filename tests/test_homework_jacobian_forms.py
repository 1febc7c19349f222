"""The exact form of a wrong Jacobian: the course's own ``compute_meas_obs_jacobian``
(tests/homework/correct/nonlinear.py) mutated into each form a student writes, and the
form named back."""

from __future__ import annotations

import importlib.util
import sys
import textwrap
from collections.abc import Callable

import numpy as np
import pytest
from homework.variants import CORRECT

from compare.homework.checks.nonlinear import PROBE_POSES, probe_states
from compare.homework.diagnosis.jacobian_forms import Geometry, exact_form, jacobian_forms, row_line
from compare.homework.reference import bearing_range


@pytest.fixture(scope="module")
def starter() -> Callable[..., np.ndarray]:
    """The course's ``compute_meas_obs_jacobian`` (its folder's imports on the path)."""
    sys.path.insert(0, str(CORRECT))
    try:
        spec = importlib.util.spec_from_file_location("course_nonlinear", CORRECT / "nonlinear.py")
        assert spec is not None
        assert spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(CORRECT))
    return module.compute_meas_obs_jacobian


@pytest.fixture(scope="module")
def probes_and_course(starter):
    """The checker's probes, GTSAM's Jacobians, their geometry and the course's ``J``."""
    probes = probe_states()
    _, H = bearing_range(probes.robots, probes.landmarks)
    J = np.stack(
        [
            starter(probes.states[k], probes.pose[k], probes.landmark[k], PROBE_POSES)
            for k in range(len(probes.pose))
        ]
    )
    return H, Geometry.of(probes.robots, probes.landmarks), J


def _r(g: Geometry) -> np.ndarray:
    return g.r[:, None]


def _q(g: Geometry) -> np.ndarray:
    return g.q[:, None]


MUTATIONS: dict[str, tuple[int, Callable[[np.ndarray, Geometry], np.ndarray], str]] = {
    "range row times r": (1, lambda J, g: J[:, 1] * _r(g), "scaled by r"),
    "range row times q": (1, lambda J, g: J[:, 1] * _q(g), "scaled by q = r²"),
    "range row over r": (1, lambda J, g: J[:, 1] / _r(g), "scaled by 1/r"),
    "bearing row times q (the 1/q of d atan2 left out)": (
        0,
        lambda J, g: J[:, 0] * _q(g),
        "scaled by q = r²",
    ),
    "bearing row over q": (0, lambda J, g: J[:, 0] / _q(g), "scaled by 1/q"),
    "range row from d(q)": (1, lambda J, g: J[:, 1] * 2 * _r(g), "scaled by 2r (d(q) written"),
    "landmark columns with the pose sign": (
        1,
        lambda J, g: J[:, 1] * [1, 1, -1, -1],
        "the landmark columns carry the pose columns' sign",
    ),
    "one entry's sign": (0, lambda J, g: J[:, 0] * [1, -1, 1, 1], "the sign of ∂/∂ry flipped"),
    "whole row's sign": (0, lambda J, g: -J[:, 0], "the whole row's sign flipped"),
    "rows swapped": (0, lambda J, g: J[:, 1], "the range row in its place (rows swapped)"),
    "pose and landmark columns swapped": (
        1,
        lambda J, g: J[:, 1][:, [2, 3, 0, 1]],
        "the whole row's sign flipped (the same as the pose and landmark columns swapped",
    ),
    "x and y swapped": (0, lambda J, g: J[:, 0][:, [1, 0, 3, 2]], "x and y columns swapped"),
    "x and y swapped, scaled by r": (
        1,
        lambda J, g: J[:, 1][:, [1, 0, 3, 2]] * _r(g),
        "x and y columns swapped (derivative w.r.t. y for x), scaled by r",
    ),
}
"""Mutations of one row of the course's Jacobian: (row, new row from (J, geometry), name)."""


def test_the_course_jacobian_has_no_wrong_row(probes_and_course):
    H, g, J = probes_and_course
    assert jacobian_forms(J, H, g) is None  # within the derived rounding bound everywhere


@pytest.mark.parametrize("name", sorted(MUTATIONS))
def test_each_form_is_named(name, probes_and_course):
    H, g, J = probes_and_course
    row, mutate, expected = MUTATIONS[name]
    wrong = J.copy()
    wrong[:, row] = mutate(J, g)
    form = exact_form(wrong, H, g, row)
    assert form is not None
    assert expected in form, form
    assert exact_form(wrong, H, g, 1 - row) is None  # the other row is right: no form
    sentence = jacobian_forms(wrong, H, g)
    assert sentence is not None
    assert sentence.startswith(f"the {('bearing', 'range')[row]} row: ")
    assert sentence.endswith("[reproduced exactly at every probe]")


def test_a_mistake_outside_the_family_is_not_named(probes_and_course):
    H, g, J = probes_and_course
    wrong = J.copy()
    wrong[:, 1, 0] += 0.01 * np.sin(g.dx)  # no form makes this
    sentence = jacobian_forms(wrong, H, g)
    assert sentence is not None
    assert "no single form reproduces it" in sentence


def test_the_line_of_a_row_is_read_from_the_source(tmp_path):
    assert row_line(CORRECT / "nonlinear.py", "compute_meas_obs_jacobian", 1) == ("nonlinear.py:61")
    assign = tmp_path / "nonlinear.py"
    assign.write_text(
        textwrap.dedent(
            """\
            import numpy as np


            def compute_meas_obs_jacobian(x, i, j, n_poses):
                J = np.zeros((2, 4))
                J[0, :] = 1.0
                J[1] = 2.0
                return J
            """
        )
    )
    assert row_line(assign, "compute_meas_obs_jacobian", 0) == "nonlinear.py:6"
    assert row_line(assign, "compute_meas_obs_jacobian", 1) == "nonlinear.py:7"
    assert row_line(assign, "other", 1) is None
    assign.write_text("def compute_meas_obs_jacobian(:\n")
    assert row_line(assign, "compute_meas_obs_jacobian", 1) is None
