"""GTSAM's linearization of the course's measurements at a given state, as numpy arrays.

Every measurement factor, linearized by GTSAM at ``x`` (headings 0), is a whitened
`JacobianFactor` ``‖A δ - b‖²`` with the course's sign convention::

    A_i = W_i H_i,     b_i = -W_i (h_i(x) - z_i) = W_i (z_i - h_i(x)),     Wᵢᵀ Wᵢ = Σ_i⁻¹

(GTSAM's ``getb()`` is minus the whitened error, which is exactly the course's b.) ``W_i``
is GTSAM's upper-triangular Cholesky factor, not the course's symmetric ``Σ^{-1/2}``: rows
differ for a non-diagonal Σ, ``AᵢᵀAᵢ`` and ``Aᵢᵀbᵢ`` (`FactorBlocks.normal_blocks`) do not.

For the bearing-range graph the course's (x, y) system is what remains after dropping the
θ column of every pose, the θ row of every odometry factor and the heading-hold factors.
With heading 0 the pose tangent space (body frame) is the global frame, so the remaining
columns are d/d(rx, ry) in the native sense; Σ_odom's block-diagonal embedding keeps the
odometry (x, y) rows whitened by Σ_odom alone.

Both `linearize_factors` (per-factor blocks) and `linear_system` (the whole sparse A, b)
read the linearized graph in bulk through ``sparseJacobian_()``; a test holds the blocks
equal to each `JacobianFactor`'s own ``jacobian()``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
import scipy.sparse

from native.schema import Dataset

from .config import PriorWeight
from .errors import check_constrained, gtsam_errors
from .graph import FactorGraph, build_graph
from .values import values_from_state

SPARSE_JACOBIAN_DROP = 1e-12
"""``sparseJacobian_`` omits entries of whitened A and b with ``|value| <= 1e-12`` (GTSAM
source, ``GaussianFactorGraph::sparseJacobian``); `linear_system` inherits that."""


@dataclass(frozen=True, eq=False)
class FactorBlocks:
    """Whitened linearization of every measurement factor, in measurement (row) order.

    ``n_factors = 1 + n_odom + n_obs``: the prior, odometry ``t = 0 .. n_poses - 2``, then
    the observations in file order. Factor ``k`` owns rows ``2k, 2k+1`` of the course's A.
    """

    kind: np.ndarray
    """Factor type, str array (n_factors,): ``'prior'``, ``'odometry'`` or ``'landmark'``."""
    index: np.ndarray
    """Index within its kind (odometry t, observation row), int64 (n_factors,)."""
    pose_id: np.ndarray
    """First pose of the factor (the prior's 0, odometry's t, the observing pose), int64."""
    other_id: np.ndarray
    """Pose t+1 for odometry, landmark j for an observation, -1 for the prior; int64."""
    columns: np.ndarray
    """Native state column of each of the 4 Jacobian columns, int64 (n_factors, 4); -1
    where unused (the prior's last two)."""
    jacobians: np.ndarray
    """Whitened (x, y) Jacobian blocks ``A_i``, shape (n_factors, 2, 4) (zeros where
    `columns` is -1)."""
    rhs: np.ndarray
    """Whitened right-hand side ``b_i = W_i (z_i - h_i(x))``, shape (n_factors, 2)."""

    @property
    def n_factors(self) -> int:
        """Number of measurement factors, ``1 + n_odom + n_obs``."""
        return int(self.kind.shape[0])

    def normal_blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """Each factor's information contribution, invariant to the whitening square root.

        Returns
        -------
        information : ndarray, shape (n_factors, 4, 4)
            ``AᵢᵀAᵢ`` over the factor's `columns`.
        information_vector : ndarray, shape (n_factors, 4)
            ``Aᵢᵀbᵢ``.
        """
        a = self.jacobians
        return np.einsum("nri,nrj->nij", a, a), np.einsum("nri,nr->ni", a, self.rhs)


def linearize_factors(
    dataset: Dataset,
    x: np.ndarray,
    prior: PriorWeight = "unit",
    *,
    graph: FactorGraph | None = None,
) -> FactorBlocks:
    """Linearize every measurement factor of ``dataset`` at state ``x`` with GTSAM.

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point in native column order [m] (headings 0).
    prior : {'unit', 'odom'}
        Weight of the prior on pose 0.
    graph : FactorGraph, optional
        ``build_graph(dataset, prior)`` already built (it is not modified); built here
        otherwise.

    Returns
    -------
    FactorBlocks
        Read in bulk from the linearized graph's ``sparseJacobian_()`` (every factor's
        whitened ``[A | b]``, see `linear_system`): each entry goes to its factor by its
        row and to its slot by its key, and every key is checked against the factor's
        keys in the dataset. Jacobian entries with ``|value| <= 1e-12`` read as 0
        (`SPARSE_JACOBIAN_DROP`); a factor whose b has such an entry (a measurement met
        to rounding, the prior at its mean) is read from its own ``jacobian()``.
    """
    check_constrained(dataset)
    fg = build_graph(dataset, prior) if graph is None else graph
    values = values_from_state(dataset, x)
    with gtsam_errors(dataset, "linearizing"):
        linear = fg.graph.linearize(values)
        triplets = np.asarray(linear.sparseJacobian_())
    n = fg.n_measurement_factors
    kind, index, pose_id, other_id = _measurement_table(dataset)
    keys = np.column_stack([pose_id, _other_key(dataset, kind, other_id)])  # (n, 2), -1 unused
    row_map, _ = _row_map(dataset, n, fg.n_heading_factors)
    col_map = _column_map(values)
    rows = row_map[triplets[0].astype(np.int64) - 1]  # native row, -1: θ row or heading hold
    gtsam_cols = triplets[1].astype(np.int64) - 1
    vals = triplets[2]
    is_b = gtsam_cols == col_map.size
    rhs = _factor_rhs(linear, n, rows[is_b], vals[is_b])
    cols = np.where(is_b, -1, col_map[np.minimum(gtsam_cols, col_map.size - 1)])
    keep = ~is_b & (rows >= 0) & (cols >= 0)  # θ columns dropped (-1)
    jacobians = _factor_jacobians(keys, rows[keep], cols[keep], vals[keep])
    # Native column of key k is 2k: poses first (2i), landmark j (key n_poses + j) at
    # 2 n_poses + 2j.
    columns = np.full((n, 4), -1, dtype=np.int64)
    used = keys >= 0
    columns[:, 0::2] = np.where(used, 2 * keys, -1)
    columns[:, 1::2] = np.where(used, 2 * keys + 1, -1)
    return FactorBlocks(
        kind=kind,
        index=index,
        pose_id=pose_id,
        other_id=other_id,
        columns=columns,
        jacobians=jacobians,
        rhs=rhs,
    )


def _factor_rhs(
    linear: gtsam.GaussianFactorGraph, n: int, rows: np.ndarray, vals: np.ndarray
) -> np.ndarray:
    """The whitened right-hand sides ``b_i`` (n, 2) of the ``n`` measurement factors from the
    ``b`` column's entries ``vals`` on native ``rows`` (-1: a θ row or a heading hold); a
    factor with an entry ``sparseJacobian_`` left out (``|b| <= 1e-12``) is read from its own
    ``jacobian()``, exactly."""
    rhs = np.zeros((n, 2))
    read = np.zeros((n, 2), dtype=bool)
    keep = rows >= 0
    rhs[rows[keep] // 2, rows[keep] % 2] = vals[keep]
    read[rows[keep] // 2, rows[keep] % 2] = True
    for k in np.flatnonzero(~read.all(axis=1)).tolist():
        rhs[k] = linear.at(k).jacobian()[1][:2]
    return rhs


def _factor_jacobians(
    keys: np.ndarray, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray
) -> np.ndarray:
    """The whitened (x, y) Jacobian blocks ``A_i`` (n, 2, 4) from the entries ``vals`` at
    native ``rows`` and ``cols`` (θ dropped): columns 0:2 belong to the factor's first key,
    2:4 to its second (``keys`` (n, 2)); `AssertionError` for an entry at any other key."""
    factor, row = rows // 2, rows % 2
    key = cols // 2
    second = key == keys[factor, 1]
    stray = ~second & (key != keys[factor, 0])
    if stray.any():
        bad = int(factor[np.flatnonzero(stray)[0]])
        raise AssertionError(
            f"factor {bad} has an entry at key {int(key[np.flatnonzero(stray)[0]])}, "
            f"expected keys {keys[bad].tolist()}"
        )
    jacobians = np.zeros((keys.shape[0], 2, 4))
    jacobians[factor, row, 2 * second + cols % 2] = vals
    return jacobians


def linear_system(
    dataset: Dataset, x: np.ndarray, prior: PriorWeight = "unit"
) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """The whole whitened (x, y) system ``A δ ≈ b`` at ``x`` from GTSAM's ``sparseJacobian_``.

    Parameters
    ----------
    dataset : Dataset
    x : ndarray, shape (n_cols,)
        Linearization point in native column order [m].
    prior : {'unit', 'odom'}

    Returns
    -------
    A : scipy.sparse.csr_array, shape (M, N)
        Rows in measurement order (prior, odometry, observations), native columns.
    b : ndarray, shape (M,)

    Notes
    -----
    ``sparseJacobian_()`` returns a (3, nnz) array of 1-indexed ``(row, column, value)``
    triplets of the augmented ``[A b]``: b is column ``n_gtsam_cols + 1``, columns follow
    the sorted keys (= native order; each ``Pose2`` has 3), rows follow the factor order.
    Entries with ``|value| <= 1e-12`` are omitted by GTSAM (`SPARSE_JACOBIAN_DROP`). The
    dense ``jacobian()`` is never used (1.9 GB on ``2d_linear``).
    """
    check_constrained(dataset)
    fg = build_graph(dataset, prior)
    values = values_from_state(dataset, x)
    with gtsam_errors(dataset, "linearizing"):
        linear = fg.graph.linearize(values)
        triplets = np.asarray(linear.sparseJacobian_())
    row_map, n_gtsam_rows = _row_map(dataset, fg.n_measurement_factors, fg.n_heading_factors)
    col_map = _column_map(values)
    n_gtsam_cols = col_map.size
    rows = triplets[0].astype(np.int64) - 1
    cols = triplets[1].astype(np.int64) - 1
    vals = triplets[2]
    if rows.size and (rows.max() >= n_gtsam_rows or cols.max() > n_gtsam_cols):
        raise AssertionError(
            f"sparseJacobian_ entry at ({rows.max()}, {cols.max()}) outside the expected "
            f"{n_gtsam_rows} x {n_gtsam_cols + 1} augmented matrix"
        )
    is_b = cols == n_gtsam_cols
    native_rows = row_map[rows]
    b = np.zeros(dataset.n_rows)
    keep_b = is_b & (native_rows >= 0)
    b[native_rows[keep_b]] = vals[keep_b]
    native_cols = np.where(is_b, -1, col_map[np.minimum(cols, n_gtsam_cols - 1)])
    keep = ~is_b & (native_rows >= 0) & (native_cols >= 0)
    a = scipy.sparse.coo_array(
        (vals[keep], (native_rows[keep], native_cols[keep])),
        shape=(dataset.n_rows, dataset.n_cols),
    ).tocsr()
    assert a.shape == (dataset.n_rows, dataset.n_cols)
    return a, b


def bearing_range(poses: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """GTSAM's bearing-range prediction and its Jacobians for robots facing +x.

    Parameters
    ----------
    poses : ndarray, shape (n, 2)
        Robot positions ``(rx, ry)`` [m] (heading 0).
    landmarks : ndarray, shape (n, 2)
        Landmark positions ``(lx, ly)`` [m].

    Returns
    -------
    z : ndarray, shape (n, 2)
        ``(bearing [rad], range [m])`` from ``gtsam.BearingRange2D.Measure``; the bearing
        is wrapped to (-π, π] (a ``Rot2``).
    bearing_range_D_state : ndarray, shape (n, 2, 4)
        d(bearing, range)/d(rx, ry, lx, ly): GTSAM's ``H1`` (pose, θ column dropped; body
        frame = global at heading 0) beside ``H2`` (landmark).
    """
    poses = np.asarray(poses, dtype=float)
    landmarks = np.asarray(landmarks, dtype=float)
    if poses.ndim != 2 or poses.shape[1] != 2 or landmarks.shape != poses.shape:
        raise ValueError(
            f"poses and landmarks must both have shape (n, 2), got {poses.shape} and "
            f"{landmarks.shape}"
        )
    n = poses.shape[0]
    z = np.empty((n, 2))
    jac = np.empty((n, 2, 4))
    measure, pose2 = gtsam.BearingRange2D.Measure, gtsam.Pose2
    h_pose = np.zeros((2, 3), order="F")
    h_landmark = np.zeros((2, 2), order="F")
    for k, ((rx, ry), landmark) in enumerate(zip(poses.tolist(), landmarks, strict=True)):
        measured = measure(pose2(rx, ry, 0.0), landmark, h_pose, h_landmark)
        z[k] = measured.bearing().theta(), measured.range()
        jac[k, :, :2] = h_pose[:, :2]
        jac[k, :, 2:] = h_landmark
    return z, jac


# --------------------------------------------------------------------------------------
# Layout helpers
# --------------------------------------------------------------------------------------


def _measurement_table(dataset: Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n_odom, n_obs = dataset.n_odometry, dataset.n_observations
    kind = np.array(["prior"] + ["odometry"] * n_odom + ["landmark"] * n_obs, dtype="<U8")
    index = np.concatenate([[0], np.arange(n_odom), np.arange(n_obs)]).astype(np.int64)
    pose_id = np.concatenate([[0], np.arange(n_odom), dataset.pose_idx]).astype(np.int64)
    other_id = np.concatenate([[-1], np.arange(1, n_odom + 1), dataset.landmark_idx])
    return kind, index, pose_id, other_id.astype(np.int64)


def _other_key(dataset: Dataset, kind: np.ndarray, other_id: np.ndarray) -> np.ndarray:
    return np.where(kind == "landmark", dataset.n_poses + other_id, other_id)


def _row_map(dataset: Dataset, n_measurement: int, n_heading: int) -> tuple[np.ndarray, int]:
    """GTSAM row -> native row (-1 for θ rows and heading holds), and GTSAM's row count."""
    odometry_rows = 3 if dataset.model == "bearing_range" else 2
    counts = np.concatenate(
        [
            [2],
            np.full(dataset.n_odometry, odometry_rows),
            np.full(dataset.n_observations, 2),
            np.ones(n_heading, dtype=np.int64),
        ]
    ).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    total = int(counts.sum())
    row_map = np.full(total, -1, dtype=np.int64)
    native = 2 * np.arange(n_measurement)
    row_map[starts[:n_measurement]] = native
    row_map[starts[:n_measurement] + 1] = native + 1
    return row_map, total


def _column_map(values: gtsam.Values) -> np.ndarray:
    """GTSAM column (sorted keys, dims from `Values.dims`) -> native column (-1 for θ)."""
    dims = values.dims()
    keys = np.array(sorted(dims), dtype=np.int64)
    widths = np.array([dims[k] for k in keys], dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(widths)[:-1]])
    col_map = np.full(int(widths.sum()), -1, dtype=np.int64)
    col_map[starts] = 2 * keys
    col_map[starts + 1] = 2 * keys + 1
    return col_map
