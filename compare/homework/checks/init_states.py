"""Check of ``nonlinear.init_states``: the course's rule on each dataset.

The course's rule: poses chained from the origin by the odometry, each landmark placed from
its first observation (`course_initial_state`).
"""

from __future__ import annotations

import numpy as np

from native.schema.dataset import Dataset

from ..card import CheckLine
from ..sandbox.runner import Worker
from ..tolerances import INIT_ATOL
from .common import call_failure, fmt, stand_in_remarks
from .script_globals import ScriptGlobals, supplied_label


def course_initial_state(
    odom: np.ndarray, observations: np.ndarray, n_poses: int, n_landmarks: int
) -> tuple[np.ndarray, np.ndarray]:
    """The course's ``init_states``: poses chained from the origin by the odometry, each
    landmark at ``r_i + d (cos θ, sin θ)`` from its first observation (zeros if none)."""
    traj = np.zeros((n_poses, 2))
    traj[1:] = np.cumsum(odom, axis=0)
    lms = np.zeros((n_landmarks, 2))
    j = observations[:, 1].astype(np.int64)
    _, first = np.unique(j, return_index=True)
    o = observations[first]
    r = traj[o[:, 0].astype(np.int64)]
    lms[o[:, 1].astype(np.int64)] = r + o[:, 3:4] * np.column_stack(
        [np.cos(o[:, 2]), np.sin(o[:, 2])]
    )
    return traj, lms


def check_init_states(
    worker: Worker, dataset: Dataset, script: ScriptGlobals | None = None
) -> CheckLine:
    """``init_states`` vs the course's rule on one dataset (``script``: see
    `script_globals`)."""
    function = "nonlinear.init_states"
    d = dataset
    out, supplied = (script or ScriptGlobals()).call(
        worker,
        d,
        "nonlinear",
        "init_states",
        np.array(d.odom),
        np.array(d.observations),
        d.n_poses,
        d.n_landmarks,
        fresh=True,
    )
    check = "vs the course's rule" + supplied_label(supplied)
    if not out.ok:
        return call_failure(function, check, out, d.name)
    value = out.value
    if not (isinstance(value, tuple) and len(value) == 2):
        return CheckLine(
            function, check, "fail", d.name, f"returned {out.types!r}, expected (traj, landmarks)"
        )
    traj_ref, lms_ref = course_initial_state(d.odom, d.observations, d.n_poses, d.n_landmarks)
    try:
        traj = np.asarray(value[0], dtype=float).reshape(traj_ref.shape)
        lms = np.asarray(value[1], dtype=float).reshape(lms_ref.shape)
    except ValueError:
        return CheckLine(
            function,
            check,
            "fail",
            d.name,
            f"returned shapes {np.shape(value[0])}, {np.shape(value[1])}; expected "
            f"{traj_ref.shape}, {lms_ref.shape}",
        )
    e_traj = np.abs(traj - traj_ref).max(axis=1)
    e_lms = np.abs(lms - lms_ref).max(axis=1)
    worst = float(max(e_traj.max(), e_lms.max()))
    if worst <= INIT_ATOL:
        return CheckLine(
            function,
            check,
            "pass",
            d.name,
            f"{d.n_poses} poses, {d.n_landmarks} landmarks, worst {fmt(worst)} m",
            tuple(stand_in_remarks(out)),
        )
    diagnosis = []
    if e_traj.max() > INIT_ATOL:
        t = int(np.flatnonzero(e_traj > INIT_ATOL)[0])
        diagnosis.append(
            f"pose {t} is at {traj[t].round(6).tolist()}, the chained odometry "
            f"gives {traj_ref[t].round(6).tolist()}"
        )
    if e_lms.max() > INIT_ATOL:
        j = int(np.flatnonzero(e_lms > INIT_ATOL)[0])
        diagnosis.append(
            f"landmark {j} is at {lms[j].round(6).tolist()}, its first "
            f"observation gives {lms_ref[j].round(6).tolist()}"
        )
        last = d.observations[::-1]
        _, lms_last = course_initial_state(d.odom, last, d.n_poses, d.n_landmarks)
        if np.abs(lms - lms_last).max() <= 1e-6:
            diagnosis.insert(0, "landmarks are placed from their last observation, not their first")
    return CheckLine(
        function,
        check,
        "fail",
        d.name,
        f"worst {fmt(worst)} m (poses {fmt(float(e_traj.max()))}, landmarks "
        f"{fmt(float(e_lms.max()))})",
        tuple(diagnosis),
    )
