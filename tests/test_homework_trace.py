"""Which student functions an end-to-end call runs (traced in the worker), and attribution."""

from __future__ import annotations

import numpy as np
from conftest import DATA_DIR
from homework.variants import CORRECT

import native
from compare.homework.card import CheckLine
from compare.homework.checks.common import linear_system_args
from compare.homework.checks.end_to_end import _suspects, called
from compare.homework.sandbox.child.trace import CallTrace
from compare.homework.sandbox.runner import Worker


def test_the_worker_traces_the_student_functions_a_call_runs():
    d = native.load(DATA_DIR / "sim_linear.npz")
    with Worker(CORRECT) as worker:
        built = worker.call("linear", "create_linear_system", *linear_system_args(d), trace=True)
        assert built.ok, built.error
        assert built.extra["calls"] == ["linear.create_linear_system"]
        untraced = worker.call("nonlinear", "warp2pi", 7.0)
        assert untraced.extra["calls"] == []
        br = native.load(DATA_DIR / "sim_bearing_range.npz")
        arrays = {
            "odom": np.array(br.odom),
            "observations": np.array(br.observations),
            "sigma_odom": np.array(br.sigma_odom),
            "sigma_landmark": np.array(br.sigma_landmark),
        }
        loop = worker.gauss_newton(arrays, br.n_poses, br.n_landmarks, "default", 2)
        assert loop.ok, loop.error
        calls = loop.extra["calls"]
        for name in (
            "nonlinear.init_states",
            "utils.vectorize_state",
            "nonlinear.create_linear_system",
            "nonlinear.compute_meas_obs_jacobian",
            "nonlinear.warp2pi",
            "solvers.solve",
            "solvers.solve_default",
        ):
            assert name in calls, calls
        assert "solvers.solve_qr" not in calls


def test_trace_restores_the_previous_trace_function(tmp_path):
    tracer = CallTrace(str(tmp_path))
    with tracer:
        np.linalg.norm(np.ones(3))
    assert tracer.names() == []  # nothing from the folder ran


def test_only_called_failing_functions_are_named_as_causes():
    line = CheckLine("nonlinear.py (script)", "Gauss-Newton", "fail", "d", "x differs")
    failing = ["nonlinear.warp2pi", "solvers.solve_qr", "utils.vectorize_state / devectorize"]
    traced = _suspects(line, failing, ["nonlinear.warp2pi", "solvers.solve_default"])
    assert traced.caused_by == ("nonlinear.warp2pi",)
    assert "called by this check and failing above" in traced.diagnosis[-1]
    untraced = _suspects(line, failing, [])
    assert untraced.caused_by == tuple(failing)
    assert called("utils.vectorize_state / devectorize_state", ["utils.devectorize_state"])
    passed = _suspects(CheckLine("f", "c", "pass"), failing, ["nonlinear.warp2pi"])
    assert passed.caused_by == ()
    assert passed.calls == ("nonlinear.warp2pi",)
