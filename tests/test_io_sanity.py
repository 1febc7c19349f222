"""Values that overflow the cost are refused as not sane, in one line naming file:line; a
floating-point warning never reaches the terminal raw."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line_error, run_cli

from compare.cli import summarized_warnings

EDGE = "EDGE_SE2 0 1 {z} 0 0 {info} 0 0 1 0 1\n"


@pytest.mark.parametrize(
    ("lines", "where", "what"),
    [
        (
            "VERTEX_SE2 1 1 0 0\n" + EDGE.format(z="1e300", info=1),
            "3: EDGE_SE2",
            "measurement 1e+300",
        ),
        ("VERTEX_SE2 1 -1e200 0 0\n" + EDGE.format(z=1, info=1), "2: VERTEX_SE2", "value 1e+200"),
        (
            "VERTEX_SE2 1 1 0 0\n" + EDGE.format(z=1, info="1e155"),
            "3: EDGE_SE2",
            "information entry 1e+155",
        ),
    ],
    ids=["measurement", "vertex", "information"],
)
@pytest.mark.parametrize("command", ["solve", "compare"])
def test_values_whose_square_overflows_are_not_sane(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    lines: str,
    where: str,
    what: str,
    command: str,
) -> None:
    path = tmp_path / "overflow.g2o"
    path.write_text("VERTEX_SE2 0 0 0 0\n" + lines)
    code, _, err = run_cli(capsys, command, path)
    assert_one_line_error(code, err, f"{path}:{where} {what} is not sane")


def test_the_largest_sane_value_is_accepted(tmp_path: Path) -> None:
    from native import io
    from native.io.build import MAX_SANE

    assert np.isfinite(MAX_SANE**2)
    path = tmp_path / "big.g2o"
    path.write_text(
        f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 {MAX_SANE!r} 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
    )
    assert io.read(path).poses[1, 0] == MAX_SANE


def test_floating_point_warnings_become_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("default")  # as outside pytest, whose filter makes them errors
        with summarized_warnings():
            big = np.array([1e300])
            np.multiply(big, big)
            np.multiply(big, big)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert "floating-point warning(s) during the run (overflow encountered in multiply)" in lines[0]
    assert ".py" not in lines[0]  # no source path
