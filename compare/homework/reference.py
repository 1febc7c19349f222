"""The reference side of a homework check: everything GTSAM says about a dataset.

This is the only module of `compare.homework` that calls `slam_gtsam`. It turns GTSAM's
per-factor linearization into a `blocks.FactorTable` (adding the unwhitened Jacobians and
residuals the diagnoses need), solves the dataset, and predicts bearing-range
measurements for the function probes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import numpy as np

import slam_gtsam
from native.schema.dataset import Dataset, Result

from ..checks.agreement import Judge
from ..problem import course_problem
from .checks.blocks import FactorTable

_ADOPTED: dict[int, Reference] = {}
"""References `Reference.adopt` was given, by ``id`` of their dataset (each kept alive)."""

_KIND_NAMES = {"prior": "prior", "odometry": "odometry", "landmark": "observation"}


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles to [-π, π) (the course's ``warp2pi``), elementwise."""
    angle = np.asarray(angle, dtype=float)
    return angle - 2.0 * np.pi * np.floor((angle + np.pi) / (2.0 * np.pi))


def bearing_range(poses: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GTSAM's ``BearingRange2D`` prediction (n, 2) and Jacobian (n, 2, 4) w.r.t.
    ``(rx, ry, lx, ly)``; see `slam_gtsam.bearing_range`."""
    return slam_gtsam.bearing_range(poses, landmarks)


def factor_table(dataset: Dataset, x: np.ndarray) -> FactorTable:
    """GTSAM's linearization of every measurement of ``dataset`` at ``x``, course row order.

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point [m] (ignored by the Jacobians of the linear model, not by b).

    Returns
    -------
    FactorTable
        Whitened blocks from `slam_gtsam.linearize_factors`, with the unwhitened ``H``
        (prior ``I``, odometry and linear observations ``[-I, I]``, bearing-range from
        `slam_gtsam.bearing_range`) and residuals ``z - h(x)`` for the diagnoses.
    """
    x = np.asarray(x, dtype=float)
    fb = slam_gtsam.linearize_factors(dataset, x)
    layout = dataset.layout
    traj, lms = layout.split(x)
    n_odom = dataset.n_odometry
    n = fb.n_factors
    H = np.zeros((n, 2, 4))
    err = np.zeros((n, 2))
    eye = np.eye(2)
    H[0, :, :2] = eye
    err[0] = -traj[0]
    odo = slice(1, 1 + n_odom)
    H[odo, :, :2], H[odo, :, 2:] = -eye, eye
    err[odo] = dataset.odom - (traj[1:] - traj[:-1])
    obs = slice(1 + n_odom, n)
    r, lm = traj[dataset.pose_idx], lms[dataset.landmark_idx]
    raw = err.copy()
    if dataset.model == "linear":
        H[obs, :, :2], H[obs, :, 2:] = -eye, eye
        err[obs] = dataset.measurements - (lm - r)
        raw[obs] = err[obs]
    else:
        z_pred, jac = bearing_range(r, lm)
        H[obs] = jac
        e = dataset.measurements - z_pred
        raw[obs] = e
        e = e.copy()
        e[:, 0] = wrap_angle(e[:, 0])
        err[obs] = e
    raw[: 1 + n_odom] = err[: 1 + n_odom]
    kind = np.array([_KIND_NAMES[str(k)] for k in fb.kind], dtype="<U11")
    return FactorTable(
        kind=kind,
        index=np.asarray(fb.index, dtype=np.int64),
        pose_id=np.asarray(fb.pose_id, dtype=np.int64),
        other_id=np.asarray(fb.other_id, dtype=np.int64),
        columns=np.asarray(fb.columns, dtype=np.int64),
        jacobians=np.asarray(fb.jacobians, dtype=float),
        rhs=np.asarray(fb.rhs, dtype=float),
        H=H,
        error=err,
        raw_error=raw,
    )


@dataclass
class Reference:
    """GTSAM's answers about one dataset, computed on first use and kept."""

    dataset: Dataset
    """The dataset."""

    @cached_property
    def judge(self) -> Judge:
        """The agreement rule on this dataset's exact cost (`compare.checks.agreement`)."""
        return Judge(course_problem(self.dataset))

    @cached_property
    def initial(self) -> np.ndarray:
        """The course's initial state (chained odometry, first observation), (n_cols,)."""
        return np.asarray(slam_gtsam.initial_state(self.dataset), dtype=float)

    @cached_property
    def linearization_point(self) -> np.ndarray:
        """Where the course builds its system: 0 for linear, the initial state otherwise."""
        if self.dataset.model == "linear":
            return np.zeros(self.dataset.n_cols)
        return self.initial

    @cached_property
    def table(self) -> FactorTable:
        """`factor_table` at `linearization_point`."""
        return factor_table(self.dataset, self.linearization_point)

    @cached_property
    def system(self) -> tuple[object, np.ndarray]:
        """GTSAM's whole whitened system ``(A csr, b)`` at `linearization_point`."""
        return slam_gtsam.linear_system(self.dataset, self.linearization_point)

    @cached_property
    def solution(self) -> Result:
        """GTSAM's optimum (direct solve for linear, Gauss-Newton to convergence otherwise)."""
        return slam_gtsam.solve(self.dataset, slam_gtsam.GtsamConfig())

    @staticmethod
    @lru_cache(maxsize=16)
    def of(dataset: Dataset) -> Reference:
        """The `Reference` of a dataset object, shared by every check of it (datasets are
        immutable and hashed by identity): one `adopt` gave, else a new one."""
        return _ADOPTED.get(id(dataset)) or Reference(dataset)

    def warm(self) -> Reference:
        """This reference with everything a homework check asks of it computed (the
        course's start, GTSAM's blocks, system and optimum): done once per batch and
        shipped to every worker (`compare.batch.grading`). Returns itself."""
        for name in ("linearization_point", "table", "system", "solution", "judge"):
            getattr(self, name)
        return self

    @staticmethod
    def adopt(references: Sequence[Reference]) -> None:
        """Make `of` answer with these (warmed elsewhere) for their datasets, in this
        process."""
        for ref in references:
            _ADOPTED[id(ref.dataset)] = ref
        Reference.of.cache_clear()

    def __getstate__(self) -> dict[str, Any]:
        """What travels: the dataset and the computed answers, not the `judge` (it holds
        local functions; rebuilt in a millisecond)."""
        return {k: v for k, v in self.__dict__.items() if k != "judge"}

    def cost(self, x: np.ndarray) -> float:
        """The project's cost Σ‖whitened residual‖² at ``x`` (twice GTSAM's error)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if self.dataset.model == "linear":
            A, b = self.system
            r = A @ x - b
            return float(r @ r)
        return float(np.sum(factor_table(self.dataset, x).rhs ** 2))
