"""A sparsity pattern fixed for a run, refilled with every iteration's values.

Both models assemble ``A^T A`` on a pattern computed once (the course's
`native.course.structure`, the pose graph's `native.pose_graph.normal_equations`) and hand a
new data array to the solvers at every Gauss-Newton or LM iteration. scipy checks a CSC
array's format and index dtypes whenever one is constructed; `csc_template` has it check the
pattern once, and `on_template` makes each iteration's matrix a shallow copy that shares the
template's index arrays and holds only the new data.
"""

from __future__ import annotations

import copy

import numpy as np
import scipy.sparse


def csc_template(indices: np.ndarray, indptr: np.ndarray, n: int) -> scipy.sparse.csc_array:
    """An (n, n) CSC pattern (``indices`` sorted within each column) checked once by scipy,
    for `on_template`; its own data is a read-only zero-stride view, holding no memory."""
    template = scipy.sparse.csc_array((np.zeros(indices.size), indices, indptr), shape=(n, n))
    assert template.has_sorted_indices  # checked once here; the copies keep the flag
    template.data = np.broadcast_to(np.float64(0.0), (indices.size,))
    return template


def on_template(template: scipy.sparse.csc_array, data: np.ndarray) -> scipy.sparse.csc_array:
    """``template``'s pattern holding ``data`` (nnz,): a shallow copy sharing its index
    arrays (never written to), so that scipy's format and index-dtype checks, done once on
    the template, are not repeated for every iteration's values."""
    matrix = copy.copy(template)
    matrix.data = data
    return matrix
