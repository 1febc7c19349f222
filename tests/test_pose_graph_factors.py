"""SE(2) and the planar factors: identities, GTSAM's own Pose2, central differences."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from native.pose_graph import factors as factors
from native.pose_graph import se2

STEP = 1e-6
"""Central-difference step [m, rad]: truncation ~STEP^2 ~ 1e-12, rounding ~1e-16/STEP."""
FD_ATOL = 1e-8
"""Agreement of analytic and central-difference Jacobians (both errors well below it)."""


def random_poses(rng: np.random.Generator, k: int, *, angle: float = np.pi) -> np.ndarray:
    """``k`` poses with translations ~N(0, 2) m and headings uniform in (-angle, angle)."""
    return np.column_stack([rng.normal(0.0, 2.0, (k, 2)), rng.uniform(-angle, angle, k)])


def numeric_jacobian(fn, x: np.ndarray, retract) -> np.ndarray:
    """Central differences of ``fn(retract(x, d))`` at ``d = 0``; shape (d_out, d_in)."""
    n = x.shape[-1]
    cols = []
    for c in range(n):
        d = np.zeros(n)
        d[c] = STEP
        hi, lo = fn(retract(x, d)), fn(retract(x, -d))
        diff = hi - lo
        cols.append(diff / (2 * STEP))
    return np.stack(cols, axis=-1)


def pose_retract(p: np.ndarray, d: np.ndarray) -> np.ndarray:
    return se2.retract(p[None], d[None])[0]


def point_retract(p: np.ndarray, d: np.ndarray) -> np.ndarray:
    return p + d


@pytest.mark.parametrize("angle", [np.pi, 1e-12])
def test_expmap_logmap_match_gtsam(angle: float) -> None:
    """Below |w| = 1e-10 GTSAM returns ``(t, w)``, off the true logmap by ``|w t| / 2``."""
    rng = np.random.default_rng(1)
    for p in random_poses(rng, 20, angle=angle):
        gp = gtsam.Pose2(*p)
        np.testing.assert_allclose(se2.logmap(p), gtsam.Pose2.Logmap(gp), rtol=0, atol=1e-11)
        np.testing.assert_allclose(
            se2.expmap(p)[:2], gtsam.Pose2.Expmap(p).translation(), rtol=0, atol=1e-11
        )
        np.testing.assert_allclose(se2.adjoint(p), gp.AdjointMap(), rtol=0, atol=1e-15)


@pytest.mark.parametrize("angle", [np.pi, 1e-3, 1e-6, 1e-9, 0.0])
def test_logmap_inverts_expmap(angle: float) -> None:
    """Also where GTSAM's closed form cancels (``cos w - 1`` at w ~ 1e-6 loses ~1e-10
    relative; our series does not), so small angles are checked by the identity."""
    rng = np.random.default_rng(10)
    xi = np.column_stack([rng.normal(0.0, 2.0, (20, 2)), rng.uniform(-angle, angle, 20)])
    np.testing.assert_allclose(se2.logmap(se2.expmap(xi)), xi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(se2.local(xi, se2.retract(xi, 0.1 * xi)), 0.1 * xi, atol=1e-12)


def test_group_operations_match_gtsam() -> None:
    rng = np.random.default_rng(2)
    a, b = random_poses(rng, 10), random_poses(rng, 10)
    for pa, pb, c, bt in zip(a, b, se2.compose(a, b), se2.between(a, b), strict=True):
        ga, gb = gtsam.Pose2(*pa), gtsam.Pose2(*pb)
        gc, gbt = ga.compose(gb), ga.between(gb)
        np.testing.assert_allclose(c, [gc.x(), gc.y(), gc.theta()], rtol=0, atol=1e-12)
        np.testing.assert_allclose(bt, [gbt.x(), gbt.y(), gbt.theta()], rtol=0, atol=1e-12)
    np.testing.assert_allclose(se2.compose(a, se2.inverse(a)), 0.0, atol=1e-12)


@pytest.mark.parametrize("angle", [2.5, 1e-3, 3e-5, 0.0])
def test_right_jacobian_by_central_differences(angle: float) -> None:
    xi = np.array([0.7, -1.3, angle])
    J = se2.right_jacobian(xi)

    def fn(x: np.ndarray) -> np.ndarray:  # local coordinates of expmap(x) around expmap(xi)
        return se2.local(se2.expmap(xi), se2.expmap(x))

    numeric = numeric_jacobian(fn, xi, point_retract)
    np.testing.assert_allclose(J, numeric, rtol=0, atol=FD_ATOL)
    np.testing.assert_allclose(se2.right_jacobian_inverse(xi) @ J, np.eye(3), atol=1e-14)


@pytest.mark.parametrize("convention", factors.CONVENTIONS)
def test_relative_pose_jacobians_by_central_differences(convention: str) -> None:
    rng = np.random.default_rng(4)
    a, b, z = random_poses(rng, 8), random_poses(rng, 8), random_poses(rng, 8, angle=0.5)
    _e, Ja, Jb = factors.relative_pose(a, b, z, convention)  # type: ignore[arg-type]
    for k in range(8):

        def fa(p, k=k):
            return factors.relative_pose(p[None], b[k : k + 1], z[k : k + 1], convention)[0][0]

        def fb(p, k=k):
            return factors.relative_pose(a[k : k + 1], p[None], z[k : k + 1], convention)[0][0]

        np.testing.assert_allclose(Ja[k], numeric_jacobian(fa, a[k], pose_retract), atol=FD_ATOL)
        np.testing.assert_allclose(Jb[k], numeric_jacobian(fb, b[k], pose_retract), atol=FD_ATOL)


def test_relative_pose_residual_matches_gtsam_between_factor() -> None:
    rng = np.random.default_rng(5)
    a, b, z = random_poses(rng, 6), random_poses(rng, 6), random_poses(rng, 6)
    e, Ja, Jb = factors.relative_pose(a, b, z)
    for k in range(6):
        f = gtsam.BetweenFactorPose2(0, 1, gtsam.Pose2(*z[k]), gtsam.noiseModel.Unit.Create(3))
        values = gtsam.Values()
        values.insert(0, gtsam.Pose2(*a[k]))
        values.insert(1, gtsam.Pose2(*b[k]))
        np.testing.assert_allclose(e[k], f.unwhitenedError(values), rtol=0, atol=1e-12)
        A, _rhs = f.linearize(values).jacobian()
        np.testing.assert_allclose(np.hstack([Ja[k], Jb[k]]), A, rtol=0, atol=1e-12)


def test_g2o_and_gtsam_conventions_agree_to_first_order() -> None:
    rng = np.random.default_rng(6)
    a, b = random_poses(rng, 5), random_poses(rng, 5)
    z = se2.compose(se2.between(a, b), se2.expmap(1e-4 * rng.normal(size=(5, 3))))
    e_gtsam = factors.relative_pose(a, b, z, "gtsam")[0]
    e_g2o = factors.relative_pose(a, b, z, "g2o")[0]
    gap = np.max(np.abs(e_gtsam - e_g2o))
    assert 0 < gap < 1e-7, f"g2o vs gtsam residual gap {gap:.3g} (second order in 1e-4)"


@pytest.mark.parametrize("name", ["landmark_xy", "bearing_range"])
def test_landmark_factor_jacobians_by_central_differences(name: str) -> None:
    rng = np.random.default_rng(7)
    fn = getattr(factors, name)
    poses = random_poses(rng, 10)
    landmarks = poses[:, :2] + rng.normal(0.0, 3.0, (10, 2))
    # a bearing near +-pi in the robot frame: landmark straight behind pose 0
    landmarks[0] = se2.transform_from(poses[0], np.array([-4.0, 1e-9]))
    # a short range
    landmarks[1] = se2.transform_from(poses[1], np.array([0.01, 0.02]))
    z = np.column_stack([rng.uniform(-np.pi, np.pi, 10), rng.uniform(1.0, 5.0, 10)])
    _e, Jp, Jl = fn(poses, landmarks, z)
    for k in range(10):

        def fp(p, k=k):
            return fn(p[None], landmarks[k : k + 1], z[k : k + 1])[0][0]

        def fl(q, k=k):
            return fn(poses[k : k + 1], q[None], z[k : k + 1])[0][0]

        tol = FD_ATOL / 0.01**2 if k == 1 else FD_ATOL  # 1/r^2 amplifies the FD error
        np.testing.assert_allclose(Jp[k], numeric_jacobian(fp, poses[k], pose_retract), atol=tol)
        np.testing.assert_allclose(
            Jl[k], numeric_jacobian(fl, landmarks[k], point_retract), atol=tol
        )


def test_bearing_range_matches_gtsam_factor() -> None:
    rng = np.random.default_rng(8)
    poses = random_poses(rng, 6)
    landmarks = rng.normal(0.0, 4.0, (6, 2))
    z = np.column_stack([rng.uniform(-np.pi, np.pi, 6), rng.uniform(1.0, 5.0, 6)])
    e, Jp, Jl = factors.bearing_range(poses, landmarks, z)
    for k in range(6):
        f = gtsam.BearingRangeFactor2D(
            0, 1, gtsam.Rot2(z[k, 0]), z[k, 1], gtsam.noiseModel.Unit.Create(2)
        )
        values = gtsam.Values()
        values.insert(0, gtsam.Pose2(*poses[k]))
        values.insert(1, landmarks[k])
        np.testing.assert_allclose(e[k], f.unwhitenedError(values), rtol=0, atol=1e-12)
        A, _ = f.linearize(values).jacobian()
        np.testing.assert_allclose(np.hstack([Jp[k], Jl[k]]), A, rtol=0, atol=1e-12)


def test_landmark_xy_matches_gtsam_transform_to() -> None:
    rng = np.random.default_rng(9)
    poses, points = random_poses(rng, 5), rng.normal(0.0, 4.0, (5, 2))
    e, Jp, Jl = factors.landmark_xy(poses, points, np.zeros((5, 2)))
    for k in range(5):
        Hp, Hl = np.zeros((2, 3), order="F"), np.zeros((2, 2), order="F")
        d = gtsam.Pose2(*poses[k]).transformTo(points[k], Hp, Hl)
        np.testing.assert_allclose(e[k], d, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jp[k], Hp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Jl[k], Hl, rtol=0, atol=1e-12)


def test_zero_range_is_an_error() -> None:
    pose = np.zeros((1, 3))
    with pytest.raises(factors.ZeroRangeError, match="landmark at its robot's position"):
        factors.bearing_range(pose, np.zeros((1, 2)), np.ones((1, 2)))


@pytest.mark.parametrize("convention", ["gtsam", "g2o"])
def test_relative_pose_of_indexed_poses_equals_relative_pose(convention: str) -> None:
    """The per-iteration path (trigonometry once per pose, the measured headings' once per
    graph, sum formulas for the differences) is `relative_pose` up to rounding, headings
    beyond ±π included (their differences wrap)."""
    rng = np.random.default_rng(23)
    poses = rng.uniform(-4.0, 4.0, size=(30, 3))
    poses[:, 2] = rng.uniform(-np.pi, np.pi, 30)
    i, j = rng.integers(0, 30, 200), rng.integers(0, 30, 200)
    z = rng.normal(size=(200, 3))
    z[:, 2] = rng.uniform(-np.pi, np.pi, 200)
    z_trig = (np.cos(z[:, 2]), np.sin(z[:, 2]))
    got = factors.relative_pose_of(poses, i, j, z, z_trig, convention)  # type: ignore[arg-type]
    want = factors.relative_pose(poses[i], poses[j], z, convention)  # type: ignore[arg-type]
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-12)
    assert np.all(np.abs(got[0][:, 2]) <= np.pi)
