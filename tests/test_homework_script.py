"""The pieces of a headless script run: the command line a student's parser is given, the
final state taken from a run, and the line a stopped spinning loop is named at."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from compare.homework.sandbox import where
from compare.homework.sandbox.child import script


def _parser(arguments: list[tuple[tuple[str, ...], dict]]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    for flags, options in arguments:
        parser.add_argument(*flags, **options)
    return parser


METHOD = (("--method",), {"nargs": "+", "default": ["default"], "choices": ["default", "qr"]})
ITERATIONS = (("--iterations",), {"type": int, "default": 10})

CASES = {
    "positional": ([(("data",), {})], ["D.npz"]),
    "positional-method": ([(("data",), {}), METHOD], ["D.npz", "--method", "qr"]),
    "data-option": (
        [(("--data",), {"default": "x.npz"}), METHOD],
        ["--data", "D.npz", "--method", "qr"],
    ),
    "path-option": ([(("-p", "--path"), {}), METHOD], ["--path", "D.npz", "--method", "qr"]),
    "solver-option": (
        [(("npz_file",), {"nargs": "?"}), (("--solver",), {})],
        ["D.npz", "--solver", "qr"],
    ),
    "other-options-left-alone": ([ITERATIONS, METHOD], ["--method", "qr"]),
    "required-choice": (
        [(("--mode",), {"required": True, "choices": ["a", "b"]})],
        ["--mode", "a"],
    ),
}
"""Parsers students write, and the command line each is given (data D.npz, method qr)."""


@pytest.mark.parametrize("name", sorted(CASES))
def test_argv_gives_the_parser_the_data_file_and_the_method(name):
    arguments, expected = CASES[name]
    parser = _parser(arguments)
    argv = script.argv_for(parser, "D.npz", "qr")
    assert argv == expected
    parser.parse_args(argv)  # the parser takes it


def test_several_methods_go_to_a_method_argument_that_takes_several():
    several = script.argv_for(_parser([(("data",), {}), METHOD]), "D.npz", ["default", "qr"])
    assert several == ["D.npz", "--method", "default", "qr"]
    single = (("--method",), {"default": "default"})
    first = script.argv_for(_parser([(("data",), {}), single]), "D.npz", ["qr", "default"])
    assert first == ["D.npz", "--method", "qr"]


def test_final_state_is_the_last_plotted_state_of_the_dataset_shapes():
    run = script.ScriptRun()
    before = (np.zeros((3, 2)), np.zeros((2, 2)))
    after = (np.arange(6.0).reshape(3, 2), np.arange(4.0).reshape(2, 2) + 10)
    run.captures += [("plot(...) at nonlinear.py:9", *before)]
    run.captures += [("plot(...) at nonlinear.py:12", *after)]
    run.captures += [("plot(...) at nonlinear.py:13", np.zeros((5, 2)), np.zeros((1, 2)))]
    x, how = script.final_state(run, {}, n_poses=3, n_landmarks=2)
    np.testing.assert_array_equal(x, [0, 1, 2, 3, 4, 5, 10, 11, 12, 13])
    assert how == "plot(...) at nonlinear.py:12"


def test_final_state_falls_back_to_the_scripts_x_and_says_when_there_is_none():
    run = script.ScriptRun()
    x, how = script.final_state(run, {"x": np.ones((10, 1))}, n_poses=3, n_landmarks=2)
    assert x.shape == (10,)
    assert how == "the script's final x"
    none, why = script.final_state(run, {"x": np.ones((10, 10))}, n_poses=3, n_landmarks=2)
    assert none is None
    assert why == "the script plotted nothing and left x of shape (10, 10)"


def test_a_stopped_loop_is_named_at_its_header(tmp_path):
    (tmp_path / "solvers.py").write_text(
        "def f(A):\n    x = 0\n    while A:\n        x += 1\n        pass\n    return x\n"
    )
    for line in (4, 5):
        at = where.loop_header(tmp_path, f"solvers.py:{line} in f")
        assert at == "solvers.py:3 in f"
        assert where.source_line(tmp_path, at) == "while A:"
    assert where.loop_header(tmp_path, "solvers.py:2 in f") == "solvers.py:2 in f"
    assert where.source_line(tmp_path, "other.py:1 in g") is None


def test_plotted_states_keep_one_state_per_plot_of_the_dataset_shapes():
    run = script.ScriptRun()
    run.captures += [("p", np.full((3, 2), k), np.full((2, 2), k)) for k in range(3)]
    run.captures += [("p", np.zeros((4, 2)), np.zeros((2, 2)))]
    states = script.plotted_states(run, n_poses=3, n_landmarks=2)
    assert [s[0] for s in states] == [0, 1, 2]
