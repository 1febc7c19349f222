"""native.solvers.fixed_pattern: a CSC pattern checked once, refilled without copies."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse

from native.solvers.fixed_pattern import csc_template, on_template


def _pattern() -> tuple[np.ndarray, np.ndarray, int]:
    """The lower triangle of a 3 x 3 tridiagonal matrix: (indices, indptr, n)."""
    return np.array([0, 1, 1, 2, 2], dtype=np.int32), np.array([0, 2, 4, 5], dtype=np.int32), 3


def test_template_holds_no_data_memory() -> None:
    indices, indptr, n = _pattern()
    template = csc_template(indices, indptr, n)
    assert template.shape == (n, n)
    assert template.data.strides == (0,)  # one shared zero, not nnz of them
    assert not template.data.flags.writeable
    np.testing.assert_array_equal(template.indices, indices)


def test_on_template_shares_the_index_arrays_and_holds_the_data() -> None:
    indices, indptr, n = _pattern()
    template = csc_template(indices, indptr, n)
    data = np.array([4.0, -1.0, 4.0, -1.0, 4.0])
    matrix = on_template(template, data)
    assert matrix.indices is template.indices
    assert matrix.indptr is template.indptr
    assert matrix.data is data
    expected = scipy.sparse.csc_array((data, indices, indptr), shape=(n, n)).toarray()
    np.testing.assert_array_equal(matrix.toarray(), expected)
    other = on_template(template, 2.0 * data)  # a second iteration's values
    np.testing.assert_array_equal(matrix.toarray(), expected)  # the first is untouched
    np.testing.assert_array_equal(other.toarray(), 2.0 * expected)


def test_unsorted_rows_are_refused_once() -> None:
    indices, indptr, n = _pattern()
    with pytest.raises(AssertionError):
        csc_template(indices[[1, 0, 2, 3, 4]], indptr, n)
