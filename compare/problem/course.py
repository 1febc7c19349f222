"""The course's datasets as a `Problem`: robot positions and landmarks; the prior on pose 0,
the odometry displacements and the landmark (linear) or bearing-range observations.

The row order and the exact linearization are native's (`native.course.linearization`),
which the linearization check holds against GTSAM's factors block by block.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

from native.course.linear_system import PriorWeight
from native.course.linearization import linearize
from native.course.noise import sqrt_information
from native.schema.dataset import Dataset

from .model import Estimate, FactorBlock, FactorKind, Problem, VariableBlock


def course_problem(dataset: Dataset, prior: PriorWeight = "unit") -> Problem:
    """``dataset`` as a `Problem`, its prior on pose 0 weighted by ``prior``.

    Parameters
    ----------
    dataset : native.schema.dataset.Dataset
        Linear or bearing-range.
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0 (`native.course.linear_system.PriorWeight`).
    """
    n, m = dataset.n_poses, dataset.n_landmarks
    observation: FactorKind = "landmark" if dataset.model == "linear" else "bearing_range"
    n_obs = dataset.n_observations
    factors = (
        FactorBlock("prior", 1, 0, 2),
        FactorBlock("displacement", n - 1, 2, 2),
        FactorBlock(observation, n_obs, 2 * n, 2),
    )
    layout = dataset.layout

    def lin(estimate: Estimate) -> tuple[scipy.sparse.csr_array, np.ndarray]:
        return linearize(dataset, layout.join(estimate.poses, estimate.landmarks), prior=prior)

    return Problem(
        name=dataset.name,
        variables=(VariableBlock("position", n, 0), VariableBlock("landmark", m, 2 * n)),
        factors=factors,
        n_rows=dataset.n_rows,
        n_cols=dataset.n_cols,
        linearize=lin,
        convention=f"course ({dataset.model}, {prior} prior)",
        measured=_measured(dataset),
    )


def _measured(dataset: Dataset) -> np.ndarray:
    """``|W| |z|`` per row: 0 for the prior (it measures the origin), then the odometry, then
    the observations (`compare.problem.Problem.measured`)."""
    w_odom = np.abs(sqrt_information(dataset.sigma_odom))
    w_obs = np.abs(sqrt_information(dataset.sigma_landmark))
    parts = [
        np.zeros(2),
        (np.abs(dataset.odom) @ w_odom.T).ravel(),
        (np.abs(dataset.measurements) @ w_obs.T).ravel(),
    ]
    out = np.concatenate(parts)
    assert out.shape == (dataset.n_rows,), out.shape
    return out
