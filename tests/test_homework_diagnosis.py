"""The block comparison and its diagnoses, on systems built here (no worker process)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from conftest import DATA_DIR

import native
from compare.homework.checks.linear import system_lines
from compare.homework.reference import Reference
from compare.homework.sandbox.runner import CallOutcome
from native.course.noise import sqrt_information


@pytest.fixture(scope="module")
def ref() -> Reference:
    return Reference.of(native.load(DATA_DIR / "sim_linear.npz"))


def course_system(
    ref: Reference,
    *,
    obs_sigma=None,
    odom_rows_shift=0,
    flip_obs_b=False,
    swap_indices=False,
    odom_W=None,
    odom_W_b=None,
    prior_W=None,
    obs_entry_flip=None,
):
    """The course's (A, b) from the reference's unwhitened blocks, with optional mistakes:
    ``odom_W`` / ``odom_W_b`` whiten the odometry rows of A / of b, ``prior_W`` weights the
    prior, ``obs_entry_flip`` (row, col) negates one entry of every observation block."""
    d, t = ref.dataset, ref.table
    W = np.zeros((t.n, 2, 2))
    W[t.kind == "prior"] = np.eye(2) if prior_W is None else prior_W
    W[t.kind == "odometry"] = sqrt_information(d.sigma_odom) if odom_W is None else odom_W
    W[t.kind == "observation"] = sqrt_information(
        d.sigma_landmark if obs_sigma is None else obs_sigma
    )
    J = np.einsum("krs,ksj->krj", W, t.H)
    if odom_W_b is not None:
        W[t.kind == "odometry"] = odom_W_b
    b = np.einsum("krs,ks->kr", W, t.error)
    if obs_entry_flip is not None:
        J[t.kind == "observation", obs_entry_flip[0], obs_entry_flip[1]] *= -1
    if flip_obs_b:
        b[t.kind == "observation"] *= -1
    pair = np.arange(t.n)
    pair[t.kind == "observation"] += odom_rows_shift
    keep = (pair >= 0) & (pair < t.n)
    rows = (2 * pair[:, None, None] + np.arange(2)[None, :, None]).repeat(4, axis=2)
    columns = t.columns.copy()
    if swap_indices:  # pose columns from j, landmark columns from i (where both exist)
        d_obs = (t.kind == "observation") & (t.pose_id < d.n_landmarks)
        i, j = t.pose_id[d_obs], t.other_id[d_obs]
        lm = 2 * d.n_poses + 2 * i
        columns[d_obs] = np.column_stack([2 * j, 2 * j + 1, lm, lm + 1])
    cols = np.broadcast_to(columns[:, None, :], J.shape)
    used = (cols >= 0) & keep[:, None, None]
    A = sp.coo_array((J[used], (rows[used], cols[used])), shape=(d.n_rows, d.n_cols)).tocsr()
    bb = np.zeros(d.n_rows)
    bb[(2 * pair[keep, None] + np.arange(2)).reshape(-1)] = b[keep].reshape(-1)
    return A, bb


def run(ref: Reference, A, b):
    outcome = CallOutcome(True, (A, b), ("scipy.sparse._csr.csr_array", "numpy.ndarray"))
    result = system_lines("linear.create_linear_system", ref.dataset, ref.table, outcome)
    return {line.check: line for line in result.lines}


def test_the_course_system_passes_every_block(ref):
    lines = run(ref, *course_system(ref))
    assert [line.verdict for line in lines.values()] == ["pass"] * 4


def test_observations_whitened_with_sigma_odom_name_the_factor(ref):
    d = ref.dataset
    lines = run(ref, *course_system(ref, obs_sigma=d.sigma_odom))
    line = lines["observation blocks vs GTSAM"]
    assert line.verdict == "fail"
    ratio = np.trace(d.sigma_landmark) / np.trace(d.sigma_odom)
    expected = (
        f"observation rows whitened with Σ_odom instead of Σ_landmark (AᵀA off by a factor "
        f"{ratio:.3g} = tr Σ_landmark / tr Σ_odom)"
    )
    assert any(expected in text for text in line.diagnosis), line.diagnosis
    assert lines["odometry blocks vs GTSAM"].verdict == "pass"


def test_observations_two_rows_late_overwrite_nothing_and_leave_rows_zero(ref):
    lines = run(ref, *course_system(ref, odom_rows_shift=0))
    assert lines["observation blocks vs GTSAM"].verdict == "pass"
    A, b = course_system(ref, odom_rows_shift=-1)
    lines = run(ref, A, b)
    text = " ".join(lines["observation blocks vs GTSAM"].diagnosis)
    assert "row offset off by 1 measurement(s)" in text
    assert "left zero" in text
    assert "overwritten by another measurement" in " ".join(
        lines["odometry blocks vs GTSAM"].diagnosis
    )


def test_opposite_b_is_a_sign_flip(ref):
    lines = run(ref, *course_system(ref, flip_obs_b=True))
    (text,) = lines["observation blocks vs GTSAM"].diagnosis
    assert text.startswith("sign flip: AᵀA matches but Aᵀb has the opposite sign")


def test_wrong_shape_is_explained(ref):
    A, b = course_system(ref)
    lines = run(ref, sp.csr_array(A)[2:], b[2:])
    line = lines["shape of (A, b)"]
    assert line.verdict == "fail"
    assert "2 rows short: the prior rows (0–1) are missing" in line.diagnosis


def test_pose_and_landmark_indices_swapped(ref):
    lines = run(ref, *course_system(ref, swap_indices=True))
    line = lines["observation blocks vs GTSAM"]
    assert line.verdict == "fail"
    swapped = int(
        np.sum(
            (ref.table.kind == "observation")
            & (ref.table.pose_id < ref.dataset.n_landmarks)
            & (ref.table.pose_id != ref.table.other_id)
        )
    )
    expected = (
        "wrong column: pose and landmark indices swapped (pose columns from j, landmark "
        f"columns from i); {swapped} observation block(s)"
    )
    assert any(text.startswith(expected) for text in line.diagnosis), line.diagnosis


def _diagnosis(line) -> str:
    assert line.verdict == "fail", line
    return " ".join(line.diagnosis)


def test_a_and_b_whitened_with_different_covariances_are_named(ref):
    d = ref.dataset
    lines = run(
        ref,
        *course_system(
            ref,
            odom_W=sqrt_information(d.sigma_landmark),
            odom_W_b=sqrt_information(d.sigma_odom),
        ),
    )
    text = _diagnosis(lines["odometry blocks vs GTSAM"])
    assert text.startswith(
        "A and b whitened differently: odometry rows of A whitened with Σ_landmark^(-1/2), "
        "b with Σ_odom^(-1/2)"
    ), text
    assert "reproduced to" in text


def test_diagonal_only_whitening_is_named_on_a_correlated_covariance(ref):
    d = ref.dataset
    W = sqrt_information(d.sigma_odom)
    assert abs(W[0, 1]) > 1e-3 * abs(W[0, 0]), "the dataset must have a correlated Σ_odom"
    lines = run(ref, *course_system(ref, odom_W=np.diag(np.diag(W)), odom_W_b=np.diag(np.diag(W))))
    text = _diagnosis(lines["odometry blocks vs GTSAM"])
    assert "whitened with only the diagonal of Σ_odom^(-1/2)" in text, text
    assert "structure: a failing odometry block holds 4 non-zero(s)" in text, text


def test_cholesky_factor_used_untransposed_is_named(ref):
    C = np.linalg.cholesky(np.linalg.inv(ref.dataset.sigma_odom))
    lines = run(ref, *course_system(ref, odom_W=C, odom_W_b=C))
    assert "cholesky(Σ_odom⁻¹) untransposed" in _diagnosis(lines["odometry blocks vs GTSAM"])


@pytest.mark.parametrize("root", ["cholesky", "cholesky_of_information", "rotated"])
def test_every_valid_square_root_passes(ref, root):
    sigma = ref.dataset.sigma_odom
    if root == "cholesky":
        W = np.linalg.inv(np.linalg.cholesky(sigma))
    elif root == "cholesky_of_information":
        W = np.linalg.cholesky(np.linalg.inv(sigma)).T
    else:
        c, s = np.cos(0.7), np.sin(0.7)
        W = np.array([[c, -s], [s, c]]) @ sqrt_information(sigma)
    lines = run(ref, *course_system(ref, odom_W=W))
    assert [line.verdict for line in lines.values()] == ["pass"] * 4


def test_one_entry_sign_flip_is_named(ref):
    lines = run(ref, *course_system(ref, obs_entry_flip=(1, 2)))
    text = _diagnosis(lines["observation blocks vs GTSAM"])
    assert "sign flip of one entry: A[1, 2] of every observation block" in text, text


@pytest.mark.parametrize("scale", [100.0, 1e-3])
def test_any_spd_prior_weight_passes_with_a_note(ref, scale):
    lines = run(ref, *course_system(ref, prior_W=scale * np.eye(2)))
    line = lines["prior rows 0–1"]
    assert line.verdict == "pass", line
    assert any(f"prior weight {scale:.4g}·I, not I" in d for d in line.diagnosis), line
    assert any("only the marginal covariances differ" in d for d in line.diagnosis)
    P = np.array([[2.0, 0.5], [0.0, 3.0]])
    lines = run(ref, *course_system(ref, prior_W=P))
    assert lines["prior rows 0–1"].verdict == "pass"
    assert "prior weight P with PᵀP" in " ".join(lines["prior rows 0–1"].diagnosis)


def test_a_singular_prior_weight_fails_and_says_so(ref):
    lines = run(ref, *course_system(ref, prior_W=np.array([[1.0, 0.0], [0.0, 0.0]])))
    assert "the prior's weight is singular" in _diagnosis(lines["prior rows 0–1"])


def test_an_unrecognised_mistake_says_what_was_tried(ref):
    rng = np.random.default_rng(3)
    lines = run(ref, *course_system(ref, odom_W=rng.normal(size=(2, 2))))
    text = _diagnosis(lines["odometry blocks vs GTSAM"])
    assert "differ in a way no diagnosis recognises" in text, text
    for family in ("whitening (A, b)", "sign flip", "row offset", "wrong column"):
        assert family in text, text
    assert "closest:" in text, text
