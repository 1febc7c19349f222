"""Least-squares solvers of the course API (a reference implementation for slam-xcheck's tests).

Each ``solve_<method>(A, b)`` returns ``(x, factor)`` with ``x`` minimizing ``||A x - b||``.
"""

import numpy as np
from scipy.sparse import csc_matrix, csr_matrix
from scipy.sparse.linalg import splu, spsolve, spsolve_triangular
from sparseqr import permutation_vector_to_matrix, rz


def solve_default(A, b):
    x = spsolve(csc_matrix(A.T @ A), A.T @ b)
    return x, None


def solve_pinv(A, b):
    AtA = (A.T @ A).toarray()
    x = np.linalg.pinv(AtA) @ (A.T @ b)
    return x, None


def solve_lu(A, b):
    lu = splu(csc_matrix(A.T @ A), permc_spec="NATURAL")
    x = lu.solve(A.T @ b)
    return x, lu.U


def solve_lu_colamd(A, b):
    lu = splu(csc_matrix(A.T @ A), permc_spec="COLAMD")
    x = lu.solve(A.T @ b)
    return x, lu.U


def solve_qr(A, b):
    z, R, _E, _rank = rz(A, b, permc_spec="NATURAL")
    x = spsolve_triangular(csr_matrix(R), np.asarray(z).reshape(-1), lower=False)
    return x, R


def solve_qr_colamd(A, b):
    z, R, E, _rank = rz(A, b, permc_spec="COLAMD")
    y = spsolve_triangular(csr_matrix(R), np.asarray(z).reshape(-1), lower=False)
    x = permutation_vector_to_matrix(E) @ y
    return x, R


def solve(A, b, method="default"):
    """Solve ``A x ~= b`` by name; returns ``(x, factor_or_None)``."""
    fn_map = {
        "default": solve_default,
        "pinv": solve_pinv,
        "lu": solve_lu,
        "qr": solve_qr,
        "lu_colamd": solve_lu_colamd,
        "qr_colamd": solve_qr_colamd,
    }
    return fn_map[method](A, b)
