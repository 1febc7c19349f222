"""``slam-xcheck compare --batch``: a sweep spec expanded by `native.simulate` on a real
2-worker LocalCluster, a folder with a corrupt file, a glob; skip on re-run; bad input."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from helpers import assert_one_line_error, run_cli

from compare import compare_dataset
from compare.batch import BatchError, expand_source
from native.schema.dataset import save
from native.simulate import SimulationConfig, simulate

SPEC = """\
seeds = [3, 4]
[base]
model = "linear"
n_poses = 12
n_landmarks = 5
area = [4.0, 4.0]
step_length = 0.4
sensor_radius = 3.0
[grid]
sigma_odom = [[[1e-4, 0], [0, 1e-4]], [[1e-3, 2e-4], [2e-4, 1e-3]]]
"""
QUICK = ["--methods", "default", "qr", "--marginals", "0", "--quiet"]


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """One sweep of 2 covariances × 2 seeds on 2 workers: (spec, out, code, stdout)."""
    from compare.cli import main

    root = tmp_path_factory.mktemp("sweep")
    spec = root / "sweep.toml"
    spec.write_text(SPEC)
    out = root / "out"
    code = main(["compare", "--batch", str(spec), "--report", str(out), "--jobs", "2", *QUICK])
    return spec, out, code


def _rows(out):
    document = json.loads((out / "summary.json").read_text())
    assert document["schema"] == "slam-xcheck.compare-batch/1"
    return document["rows"]


def test_sweep_expands_parameters_times_seeds(tmp_path):
    spec = tmp_path / "sweep.toml"
    spec.write_text(SPEC)
    items = expand_source(str(spec))
    assert [i.name for i in items] == ["sweep-000", "sweep-001", "sweep-002", "sweep-003"]
    assert [i.parameters["seed"] for i in items] == [3, 4, 3, 4]
    assert items[2].simulation.sigma_odom == ((1e-3, 2e-4), (2e-4, 1e-3))
    assert items[0].simulation.n_poses == 12


@pytest.mark.slow
def test_sweep_rows_match_compare_dataset_on_the_same_simulation(sweep):
    spec, out, code = sweep
    assert code == 0
    rows = _rows(out)
    assert [r["verdict"] for r in rows] == ["agree"] * 4
    item = expand_source(str(spec))[3]
    comparison = compare_dataset(
        simulate(item.simulation), methods=("default", "qr"), marginal_variables=None
    )
    cells = comparison.matrix.cells
    worst = max(max(a.pose_shape.max_abs, a.landmark_shape.max_abs) for a in cells)
    assert comparison.matrix.passed
    # Both are rounding noise of the same solves: equal to within the shape tolerance.
    np.testing.assert_allclose(rows[3]["worst_shape"], worst, atol=1e-9)
    assert rows[3]["model"] == "linear"
    assert rows[3]["parameters"] == {"sigma_odom": [[1e-3, 2e-4], [2e-4, 1e-3]], "seed": 4}
    for r in rows:
        assert (out / r["report"]).is_file()
        assert (out / "reports" / r["dataset"] / "comparison.json").is_file()
    report = (out / "report.md").read_text()
    assert "[sweep-003](reports/sweep-003/report.md)" in report
    assert "sweep-003" in (out / "summary.csv").read_text()


@pytest.mark.slow
def test_second_sweep_run_skips_everything(sweep, capsys):
    spec, out, _ = sweep
    before = _rows(out)
    code, printed, _ = run_cli(capsys, "compare", "--batch", spec, "--report", out, *QUICK)
    assert code == 0
    assert "(0 compared, 4 unchanged and skipped" in printed
    assert _rows(out) == before


@pytest.mark.slow
def test_folder_with_a_corrupt_file_costs_one_row(tmp_path, capsys):
    folder = tmp_path / "datasets"
    folder.mkdir()
    config = SimulationConfig(n_poses=10, n_landmarks=4, area=(4.0, 4.0), step_length=0.4)
    config = dataclasses.replace(config, sensor_radius=3.0)
    save(simulate(config), folder / "good.npz")
    (folder / "broken.npz").write_text("not a zip")
    out = tmp_path / "out"
    code, printed, err = run_cli(
        capsys, "compare", "--batch", folder, "--report", out, "--jobs", 1, *QUICK
    )
    assert code == 1, err
    rows = {r["dataset"]: r for r in _rows(out)}
    assert rows["good"]["verdict"] == "agree"
    assert rows["broken"]["verdict"] == "error"
    assert "broken.npz: not an .npz file" in rows["broken"]["error"]
    code, printed, _ = run_cli(
        capsys, "compare", "--batch", f"{folder}/g*.npz", "--report", tmp_path / "glob", *QUICK
    )
    assert code == 0
    assert "1 dataset(s): everything agrees" in printed


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("[grid]\nn_poses = []\n", "[grid] n_poses must be a non-empty list"),
        ("[base]\nposes = 3\n", "[base] has unknown field(s) poses"),
        ("[grid]\nn_poses = [0]\n", "sweep-000 {'n_poses': 0, 'seed': 0}: n_poses must be"),
        ("seeds = [1\n", "not valid TOML"),
        ("sweeps = 3\n", "unknown key(s) sweeps"),
    ],
)
def test_bad_sweep_specs_are_one_line_errors(tmp_path, capsys, spec, message):
    path = tmp_path / "sweep.toml"
    path.write_text(spec)
    with pytest.raises(BatchError):
        expand_source(str(path))
    code, _, err = run_cli(capsys, "compare", "--batch", path, "--report", tmp_path / "o")
    assert_one_line_error(code, err, message)


def test_empty_sources_and_mixed_arguments_are_refused(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    code, _, err = run_cli(capsys, "compare", "--batch", empty, "--report", tmp_path / "o")
    assert_one_line_error(code, err, "no .npz files in the folder")
    code, _, err = run_cli(capsys, "compare", "--batch", f"{empty}/*.npz")
    assert_one_line_error(code, err, "no file matches")
    code, _, err = run_cli(capsys, "compare", "x.npz", "--batch", empty)
    assert_one_line_error(code, err, "not both")
