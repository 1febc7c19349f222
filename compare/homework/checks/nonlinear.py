"""Checks of ``nonlinear.py``: every function at many probe states, not only at the course's.

Probe states (`probe_states`) use a layout of 7 poses and 5 landmarks — sizes no course file
has — with random maps, landmarks straight behind the robot (bearings at and across ±π),
short ranges and large coordinates. Each function is called once per (state, pose,
landmark) in one batch and compared, vectorized, with:

* ``bearing_range_estimation`` — GTSAM's ``BearingRange2D`` prediction (bearing modulo 2π);
* ``compute_meas_obs_jacobian`` — GTSAM's Jacobians, and central differences of the
  student's own ``bearing_range_estimation`` (wrapped across the branch cut);
* ``odometry_estimation`` — ``r_{i+1} - r_i``;
* ``warp2pi`` — range [-π, π], congruence modulo 2π, idempotence;
* ``init_states`` (`compare.homework.checks.init_states`) — the course's rule (chained
  odometry from the origin; each landmark from its first observation);
* ``create_linear_system(x, ...)`` — GTSAM's blocks at the initial state, at a perturbed
  state (large residuals, pose 0 off the origin) and on the dataset with every bearing
  shifted by ±2π (legal: measured bearings need not be wrapped), where an unwrapped
  residual shows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from native.schema.dataset import Dataset, from_arrays

from ..card import CheckLine
from ..diagnosis.jacobian_forms import Geometry, jacobian_forms
from ..reference import Reference, bearing_range, factor_table, wrap_angle
from ..sandbox.runner import CallOutcome, Item, Worker
from ..tolerances import FD_ATOL, FD_STEP, FUNCTION_ATOL, FUNCTION_RTOL
from .common import call_failure, fmt, linear_system_args, stand_in_remarks
from .linear import COVERAGE_POINT, coverage_dataset, system_lines
from .script_globals import ScriptGlobals, mark
from .substitution import reference_names, settle

PROBE_POSES = 7
PROBE_LANDMARKS = 5
HYPOTHESIS_SHARE = 0.99
"""A diagnosis of a probe function must reproduce what it returns at (almost) every probe,
passing ones included: "off by π" explains the probes behind the robot only if it is also
what the function returns in front of it."""
PERTURBATION = 0.3
"""Standard deviation [m] of the perturbed linearization point around the initial state:
residuals of many sigmas, a few degrees of bearing change."""


@dataclass(frozen=True)
class Probes:
    """Probe items: one state, pose and landmark per item."""

    states: np.ndarray
    """Probe states, shape (K, 2 (PROBE_POSES + PROBE_LANDMARKS))."""
    pose: np.ndarray
    """Pose index of each item, int64 (K,)."""
    landmark: np.ndarray
    """Landmark index of each item, int64 (K,)."""
    label: np.ndarray
    """Which family of states the item's state belongs to, (K,) str."""

    @property
    def robots(self) -> np.ndarray:
        """``(rx, ry)`` of each item, (K, 2)."""
        k = np.arange(self.states.shape[0])
        return np.stack([self.states[k, 2 * self.pose], self.states[k, 2 * self.pose + 1]], 1)

    @property
    def landmarks(self) -> np.ndarray:
        """``(lx, ly)`` of each item, (K, 2)."""
        k = np.arange(self.states.shape[0])
        c = 2 * PROBE_POSES + 2 * self.landmark
        return np.stack([self.states[k, c], self.states[k, c + 1]], 1)

    def describe(self, k: int) -> str:
        """``pose 3 → landmark 1 at a 'bearing ±π' state (r = (..), l = (..))``."""
        r, lm = self.robots[k], self.landmarks[k]
        return (
            f"pose {self.pose[k]} → landmark {self.landmark[k]} ({self.label[k]}: "
            f"r = ({r[0]:.4g}, {r[1]:.4g}), l = ({lm[0]:.4g}, {lm[1]:.4g}))"
        )


def probe_states(seed: int = 16833) -> Probes:
    """The probe items (deterministic for a seed)."""
    rng = np.random.default_rng(seed)
    n_p, n_l = PROBE_POSES, PROBE_LANDMARKS
    families: list[tuple[str, np.ndarray, np.ndarray]] = []
    for _ in range(4):
        families.append(("random", rng.uniform(-20, 20, (n_p, 2)), rng.uniform(-20, 20, (n_l, 2))))
    poses = rng.uniform(0.0, 1.0, (n_p, 2))
    poses[:, 1] = 0.0
    behind = np.column_stack([np.full(n_l, -10.0), [-1e-3, 0.0, 1e-3, -0.5, 0.5]])
    families.append(("bearing ±π", poses, behind))
    families.append(
        ("short range", rng.uniform(0.0, 0.2, (n_p, 2)), rng.uniform(0.5, 0.7, (n_l, 2)))
    )
    families.append(
        (
            "large coordinates",
            1e3 + rng.uniform(-30, 30, (n_p, 2)),
            1e3 + rng.uniform(-30, 30, (n_l, 2)),
        )
    )
    states, pose, landmark, label = [], [], [], []
    ii, jj = np.meshgrid(np.arange(n_p), np.arange(n_l), indexing="ij")
    for name, r, lm in families:
        x = np.concatenate([r.reshape(-1), lm.reshape(-1)])
        states.append(np.broadcast_to(x, (ii.size, x.size)))
        pose.append(ii.reshape(-1))
        landmark.append(jj.reshape(-1))
        label.append(np.full(ii.size, name))
    return Probes(
        np.concatenate(states),
        np.concatenate(pose).astype(np.int64),
        np.concatenate(landmark).astype(np.int64),
        np.concatenate(label),
    )


def _close(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) <= FUNCTION_ATOL + FUNCTION_RTOL * np.abs(b)


def _items_line(
    function: str,
    check: str,
    bad: np.ndarray,
    probes: Probes,
    worst: float,
    diagnosis: Sequence[str],
    unit: str = "",
) -> CheckLine:
    n = bad.size
    if not bad.any():
        return CheckLine(
            function,
            check,
            "pass",
            "",
            f"{n} probes ({', '.join(dict.fromkeys(probes.label.tolist()))}), "
            f"worst error {fmt(worst)}{unit}",
        )
    k = int(np.flatnonzero(bad)[0])
    families = ", ".join(dict.fromkeys(probes.label[bad].tolist()))
    return CheckLine(
        function,
        check,
        "fail",
        "",
        f"{int(bad.sum())} of {n} probes differ (worst {fmt(worst)}{unit}; in: "
        f"{families}); first: {probes.describe(k)}",
        tuple(diagnosis),
    )


def check_bearing_range(
    worker: Worker, probes: Probes
) -> tuple[list[CheckLine], np.ndarray | None]:
    """``bearing_range_estimation`` vs GTSAM; returns the lines and the student's values."""
    function = "nonlinear.bearing_range_estimation"
    check = "(bearing, range) vs GTSAM BearingRange2D"
    K = probes.states.shape[0]
    out = worker.call(
        "nonlinear",
        "bearing_range_estimation",
        Item(probes.states),
        Item(probes.pose),
        Item(probes.landmark),
        PROBE_POSES,
        map=K,
        fresh=True,
    )
    if not out.ok:
        return [call_failure(function, check, out)], None
    z = np.asarray(out.value, dtype=float)
    if z.shape != (K, 2):
        return [
            CheckLine(function, check, "fail", "", f"returned shape {z.shape[1:]}, expected (2,)")
        ], None
    z_ref, _ = bearing_range(probes.robots, probes.landmarks)
    d_bearing = wrap_angle(z[:, 0] - z_ref[:, 0])
    bad = ~(np.abs(d_bearing) <= FUNCTION_ATOL + FUNCTION_RTOL * np.pi) | ~_close(
        z[:, 1], z_ref[:, 1]
    )
    worst = float(np.nanmax(np.abs(np.column_stack([d_bearing, z[:, 1] - z_ref[:, 1]]))))
    diagnosis = _bearing_diagnosis(z, z_ref, probes, bad) if bad.any() else []
    remarks = stand_in_remarks(out)
    outside = np.abs(z[:, 0]) > np.pi + 1e-12
    line = _items_line(function, check, bad, probes, worst, diagnosis + remarks)
    if not bad.any() and outside.any():
        line = line.with_diagnosis(
            f"bearings outside [-π, π] ({int(outside.sum())} probes): fine, as "
            "create_linear_system wraps the residual"
        )
    return [line], z


def _bearing_diagnosis(z, z_ref, probes: Probes, bad) -> list[str]:
    d = probes.landmarks - probes.robots
    theta, rng_ = z_ref[:, 0], z_ref[:, 1]
    candidates = [
        ("(range, bearing) returned in the wrong order", np.column_stack([rng_, theta])),
        (
            "bearing from arctan(dy / dx): wrong by π when the landmark is behind the robot "
            "(dx < 0); use arctan2(dy, dx)",
            np.column_stack([np.arctan(d[:, 1] / np.where(d[:, 0] == 0, 1e-300, d[:, 0])), rng_]),
        ),
        (
            "bearing from the landmark to the robot (off by π): atan2(ry - ly, rx - lx)",
            np.column_stack([theta + np.pi, rng_]),
        ),
        (
            "arctan2 arguments swapped: atan2(dx, dy)",
            np.column_stack([np.arctan2(d[:, 0], d[:, 1]), rng_]),
        ),
        ("range is the squared distance (missing sqrt)", np.column_stack([theta, rng_**2])),
        ("bearing in degrees", np.column_stack([np.degrees(theta), rng_])),
    ]
    out = []
    for text, alt in candidates:
        ok = (np.abs(wrap_angle(z[:, 0] - alt[:, 0])) <= 1e-6) & (
            np.abs(z[:, 1] - alt[:, 1]) <= 1e-6 * (1 + alt[:, 1])
        )
        if ok.mean() >= HYPOTHESIS_SHARE:
            out.append(f"{text} ({int((ok & bad).sum())} of {int(bad.sum())} failing probes)")
    if not out:
        rb = np.abs(wrap_angle(z[:, 0] - theta)) > 1e-6
        rr = np.abs(z[:, 1] - rng_) > 1e-6 * (1 + rng_)
        part = (
            "bearing and range"
            if (rb & bad).any() and (rr & bad).any()
            else ("bearing" if (rb & bad).any() else "range")
        )
        out.append(
            f"the {part} differ(s) in a way no diagnosis recognises (check which state "
            "entries the function reads: 2i for pose i, 2 n_poses + 2j for landmark j)"
        )
    return out


def check_jacobian(
    worker: Worker, probes: Probes, z_student: np.ndarray | None, prediction_ok: bool = False
) -> list[CheckLine]:
    """``compute_meas_obs_jacobian`` vs GTSAM and vs central differences of the student's
    ``bearing_range_estimation`` (``prediction_ok``: that one passed its own check, so a
    failure against the differences is the Jacobian's mistake vs GTSAM again)."""
    function = "nonlinear.compute_meas_obs_jacobian"
    K = probes.states.shape[0]
    out = worker.call(
        "nonlinear",
        "compute_meas_obs_jacobian",
        Item(probes.states),
        Item(probes.pose),
        Item(probes.landmark),
        PROBE_POSES,
        map=K,
    )
    check = "Jacobian (2, 4) vs GTSAM"
    if not out.ok:
        return [call_failure(function, check, out)]
    J = np.asarray(out.value, dtype=float)
    if J.shape != (K, 2, 4):
        return [
            CheckLine(function, check, "fail", "", f"returned shape {J.shape[1:]}, expected (2, 4)")
        ]
    _, H = bearing_range(probes.robots, probes.landmarks)
    close = _close(J, H)
    bad = ~close.reshape(K, -1).all(axis=1)
    worst = float(np.nanmax(np.abs(J - H)))
    lines = [
        _items_line(
            function,
            check,
            bad,
            probes,
            worst,
            _jacobian_diagnosis(J, H, bad, probes, worker.folder / "nonlinear.py")
            + stand_in_remarks(out),
        )
    ]
    fd = _fd_line(worker, probes, J, z_student)
    if fd.failed and lines[0].failed and prediction_ok:
        note = (
            "the same mistake as vs GTSAM (its bearing_range_estimation is right): not a second one"
        )
        fd = replace(fd, diagnosis=(note,), caused_by=(function,))
    lines.append(fd)
    return lines


def _jacobian_diagnosis(J, H, bad, probes: Probes, source: Path) -> list[str]:
    """The exact form of the wrong rows (`jacobian_forms`), with their lines in
    ``source``."""
    if not bad.any():
        return []
    form = jacobian_forms(J, H, Geometry.of(probes.robots, probes.landmarks), source)
    return [form] if form else []


def _fd_line(worker: Worker, probes: Probes, J: np.ndarray, z_student) -> CheckLine:
    function = "nonlinear.compute_meas_obs_jacobian"
    check = "Jacobian vs central differences of its own prediction"
    if z_student is None:
        return CheckLine(function, check, "skip", "", "bearing_range_estimation failed")
    keep = probes.label != "large coordinates"  # 1e3-sized coordinates: FD rounding ~1e-7
    idx = np.flatnonzero(keep)
    K = idx.size
    base = probes.states[idx]
    cols = np.stack(
        [
            2 * probes.pose[idx],
            2 * probes.pose[idx] + 1,
            2 * PROBE_POSES + 2 * probes.landmark[idx],
            2 * PROBE_POSES + 2 * probes.landmark[idx] + 1,
        ],
        axis=1,
    )
    states = np.repeat(base[:, None, None, :], 4, axis=1).repeat(2, axis=2)  # (K, 4, 2, N)
    kk = np.arange(K)[:, None]
    for v in range(4):
        states[kk[:, 0], v, 0, cols[:, v]] += FD_STEP
        states[kk[:, 0], v, 1, cols[:, v]] -= FD_STEP
    flat = states.reshape(-1, states.shape[-1])
    pose = np.repeat(probes.pose[idx], 8)
    lm = np.repeat(probes.landmark[idx], 8)
    out = worker.call(
        "nonlinear",
        "bearing_range_estimation",
        Item(flat),
        Item(pose),
        Item(lm),
        PROBE_POSES,
        map=flat.shape[0],
    )
    if not out.ok:
        return call_failure(function, check, out)
    z = np.asarray(out.value, dtype=float).reshape(K, 4, 2, 2)  # (K, var, ±, meas)
    diff = z[:, :, 0, :] - z[:, :, 1, :]
    diff[..., 0] = wrap_angle(diff[..., 0])
    fd = np.transpose(diff / (2 * FD_STEP), (0, 2, 1))  # (K, meas, var)
    err = np.abs(J[idx] - fd)
    bad_k = ~(err <= FD_ATOL * (1 + np.abs(fd))).reshape(K, -1).all(axis=1)
    bad = np.zeros(probes.states.shape[0], dtype=bool)
    bad[idx] = bad_k
    sub = Probes(probes.states[idx], probes.pose[idx], probes.landmark[idx], probes.label[idx])
    diagnosis = []
    if bad_k.any():
        diagnosis.append(
            "the Jacobian is not the derivative of the student's own "
            "bearing_range_estimation: one of the two is wrong (see their lines)"
        )
    return _items_line(function, check, bad_k, sub, float(np.nanmax(err)), diagnosis)


def check_odometry(worker: Worker, probes: Probes) -> CheckLine:
    """``odometry_estimation(x, i)`` vs ``r_{i+1} - r_i``."""
    function = "nonlinear.odometry_estimation"
    check = "odometry r[i+1] - r[i]"
    states = np.unique(probes.states, axis=0)
    S = states.shape[0]
    i = np.tile(np.arange(PROBE_POSES - 1), S)
    xs = np.repeat(states, PROBE_POSES - 1, axis=0)
    out = worker.call("nonlinear", "odometry_estimation", Item(xs), Item(i), map=xs.shape[0])
    if not out.ok:
        return call_failure(function, check, out)
    o = np.asarray(out.value, dtype=float)
    k = np.arange(xs.shape[0])
    ref = np.stack([xs[k, 2 * i + 2] - xs[k, 2 * i], xs[k, 2 * i + 3] - xs[k, 2 * i + 1]], 1)
    if o.shape != ref.shape:
        return CheckLine(
            function, check, "fail", "", f"returned shape {o.shape[1:]}, expected (2,)"
        )
    bad = ~_close(o, ref).all(axis=1)
    worst = float(np.nanmax(np.abs(o - ref)))
    if not bad.any():
        return CheckLine(function, check, "pass", "", f"{len(o)} probes, worst error {fmt(worst)}")
    diagnosis = []
    if np.allclose(o[bad], -ref[bad]):
        diagnosis.append("sign flip: returns r[i] - r[i+1]")
    first = int(np.flatnonzero(bad)[0])
    return CheckLine(
        function,
        check,
        "fail",
        "",
        f"{int(bad.sum())} of {len(o)} probes differ (worst {fmt(worst)}); first: "
        f"i = {i[first]}: got {o[first].round(6).tolist()}, expected "
        f"{ref[first].round(6).tolist()}",
        tuple(diagnosis),
    )


def check_warp2pi(worker: Worker) -> CheckLine:
    """``warp2pi`` properties on scalars across many turns."""
    function = "nonlinear.warp2pi"
    check = "range [-π, π], congruent mod 2π, idempotent"
    special = np.array(
        [
            0.0,
            np.pi,
            -np.pi,
            2 * np.pi,
            -2 * np.pi,
            3 * np.pi,
            -3 * np.pi,
            np.pi - 1e-12,
            -np.pi + 1e-12,
            np.pi + 1e-12,
            1e3 + 0.5,
            -1e3 - 0.5,
        ]
    )
    angles = np.concatenate([np.linspace(-20.0, 20.0, 161), special])
    out = worker.call("nonlinear", "warp2pi", Item(angles), map=angles.size, fresh=True)
    if not out.ok:
        return call_failure(function, check, out)
    y = np.asarray(out.value, dtype=float).reshape(angles.size, -1)[:, 0]
    again = worker.call("nonlinear", "warp2pi", Item(y), map=y.size)
    y2 = np.asarray(again.value, dtype=float).reshape(y.size, -1)[:, 0] if again.ok else y * np.nan
    turns = (y - angles) / (2 * np.pi)
    in_range = np.abs(y) <= np.pi * (1 + 1e-12)
    congruent = np.abs(turns - np.round(turns)) <= 1e-9 * (1 + np.abs(angles))
    idempotent = np.abs(wrap_angle(y2 - y)) <= 1e-9
    problems = []
    if not in_range.all():
        k = int(np.flatnonzero(~in_range)[0])
        problems.append(
            f"out of [-π, π] for {int((~in_range).sum())} angles, e.g. "
            f"warp2pi({angles[k]:.6g}) = {y[k]:.6g}"
        )
    if not congruent.all():
        k = int(np.flatnonzero(~congruent)[0])
        problems.append(
            f"not congruent mod 2π for {int((~congruent).sum())} angles, e.g. "
            f"warp2pi({angles[k]:.6g}) = {y[k]:.6g}"
        )
    if not idempotent.all():
        problems.append(f"not idempotent for {int((~idempotent).sum())} angles")
    array_out = worker.call("nonlinear", "warp2pi", np.array(angles))
    remarks = []
    if not array_out.ok:
        remarks.append(f"does not accept arrays ({array_out.error}); scalars work")
    if problems:
        diagnosis = list(problems)
        if (y >= 0).all() and congruent.all():
            diagnosis.insert(0, "returns [0, 2π) instead of [-π, π): subtract 2π above π")
        return CheckLine(function, check, "fail", "", problems[0], tuple(diagnosis + remarks))
    return CheckLine(
        function,
        check,
        "pass",
        "",
        f"{angles.size} angles in [-20, 20] rad and ±π, ±3π, ±1000.5",
        tuple(remarks),
    )


def shifted_bearings(dataset: Dataset, seed: int = 2) -> Dataset:
    """The dataset with each measured bearing moved by +2π or -2π (the same problem)."""
    rng = np.random.default_rng(seed)
    obs = np.array(dataset.observations)
    obs[:, 2] += 2 * np.pi * rng.choice([-1.0, 1.0], size=len(obs))
    arrays = dict(dataset.to_npz_dict())
    arrays["observations"] = obs
    return from_arrays(arrays, "bearing_range", name=dataset.name)


def check_nonlinear_system(
    worker: Worker,
    ref: Reference,
    seed: int = 5,
    script: ScriptGlobals | None = None,
    callees: Sequence[str] = (),
) -> list[CheckLine]:
    """``nonlinear.create_linear_system`` at the initial state (one line per kind), at a
    perturbed state, at a state whose range residuals exceed π (a range passed through the
    angle wrap shows there) and on the 2π-shifted bearings (one line each). ``script``:
    see `script_globals`; ``callees``: its failing callees, put in its place by their
    references when it fails too (`checks.substitution`)."""
    script = script or ScriptGlobals()
    d = ref.dataset
    lines: list[CheckLine] = []
    rng = np.random.default_rng(seed)
    x0 = ref.initial
    points: list[tuple[str, Dataset, np.ndarray, bool]] = [
        ("at the initial state", d, x0, True),
        (
            f"at a perturbed state (σ {PERTURBATION} m)",
            d,
            x0 + rng.normal(0.0, PERTURBATION, x0.shape),
            False,
        ),
        ("at a state with range residuals beyond ±π", d, far_landmarks(d, x0), False),
        ("with bearings shifted by ±2π", shifted_bearings(d), x0, False),
    ]
    for label, data, x, detailed in points:
        table = ref.table if data is d and x is x0 else factor_table(data, x)
        args = (np.array(x), *linear_system_args(data))
        lines += system_with_references(
            worker, script, data, args, callees, table=table, point=label, detailed=detailed
        )
    return lines


def check_nonlinear_coverage(
    worker: Worker, script: ScriptGlobals | None = None, callees: Sequence[str] = ()
) -> list[CheckLine]:
    """``nonlinear.create_linear_system`` on `linear.coverage_dataset` (a landmark seen once,
    a pose with no observation) against GTSAM's blocks, one line (``callees``: as in
    `check_nonlinear_system`)."""
    d = coverage_dataset("bearing_range")
    ref = Reference.of(d)
    args = (np.array(ref.initial), *linear_system_args(d))
    return system_with_references(
        worker,
        script or ScriptGlobals(),
        d,
        args,
        callees,
        table=ref.table,
        point=COVERAGE_POINT,
        detailed=False,
    )


def system_with_references(
    worker: Worker,
    script: ScriptGlobals,
    data: Dataset,
    args: tuple,
    callees: Sequence[str],
    **how,
) -> list[CheckLine]:
    """The lines of ``nonlinear.create_linear_system(*args)`` on ``data`` against
    ``how['table']`` (`linear.system_lines` with ``how``); when they fail and ``callees``
    fail too, decided by a second call with the reference callees (`substitution.settle`)."""
    function = "nonlinear.create_linear_system"
    table = how.pop("table")

    def run(substitute: Sequence[str], find: bool) -> tuple[CallOutcome, list[CheckLine]]:
        out, supplied = script.call(
            worker,
            data,
            "nonlinear",
            "create_linear_system",
            *args,
            fresh=True,
            substitute=reference_names(substitute),
        )
        result = system_lines(function, data, table, out, find_mistakes=find, **how)
        return out, mark(result.lines, supplied)

    out, own = run((), not callees)
    if not callees or not any(line.failed for line in own):
        return own
    _, again = run(callees, True)
    settled = settle(own, again, callees)
    if settled == own:  # not comparable: the student's own run, diagnosed
        return mark(
            system_lines(function, data, table, out, **how).lines,
            (),
        )
    return settled


FAR = 5.0
"""Shift [m] of every landmark in x and y for the range-residual probe: range residuals of
up to ~7 m, most beyond π."""


def far_landmarks(d: Dataset, x: np.ndarray) -> np.ndarray:
    """``x`` with every landmark moved by (`FAR`, `FAR`) m."""
    out = np.array(x, dtype=float)
    out[2 * d.n_poses :] += FAR
    return out
