"""GTSAM noise models for the course's measurements, one shared object per kind.

Every factor of a kind shares the same `noiseModel` object (the course has one Σ_odom and
one Σ_landmark), so building a graph creates no per-factor Python objects beyond the factor.

GTSAM whitens with the upper-triangular Cholesky factor ``R`` of the information matrix,
``Rᵀ R = Σ⁻¹``, where the course uses the symmetric ``Σ^{-1/2}``. Whitened rows therefore
differ for non-diagonal Σ; ``AᵢᵀAᵢ``, ``Aᵢᵀbᵢ``, the estimate and the cost do not.
``smart=False`` keeps a full `Gaussian` model even for a diagonal Σ, so the same code path
runs on every dataset.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from native.schema import Dataset

from .config import HEADING_SIGMA, PriorWeight


def gaussian(sigma: np.ndarray) -> gtsam.noiseModel.Base:
    """Full-covariance Gaussian noise model, ``noiseModel.Gaussian.Covariance(Σ, smart=False)``.

    Parameters
    ----------
    sigma : ndarray, shape (d, d)
        Symmetric positive-definite covariance [measurement units²].
    """
    sigma = np.asarray(sigma, dtype=float)
    return gtsam.noiseModel.Gaussian.Covariance(0.5 * (sigma + sigma.T), False)


def prior_covariance(dataset: Dataset, prior: PriorWeight) -> np.ndarray:
    """Prior covariance on pose 0 [m²], shape (2, 2): ``I`` (``unit``) or Σ_odom (``odom``)."""
    if prior == "unit":
        return np.eye(2)
    if prior == "odom":
        return np.array(dataset.sigma_odom, dtype=float)
    raise ValueError(f"prior must be 'unit' or 'odom', got {prior!r}")


def odometry_pose2_covariance(sigma_odom: np.ndarray, heading_sigma: float) -> np.ndarray:
    """Covariance of a `BetweenFactorPose2` odometry factor, shape (3, 3).

    ::

        [ Σ_odom   0      ]      rows/cols (x [m], y [m], θ [rad])
        [ 0        σ_θ²   ]

    Block-diagonal, so the Cholesky whitening of the (x, y) rows is that of Σ_odom alone
    and the θ row can be dropped without changing the course's (x, y) system.
    """
    cov = np.zeros((3, 3))
    cov[:2, :2] = sigma_odom
    cov[2, 2] = heading_sigma**2
    return cov


def heading_noise(heading_sigma: float) -> gtsam.noiseModel.Base:
    """1-D noise of the heading-hold `PoseRotationPrior2D`: isotropic σ_θ, or a hard
    `noiseModel.Constrained` when ``heading_sigma == 0``."""
    if heading_sigma == 0.0:
        return gtsam.noiseModel.Constrained.All(1)
    return gtsam.noiseModel.Isotropic.Sigma(1, float(heading_sigma))


@dataclass(frozen=True)
class NoiseModels:
    """The shared noise models of one graph."""

    prior: gtsam.noiseModel.Base
    """Prior on pose 0 (2-D: x, y)."""
    odometry: gtsam.noiseModel.Base
    """Odometry: Σ_odom (2-D, linear model) or `odometry_pose2_covariance` (3-D, bearing-range)."""
    landmark: gtsam.noiseModel.Base
    """Landmark measurement: Σ_landmark, in the order (m1, m2) = (dx, dy) or (bearing, range)."""
    heading: gtsam.noiseModel.Base | None
    """Heading hold on every pose (bearing-range only)."""


def noise_models(
    dataset: Dataset,
    prior: PriorWeight = "unit",
    heading_sigma: float = HEADING_SIGMA,
    odometry_heading_sigma: float = HEADING_SIGMA,
) -> NoiseModels:
    """Build the shared noise models for ``dataset`` (heading arguments: bearing-range only)."""
    if dataset.model == "linear":
        return NoiseModels(
            prior=gaussian(prior_covariance(dataset, prior)),
            odometry=gaussian(dataset.sigma_odom),
            landmark=gaussian(dataset.sigma_landmark),
            heading=None,
        )
    return NoiseModels(
        prior=gaussian(prior_covariance(dataset, prior)),
        odometry=gaussian(odometry_pose2_covariance(dataset.sigma_odom, odometry_heading_sigma)),
        landmark=gaussian(dataset.sigma_landmark),
        heading=heading_noise(heading_sigma),
    )
