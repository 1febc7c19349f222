"""Does each function depend only on its arguments?

A course file is a script: under ``if __name__ == '__main__'`` it defines ``n_poses``,
``sigma_odom``, ``observations``, ... and a function that reads those instead of its
arguments works when the script runs and fails (or silently uses the wrong numbers) when
the function is called on its own. Two checks per function, one card line per module:

* static — the names the function's code loads as globals (`introspect.global_references`):
  a name defined nowhere (a ``NameError`` once reached: typically a script variable) or a
  module-level value named like a script variable fails; other module-level values are
  listed as remarks;
* dynamic — from a fresh import, call it on a small input B (sizes no course file has),
  then on a different input A, then on B again: the two answers for B must be identical
  (no state kept between calls), and the calls must not raise.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.sparse as sp

from native.schema.dataset import Dataset, from_arrays

from ..card import CheckLine
from ..diagnosis.removed_api import remarks as removed_api_remarks
from ..sandbox.child.protocol import Opaque, SuperLUParts
from ..sandbox.runner import Worker
from .common import fmt, linear_system_args
from .solvers import METHODS, small_systems

API: dict[str, tuple[str, ...]] = {
    "linear": ("create_linear_system",),
    "solvers": ("solve", *(f"solve_{m}" for m in METHODS)),
    "nonlinear": (
        "warp2pi",
        "init_states",
        "odometry_estimation",
        "bearing_range_estimation",
        "compute_meas_obs_jacobian",
        "create_linear_system",
    ),
    "utils": ("vectorize_state", "devectorize_state"),
}
"""The course API, by module."""

COURSE_HELPERS: dict[str, tuple[str, ...]] = {"utils": ("plot_traj_and_landmarks",)}
"""Functions the course's files define besides `API` (not checked, not remarked on)."""


def extra_functions(module: str, defined: Sequence[str]) -> list[str]:
    """A remark naming the functions ``module``.py defines beyond the course's (R4 of
    docs/homework-rules.md: listed, never checked, never failed); empty when none."""
    known = set(API[module]) | set(COURSE_HELPERS.get(module, ()))
    extra = [name for name in defined if name not in known]
    if not extra:
        return []
    return [f"also defines {', '.join(extra)}: not part of the course API, not checked"]


SAME_ATOL = 1e-12
"""Two calls with the same input must agree to rounding (they should agree exactly)."""


def tiny_dataset(model: str, n_poses: int, n_landmarks: int, seed: int) -> Dataset:
    """A small dataset in which every pose observes every landmark (sizes of our choosing,
    unlike any course file); anisotropic, correlated covariances."""
    rng = np.random.default_rng(seed)
    traj = np.cumsum(rng.normal(0.3, 0.2, (n_poses, 2)), axis=0)
    traj -= traj[0]
    lms = rng.uniform(-3.0, 3.0, (n_landmarks, 2)) + traj.mean(axis=0)
    ii, jj = np.meshgrid(np.arange(n_poses), np.arange(n_landmarks), indexing="ij")
    ii, jj = ii.reshape(-1), jj.reshape(-1)
    d = lms[jj] - traj[ii]
    if model == "linear":
        z = d
    else:
        z = np.column_stack([np.arctan2(d[:, 1], d[:, 0]), np.hypot(d[:, 0], d[:, 1])])
    z = z + rng.normal(0, 0.01, z.shape)
    arrays = {
        "gt_traj": traj,
        "gt_landmarks": lms,
        "odom": np.diff(traj, axis=0) + rng.normal(0, 0.01, (n_poses - 1, 2)),
        "observations": np.column_stack([ii, jj, z]),
        "sigma_odom": np.array([[3e-4, 1e-4], [1e-4, 2e-4]]),
        "sigma_landmark": np.array([[4e-3, -1e-3], [-1e-3, 9e-3]]),
    }
    return from_arrays(arrays, model, name=f"tiny_{model}_{n_poses}x{n_landmarks}")


def probe_inputs() -> dict[tuple[str, str], tuple[tuple, tuple]]:
    """(module, function) -> (input A, input B), argument tuples."""
    la, lb = tiny_dataset("linear", 4, 3, 1), tiny_dataset("linear", 6, 2, 2)
    na, nb = tiny_dataset("bearing_range", 4, 3, 3), tiny_dataset("bearing_range", 6, 2, 4)
    xa, xb = na.gt_state + 0.01, nb.gt_state - 0.02
    s1, s2 = small_systems()[0], small_systems()[-1]
    out: dict[tuple[str, str], tuple[tuple, tuple]] = {
        ("linear", "create_linear_system"): (linear_system_args(la), linear_system_args(lb)),
        ("nonlinear", "create_linear_system"): (
            (xa, *linear_system_args(na)),
            (xb, *linear_system_args(nb)),
        ),
        ("nonlinear", "init_states"): (
            (np.array(na.odom), np.array(na.observations), na.n_poses, na.n_landmarks),
            (np.array(nb.odom), np.array(nb.observations), nb.n_poses, nb.n_landmarks),
        ),
        ("nonlinear", "warp2pi"): ((7.5,), (-4.0,)),
        ("nonlinear", "odometry_estimation"): ((xa, 1), (xb, 3)),
        ("nonlinear", "bearing_range_estimation"): ((xa, 1, 2, na.n_poses), (xb, 3, 1, nb.n_poses)),
        ("nonlinear", "compute_meas_obs_jacobian"): (
            (xa, 1, 2, na.n_poses),
            (xb, 3, 1, nb.n_poses),
        ),
        ("utils", "vectorize_state"): (
            (na.gt_traj, na.gt_landmarks),
            (nb.gt_traj, nb.gt_landmarks),
        ),
        ("utils", "devectorize_state"): ((xa, na.n_poses), (xb, nb.n_poses)),
        ("solvers", "solve"): ((s1.A, s1.b, "default"), (s2.A, s2.b, "default")),
    }
    for m in METHODS:
        out[("solvers", f"solve_{m}")] = ((s1.A, s1.b), (s2.A, s2.b))
    return out


def _numbers(value: Any) -> list[np.ndarray] | None:
    """A returned value as a list of float arrays, or None if it has no numbers to compare."""
    if value is None:
        return []
    if isinstance(value, tuple):
        parts = [_numbers(v) for v in value]
        return None if any(p is None for p in parts) else [a for p in parts for a in p]
    if isinstance(value, SuperLUParts):
        return _numbers((value.L, value.U, value.perm_r, value.perm_c))
    if isinstance(value, Opaque):
        return None
    if sp.issparse(value):
        return [np.asarray(sp.csr_array(value).toarray(), dtype=float)]
    try:
        return [np.asarray(value, dtype=float)]
    except (TypeError, ValueError):
        return None


def _same(a: Any, b: Any) -> bool:
    na, nb = _numbers(a), _numbers(b)
    if na is None or nb is None:
        return True  # nothing comparable
    if len(na) != len(nb):
        return False
    return all(
        x.shape == y.shape and np.allclose(x, y, rtol=0, atol=SAME_ATOL, equal_nan=True)
        for x, y in zip(na, nb, strict=True)
    )


def check_isolation(worker: Worker, modules: Sequence[str]) -> list[CheckLine]:
    """One line per module present: every course function is defined and depends only on
    its arguments."""
    inputs = probe_inputs()
    lines = []
    for module in modules:
        names = API[module]
        info = worker.import_module(module, names, fresh=True)
        check = "each function depends only on its arguments"
        if not info.ok:
            lines.append(
                CheckLine(
                    f"{module}.py",
                    "imports on its own",
                    "fail",
                    "",
                    f"{info.error}" + (f" at {info.where}" if info.where else ""),
                    removed_api_remarks(info.error),
                    category="crash",
                )
            )
            continue
        functions = info.extra.get("functions", {})
        problems: list[str] = []
        remarks: list[str] = extra_functions(module, info.extra.get("defined", ()))
        missing = [n for n in names if not functions.get(n)]
        if missing:
            problems.append(f"not defined: {', '.join(missing)}")
        checked = 0
        for name in names:
            meta = functions.get(name)
            if not meta:
                continue
            checked += 1
            refs = meta.get("globals", {})
            for u in refs.get("unbound", []):
                problems.append(
                    f"{name} reaches for '{u['name']}', which the module does not define"
                    + (" (only the script's __main__ block does)" if u["script_name"] else "")
                    + ": NameError when called on its own"
                )
            for g in refs.get("data", []):
                text = f"{name} reads the module-level '{g['name']}' ({g['summary']})"
                if g["script_name"]:
                    problems.append(text + " instead of an argument")
                else:
                    remarks.append(text)
            dynamic, notes = _dynamic(worker, module, name, inputs.get((module, name)))
            if refs.get("unbound"):  # the NameError is already explained
                dynamic = [p for p in dynamic if "NameError" not in p]
            problems.extend(dynamic)
            remarks.extend(notes)
        if problems:
            lines.append(
                CheckLine(
                    f"{module}.py",
                    check,
                    "fail",
                    "",
                    f"{len(problems)} problem(s) in {checked} function(s)",
                    tuple(problems + remarks),
                    category="isolation",
                )
            )
        else:
            lines.append(
                CheckLine(
                    f"{module}.py",
                    check,
                    "pass",
                    "",
                    f"{checked} function(s): fresh import, other inputs, repeated calls agree",
                    tuple(remarks),
                )
            )
    return lines


def _dynamic(
    worker: Worker, module: str, name: str, pair: tuple | None
) -> tuple[list[str], list[str]]:
    """(problems, remarks) of calling ``name`` on B, A, then B again from a fresh import."""
    if pair is None:
        return [], []
    a, b = pair
    first = worker.call(module, name, *b, fresh=True)
    if not first.ok:
        if first.error and "NameError" in first.error:
            return [f"{name} raises {first.error} when called on its own (fresh import)"], []
        where = f" at {first.where}" if first.where else ""
        return [
            f"{name} raises on an input of other sizes than the course's: {first.error}{where}"
        ], []
    worker.call(module, name, *a)
    again = worker.call(module, name, *b)
    if not again.ok:
        return [
            f"{name} raises after another call: {again.error}: it keeps state between calls"
        ], []
    if not _same(first.value, again.value):
        return [
            f"{name} returns a different answer for the same input after being called "
            "with another one: it keeps state between calls (a cache or a global)"
        ], []
    if first.mutated:
        which = ", ".join(str(i + 1) for i in first.mutated)
        return [], [f"{name} changes its argument(s) {which} in place (the caller's arrays)"]
    return [], []


def check_utils(worker: Worker) -> CheckLine:
    """``vectorize_state`` / ``devectorize_state``: the layout [poses, landmarks], and the
    round trip."""
    d = tiny_dataset("linear", 5, 3, 9)
    x_ref = d.gt_state
    v = worker.call(
        "utils", "vectorize_state", np.array(d.gt_traj), np.array(d.gt_landmarks), fresh=True
    )
    function = "utils.vectorize_state / devectorize_state"
    check = "layout (poses, then landmarks) and round trip"
    if not v.ok:
        return CheckLine(function, check, "fail", "", f"vectorize_state: {v.error}")
    x = np.asarray(v.value, dtype=float).reshape(-1)
    if x.shape != x_ref.shape or not np.allclose(x, x_ref, rtol=0, atol=0):
        return CheckLine(
            function,
            check,
            "fail",
            "",
            f"vectorize_state gives {x[:4].round(4).tolist()}…, expected "
            f"{x_ref[:4].round(4).tolist()}… (poses first, x then y)",
        )
    back = worker.call("utils", "devectorize_state", x_ref, d.n_poses)
    if not back.ok or not isinstance(back.value, tuple) or len(back.value) != 2:
        return CheckLine(
            function, check, "fail", "", f"devectorize_state: {back.error or back.types}"
        )
    traj, lms = (np.asarray(p, dtype=float) for p in back.value)
    err = max(
        float(np.abs(traj.reshape(d.gt_traj.shape) - d.gt_traj).max()),
        float(np.abs(lms.reshape(d.gt_landmarks.shape) - d.gt_landmarks).max()),
    )
    if err > 0:
        return CheckLine(function, check, "fail", "", f"devectorize_state off by {fmt(err)}")
    return CheckLine(function, check, "pass", "", f"{d.n_poses} poses, {d.n_landmarks} landmarks")
