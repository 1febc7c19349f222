"""The triangular factor of an eliminated graph as a scipy sparse matrix.

GTSAM's elimination leaves a Bayes tree (multifrontal) or Bayes net (sequential) of
Gaussian conditionals, each ``[R S]``: ``R`` upper-triangular over its frontal variables,
``S`` over its parents (variables eliminated later). Stacked with every variable's rows
and columns at its place in the elimination ordering they form one upper-triangular
matrix with::

    Rᵀ R = Pᵀ (AᵀA) P          P: the ordering's column permutation (θ columns included)

the identity `compare` and `homework` check factors by. The columns are GTSAM's scalar
variables in elimination order; `factor_columns` maps each to its native state column
(-1 for a Pose2 heading θ).
"""

from __future__ import annotations

from collections.abc import Iterator

import gtsam
import numpy as np
import scipy.sparse

from native.schema import Dataset


def variable_dims(dataset: Dataset) -> np.ndarray:
    """Tangent dimension of each key, int64 (n_poses + n_landmarks,): 3 for bearing-range
    poses (x, y, θ), 2 otherwise."""
    pose_dim = 3 if dataset.model == "bearing_range" else 2
    return np.concatenate(
        [np.full(dataset.n_poses, pose_dim), np.full(dataset.n_landmarks, 2)]
    ).astype(np.int64)


def factor_columns(dataset: Dataset, ordering: gtsam.Ordering) -> np.ndarray:
    """Native state column of each factor column (elimination order), -1 for θ; int64."""
    dims = variable_dims(dataset)
    keys = np.array([ordering.at(k) for k in range(ordering.size())], dtype=np.int64)
    out = np.full(int(dims[keys].sum()), -1, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(dims[keys])[:-1]])
    out[starts] = 2 * keys
    out[starts + 1] = 2 * keys + 1
    return out


def triangular_factor(
    dataset: Dataset,
    bayes: gtsam.GaussianBayesTree | gtsam.GaussianBayesNet,
    ordering: gtsam.Ordering,
) -> scipy.sparse.csr_array:
    """Upper-triangular factor ``R`` of an elimination, rows/columns in elimination order.

    Parameters
    ----------
    dataset : Dataset
        For the variables' dimensions.
    bayes : gtsam.GaussianBayesTree or gtsam.GaussianBayesNet
        Result of eliminating the linearized graph with ``ordering``.
    ordering : gtsam.Ordering

    Returns
    -------
    scipy.sparse.csr_array, shape (n, n)
        ``n = Σ dims`` (2 per variable; 3 per bearing-range pose). Explicit zeros inside
        the dense conditional blocks are dropped.
    """
    dims = variable_dims(dataset)
    keys = np.array([ordering.at(k) for k in range(ordering.size())], dtype=np.int64)
    offset = np.zeros(dims.size, dtype=np.int64)
    offset[keys] = np.concatenate([[0], np.cumsum(dims[keys])[:-1]])
    n = int(dims.sum())
    rows, cols, vals = [], [], []
    for conditional in _conditionals(bayes):
        frontal = conditional.R()
        block = np.hstack([frontal, conditional.S()])
        ckeys = np.asarray(conditional.keys(), dtype=np.int64)
        width = dims[ckeys]
        local = np.arange(block.shape[1]) - np.repeat(np.cumsum(width) - width, width)
        col_index = np.repeat(offset[ckeys], width) + local
        r, c = np.nonzero(block)
        rows.append(col_index[r])  # frontal rows sit at their variables' columns
        cols.append(col_index[c])
        vals.append(block[r, c])
    factor = scipy.sparse.coo_array(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    ).tocsr()
    if scipy.sparse.tril(factor, k=-1).nnz:
        raise AssertionError("GTSAM's conditionals do not stack to an upper-triangular factor")
    return factor


def _conditionals(
    bayes: gtsam.GaussianBayesTree | gtsam.GaussianBayesNet,
) -> Iterator[gtsam.GaussianConditional]:
    if isinstance(bayes, gtsam.GaussianBayesNet):
        for k in range(bayes.size()):
            yield bayes.at(k)
        return
    stack = list(bayes.roots())
    while stack:
        clique = stack.pop()
        yield clique.conditional()
        stack.extend(clique[k] for k in range(clique.nrChildren()))
