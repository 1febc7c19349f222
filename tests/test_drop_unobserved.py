"""``--drop-unobserved``: what was dropped is named, and the file-to-result landmark mapping
is printed and written to the JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import npz_arrays, run_cli, tiny_dataset, write_npz

from native.schema.dataset import load


@pytest.fixture
def unobserved(tmp_path: Path) -> Path:
    """A linear dataset whose file landmarks 0 and 5 no observation sees (1-4 become 0-3)."""
    arrays = npz_arrays(tiny_dataset("linear", np.random.default_rng(7), n_landmarks=4))
    arrays["gt_landmarks"] = np.vstack([[[9.0, 9.0]], arrays["gt_landmarks"], [[1.0, 2.0]]])
    arrays["observations"][:, 1] += 1
    return write_npz(tmp_path / "2d_linear_unobserved.npz", arrays)


def test_dataset_names_the_dropped_landmarks_and_the_mapping(unobserved: Path) -> None:
    dataset = load(unobserved, drop_unobserved=True)
    np.testing.assert_array_equal(dataset.dropped_landmarks, [0, 5])
    assert dataset.landmark_mapping() == {"landmark_ids": [1, 2, 3, 4], "dropped_landmarks": [0, 5]}
    note = dataset.dropping_note()
    assert "dropped 2 unobserved landmark(s) (file indices 0, 5)" in note
    assert "file->result 1->0, 2->1, 3->2, 4->3" in note
    assert note in dataset.summary()
    assert dataset.summary().count(dataset.name) == 1


def test_nothing_dropped_says_nothing(unobserved: Path, tmp_path: Path) -> None:
    arrays = npz_arrays(tiny_dataset("linear", np.random.default_rng(7)))
    dataset = load(write_npz(tmp_path / "2d_linear_full.npz", arrays), drop_unobserved=True)
    assert dataset.dropped_landmarks.size == 0
    assert dataset.dropping_note() == ""
    assert "dropped" not in dataset.summary()


def test_only_the_last_landmark_dropped_keeps_the_indices(tmp_path: Path) -> None:
    arrays = npz_arrays(tiny_dataset("linear", np.random.default_rng(7), n_landmarks=4))
    arrays["gt_landmarks"] = np.vstack([arrays["gt_landmarks"], [[1.0, 2.0]]])
    dataset = load(write_npz(tmp_path / "2d_linear_last.npz", arrays), drop_unobserved=True)
    assert "(file indices 4); the others keep their indices" in dataset.dropping_note()


def test_solve_prints_and_writes_the_mapping(capsys, unobserved: Path, tmp_path: Path) -> None:
    out = tmp_path / "solve.json"
    code, printed, err = run_cli(
        capsys, "solve", unobserved, "--method", "default", "--drop-unobserved", "--json", out
    )
    assert code == 0, err
    assert "dropped 2 unobserved landmark(s) (file indices 0, 5)" in printed
    document = json.loads(out.read_text())
    assert document["dataset"]["landmark_ids"] == [1, 2, 3, 4]
    assert document["dataset"]["dropped_landmarks"] == [0, 5]
    assert len(document["results"][0]["landmarks"]) == 4
