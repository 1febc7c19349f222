"""native.solvers.spqr: SuiteSparseQR with bulk copies, against the factorization identities and
`sparseqr.rz` on the same input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse

from native.solvers.spqr import qr_rz

sparseqr = pytest.importorskip("sparseqr", reason="SuiteSparseQR bindings not installed")


def _problem(seed: int = 0) -> tuple[scipy.sparse.csr_array, np.ndarray]:
    """A tall, banded, full-rank sparse matrix (the shape of a SLAM system) and a rhs."""
    rng = np.random.default_rng(seed)
    n, m = 60, 200
    rows, cols, values = [], [], []
    for i in range(m):
        j = i % n
        for k in (j, (j + 1) % n, (j + 7) % n):
            rows.append(i)
            cols.append(k)
            values.append(rng.normal())
    A = scipy.sparse.csr_array((values, (rows, cols)), shape=(m, n))
    A = scipy.sparse.csr_array(scipy.sparse.vstack([A, scipy.sparse.eye_array(n)]))
    return A, rng.normal(size=A.shape[0])


@pytest.mark.parametrize("ordering", ["COLAMD", "DEFAULT", "NATURAL"])
def test_r_and_z_satisfy_the_normal_equations(ordering: str) -> None:
    A, b = _problem()
    z, R, E, rank = qr_rz(A, b, ordering)
    n = A.shape[1]
    assert rank == n
    assert z.shape == (n,)
    assert R.shape == (n, n)
    assert scipy.sparse.tril(R, k=-1).nnz == 0
    AE = A[:, E] if E is not None else A
    np.testing.assert_allclose((R.T @ R).toarray(), (AE.T @ AE).toarray(), atol=1e-12)
    np.testing.assert_allclose(R.T @ z, AE.T @ b, atol=1e-12)  # R^T Q^T b = (AE)^T b


def test_same_factorization_as_sparseqr_rz() -> None:
    A, b = _problem(1)
    ordering = sparseqr.lib.SPQR_ORDERING_COLAMD
    z_ref, R_ref, E_ref, rank_ref = sparseqr.rz(scipy.sparse.coo_matrix(A), b, ordering=ordering)
    z, R, E, rank = qr_rz(A, b, "COLAMD")
    assert rank == rank_ref
    assert E is not None
    np.testing.assert_array_equal(E, E_ref)
    np.testing.assert_allclose(z, np.ravel(z_ref), rtol=1e-13, atol=1e-13)
    R_ref = scipy.sparse.csr_array(R_ref)
    assert (R != 0).sum() == (R_ref != 0).sum()
    np.testing.assert_allclose(R.toarray(), R_ref.toarray(), rtol=1e-13, atol=1e-13)


def test_fixed_ordering_has_no_permutation() -> None:
    A, b = _problem(2)
    _, _, E, _ = qr_rz(A, b, "FIXED")
    assert E is None


def test_rank_deficiency_is_reported() -> None:
    A, b = _problem(3)
    empty = scipy.sparse.csr_array((A.shape[0], 1))  # an unobserved variable
    A = scipy.sparse.csr_array(scipy.sparse.hstack([A, empty]))
    _, _, _, rank = qr_rz(A, b, "COLAMD")
    assert rank == A.shape[1] - 1


def test_rhs_of_the_wrong_length_is_refused() -> None:
    A, b = _problem()
    with pytest.raises(ValueError, match="entries for the 260 rows"):
        qr_rz(A, b[:-1])


def test_unknown_ordering_is_refused() -> None:
    A, b = _problem()
    with pytest.raises(ValueError, match="unknown SPQR ordering 'colamd'"):
        qr_rz(A, b, "colamd")
