"""The sparseqr ``rz(..., permc_spec=...)`` compatibility shim and the worker's wire format."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from compare.homework.sandbox.child import protocol
from compare.homework.sandbox.child.shims import compat_rz

sparseqr = pytest.importorskip("sparseqr")

IDENTITY_RTOL = 1e-12
"""QR of a 40 x 12 matrix reproduces AᵀA to ~1e-15 relative."""


@pytest.fixture(scope="module")
def system() -> tuple[sp.csr_matrix, np.ndarray]:
    rng = np.random.default_rng(3)
    dense = rng.normal(size=(40, 12)) * (rng.random((40, 12)) < 0.3)
    dense[:12] += np.eye(12)
    return sp.csr_matrix(dense), rng.normal(size=40)


@pytest.fixture(scope="module")
def rz():
    return compat_rz(sparseqr.rz, sparseqr.lib)


@pytest.mark.parametrize("spelling", ["keyword", "positional"])
@pytest.mark.parametrize("permc_spec", ["NATURAL", "COLAMD"])
def test_permc_spec_gives_a_qr_of_the_permuted_matrix(rz, system, permc_spec, spelling):
    A, b = system
    if spelling == "keyword":
        z, R, E, rank = rz(A, b, permc_spec=permc_spec)
    else:
        z, R, E, rank = rz(A, b, None, permc_spec)
    N = A.shape[1]
    assert z.shape == (N, 1)  # the fork's (N, 1), not (N,)
    assert rank == N
    R = sp.csr_array(R).toarray()
    np.testing.assert_allclose(np.tril(R, -1), 0.0, atol=0)
    AE = A.toarray()[:, E]
    np.testing.assert_allclose(R.T @ R, AE.T @ AE, rtol=IDENTITY_RTOL, atol=1e-12)
    # z = Qᵀ b, so R x' = z solves the least-squares problem in the permuted unknowns.
    x = np.zeros(N)
    x[E] = np.linalg.solve(R, z[:, 0])
    np.testing.assert_allclose(x, np.linalg.lstsq(A.toarray(), b, rcond=None)[0], rtol=1e-10)
    if permc_spec == "NATURAL":
        np.testing.assert_array_equal(E, np.arange(N))


def test_no_ordering_is_the_forks_natural_default(rz, system):
    A, b = system
    *_, E, _ = rz(A, b)
    np.testing.assert_array_equal(E, np.arange(A.shape[1]))


def test_pypi_ordering_passes_through(rz, system):
    A, b = system
    z1, R1, E1, _ = rz(A, b, ordering=sparseqr.lib.SPQR_ORDERING_COLAMD)
    z2, R2, E2, _ = sparseqr.rz(A, b, ordering=sparseqr.lib.SPQR_ORDERING_COLAMD)
    np.testing.assert_array_equal(E1, E2)
    np.testing.assert_allclose(sp.csr_array(R1).toarray(), sp.csr_array(R2).toarray())
    np.testing.assert_allclose(z1.reshape(-1), np.asarray(z2).reshape(-1))


def test_bad_spellings_are_one_line_errors(rz, system):
    A, b = system
    with pytest.raises(ValueError, match="unknown permc_spec 'MMD'"):
        rz(A, b, permc_spec="MMD")
    with pytest.raises(TypeError, match="both permc_spec and ordering"):
        rz(A, b, permc_spec="COLAMD", ordering=2)
    with pytest.raises(TypeError, match="unexpected keyword argument 'order'"):
        rz(A, b, order=2)


def test_wire_format_round_trip_without_pickle(tmp_path):
    lu = sp.linalg.splu(sp.csc_matrix(np.array([[1.0, 5.0], [5.0, 100.0]])))
    value = (sp.csr_matrix(np.eye(3)), np.arange(4.0), None, 2.5, lu, object())
    arrays: dict[str, np.ndarray] = {}
    meta = protocol.encode(value, arrays, "v")
    path = tmp_path / "out.npz"
    np.savez(path, **arrays)
    with np.load(path, allow_pickle=False) as npz:
        decoded = protocol.decode(meta, {k: npz[k] for k in npz.files})
    A, x, none, scalar, parts, opaque = decoded
    np.testing.assert_allclose(A.toarray(), np.eye(3))
    np.testing.assert_allclose(x, np.arange(4.0))
    assert none is None
    assert scalar == 2.5
    assert isinstance(parts, protocol.SuperLUParts)
    np.testing.assert_array_equal(parts.perm_r, lu.perm_r)
    assert isinstance(opaque, protocol.Opaque)
    assert protocol.types_of(meta)[0] == "scipy.sparse._csr.csr_matrix"


def test_large_dense_arrays_travel_as_their_nonzeros():
    dense = np.zeros((2000, 600))
    dense[3, 7] = 1.5
    arrays: dict[str, np.ndarray] = {}
    meta = protocol.encode(dense, arrays, "v")
    assert meta["kind"] == "sparse"
    assert meta["type"] == "numpy.ndarray"
    np.testing.assert_allclose(protocol.decode(meta, arrays).toarray(), dense)
