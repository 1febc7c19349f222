"""A batch computes each dataset's reference once and every worker adopts it."""

from __future__ import annotations

import pickle

import numpy as np

from compare.batch.grading import warm_references
from compare.homework.checks.linear import coverage_dataset
from compare.homework.reference import Reference


def test_warmed_references_travel_and_are_adopted():
    datasets = [coverage_dataset("linear"), coverage_dataset("bearing_range")]
    warmed = warm_references(datasets)
    assert all("solution" in ref.__dict__ and "table" in ref.__dict__ for ref in warmed)
    shipped, refs = pickle.loads(pickle.dumps((tuple(datasets), warmed)))
    assert all("judge" not in ref.__dict__ for ref in refs)  # rebuilt where it is used
    assert all("solution" in ref.__dict__ for ref in refs)
    Reference.adopt(refs)
    for ref, original in zip(refs, warmed, strict=True):
        assert Reference.of(ref.dataset) is ref
        # The very numbers computed once (a copy, not a second solve).
        np.testing.assert_array_equal(ref.solution.trajectory, original.solution.trajectory)
    assert shipped[0] is refs[0].dataset  # one pickle keeps the identity
    alone = pickle.loads(pickle.dumps(datasets[0]))  # shipped apart: found by object only,
    assert Reference.of(alone) is not refs[0]  # hence workers use the references' datasets
