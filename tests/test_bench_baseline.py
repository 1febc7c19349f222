"""``slam-xcheck bench --baseline FILE``: rows matched to an earlier bench document, ratios
equal to the medians they come from, bad baselines refused in one line before any timing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from compare.bench.baseline import (
    BaselineError,
    baseline_ratios,
    baseline_text,
    load_baseline,
)
from compare.cli import main
from native import save
from native.simulate import SimulationConfig, simulate


def _document(medians: dict[tuple[str, str], float], e2e: float | None = None) -> dict:
    rows = {"native": [], "gtsam": []}
    for (backend, method), median in medians.items():
        rows[backend].append({"backend": backend, "method": method, "time": {"median": median}})
    rows["native"].append({"backend": "native", "method": "pinv", "time": None})  # skipped
    dataset = {"name": "d", **rows, "end_to_end": []}
    if e2e is not None:
        dataset["end_to_end"] = [
            {"backend": "native", "method": "cholmod", "time": {"median": e2e}}
        ]
    return {"schema": "slam-xcheck.bench/1", "datasets": [dataset]}


def test_ratios_match_rows_by_dataset_backend_and_method() -> None:
    now = _document({("native", "cholmod"): 0.002, ("gtsam", "gn/colamd"): 0.03}, e2e=0.01)
    then = _document({("native", "cholmod"): 0.004, ("native", "lu"): 1.0}, e2e=0.02)
    ratios = baseline_ratios(now, then)
    assert [(r.kind, r.method) for r in ratios] == [
        ("native", "cholmod"),
        ("end_to_end", "cholmod"),
    ]
    assert ratios[0].ratio == pytest.approx(0.5, rel=1e-12)
    assert ratios[1].ratio == pytest.approx(0.5, rel=1e-12)
    text = baseline_text(ratios, Path("base.json"))
    assert "e2e native" in text
    assert text.count("0.50") == 2, text


def test_no_common_rows_says_so() -> None:
    now = _document({("native", "cholmod"): 0.002})
    then = {"schema": "slam-xcheck.bench/1", "datasets": [{"name": "other", "native": []}]}
    assert baseline_ratios(now, then) == []
    assert "no row in common" in baseline_text([], Path("b.json"))


@pytest.mark.parametrize(
    ("content", "message"),
    [(None, "cannot read"), ("{not json", "not JSON"), ('{"schema": "x"}', "not a bench document")],
)
def test_bad_baselines_are_refused(tmp_path: Path, content: str | None, message: str) -> None:
    path = tmp_path / "base.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(BaselineError, match=message):
        load_baseline(path)


def test_cli_prints_ratios_against_its_own_earlier_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = save(
        simulate(SimulationConfig(n_poses=20, n_landmarks=5, seed=4, name="tiny_base")),
        tmp_path / "tiny_base.npz",
    )
    first = tmp_path / "first.json"
    argv = ["bench", str(data), "--repeats", "1", "--warmup", "0", "--quiet"]
    argv += ["--methods", "lu_colamd", "--gtsam", "colamd"]
    assert main([*argv, "--json", str(first)]) == 0
    capsys.readouterr()
    second = tmp_path / "second.json"
    assert main([*argv, "--baseline", str(first), "--json", str(second)]) == 0
    out = capsys.readouterr().out
    assert f"against the baseline {first}" in out, out
    table = out.split(f"against the baseline {first}", 1)[1]  # the ratio table, not the report
    rows = [line for line in table.splitlines() if line.startswith("tiny_base ")]

    def timed(path: Path) -> set[tuple[str, str, str]]:
        (dataset,) = json.loads(path.read_text())["datasets"]
        return {
            (kind, r["backend"], r["method"])
            for kind in ("native", "gtsam", "end_to_end")
            for r in dataset[kind]
            if r.get("time")
        }

    # one row per row timed in both runs (the end-to-end "fastest" GTSAM configuration may
    # be another one in the second run: timing decides it)
    assert len(rows) == len(timed(first) & timed(second)) >= 3, out


def test_cli_bad_baseline_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = save(
        simulate(SimulationConfig(n_poses=20, n_landmarks=5, seed=4, name="tiny_base")),
        tmp_path / "tiny_base.npz",
    )
    code = main(["bench", str(data), "--quiet", "--baseline", str(tmp_path / "missing.json")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "cannot read the baseline" in err[0]


COMMITTED_BASELINE = Path(__file__).resolve().parents[1] / "compare/bench/baselines/course.json"
"""The bench document of the three course files that later changes are compared against."""


def test_committed_baseline_has_the_gauss_newton_and_end_to_end_rows() -> None:
    document = load_baseline(COMMITTED_BASELINE)
    assert {"cpu_model", "logical_cores", "load_average", "blas"} <= set(document["machine"])
    by_name = {d["name"]: d for d in document["datasets"]}
    assert set(by_name) == {"2d_nonlinear", "2d_linear", "2d_linear_loop"}
    gn = {r["method"]: r for r in by_name["2d_nonlinear"]["native"]}
    assert gn["cholmod"]["iterations"] > 1  # Gauss-Newton to convergence
    for dataset in by_name.values():
        e2e = {(r["backend"], r["method"]) for r in dataset["end_to_end"]}
        assert ("native", "cholmod") in e2e
        assert ("native", "lu_colamd") in e2e
        assert any(backend == "gtsam" for backend, _ in e2e)
    assert len(baseline_ratios(document, document)) > 3 * 9
