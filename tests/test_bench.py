"""`slam-xcheck bench`: timing tables, their JSON, the machine header, and the scaling ladder.

Timings themselves are not asserted (this is a shared 2-core machine); what is checked is
that everything documented is there and consistent: stats ordered, ratios equal to the
medians they come from, every method reaching the same cost, skip rules firing with a
reason, slopes recovering a known exponent, the ladder's children measuring real memory.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from compare.bench.machine import classify_blas, machine_info, pinned_blas_threads
from compare.bench.runner import BenchConfig, run_bench
from compare.bench.scaling import (
    TARGET_MEMORY_RATIO,
    TARGET_SPEEDUP,
    Problem,
    Run,
    ScalingConfig,
    ScalingReport,
    fit_slope,
    simulation_config,
    skip_reason,
)
from compare.cli import main
from native.schema.dataset import save
from native.simulate import SimulationConfig, simulate
from native.timing import TimingStats, measure

COST_RTOL = 1e-6
"""Every solver minimizes the same least-squares problem; on a tiny well-conditioned one
their costs agree to ~1e-10 relatively. 1e-6 leaves room for the normal equations' squared
condition number without letting a wrong solution through (it would differ by O(1))."""

SLOPE_ATOL = 1e-9
"""`fit_slope` on an exact power law is exact up to float rounding of the logs."""

SIZE_RTOL = 0.15
"""A rung's measurement count is near its target: n_poses is target / 10 and a pose sees at
most 9 landmarks (fewer at the area's edge), so the count falls a few percent short."""

DATASET_FIELDS = {
    "name", "path", "model", "n_poses", "n_landmarks", "n_observations", "n_measurements",
    "n_rows", "n_cols", "nnz_A", "nnz_information", "phases", "native", "gtsam", "fill_in",
    "end_to_end", "ratios", "notes",
}  # fmt: skip
METHOD_FIELDS = {
    "backend", "method", "ordering", "factor", "factor_nnz", "time", "phases", "iterations",
    "cost", "skipped",
}  # fmt: skip
STATS_FIELDS = {"median", "min", "max", "mean", "repeats", "samples"}
MACHINE_FIELDS = {
    "cpu_model", "logical_cores", "usable_cores", "memory_total_bytes", "load_average",
    "platform", "python", "versions", "blas", "blas_thread_limit", "environment",
}  # fmt: skip


@pytest.fixture(scope="module")
def tiny_linear(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 30-pose simulated linear dataset on disk."""
    dataset = simulate(SimulationConfig(n_poses=30, n_landmarks=6, seed=3, name="tiny_linear"))
    return save(dataset, tmp_path_factory.mktemp("bench") / "tiny_linear.npz")


@pytest.fixture(scope="module")
def tiny_nonlinear(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 30-pose simulated bearing-range dataset on disk."""
    config = SimulationConfig(
        model="bearing_range", n_poses=30, n_landmarks=6, seed=4, name="tiny_nonlinear"
    )
    return save(simulate(config), tmp_path_factory.mktemp("bench") / "tiny_nonlinear.npz")


# --------------------------------------------------------------------------------------
# Timing harness
# --------------------------------------------------------------------------------------


def test_timing_stats_of_known_samples() -> None:
    stats = TimingStats.of([3.0, 1.0, 2.0, 10.0])
    np.testing.assert_allclose(
        [stats.median, stats.min, stats.max, stats.mean], [2.5, 1.0, 10.0, 4.0], rtol=0, atol=0
    )
    assert stats.to_json_dict()["samples"] == [3.0, 1.0, 2.0, 10.0]
    with pytest.raises(ValueError, match="at least one"):
        TimingStats.of([])


def test_measure_runs_warmup_untimed_then_repeats() -> None:
    calls: list[int] = []
    stats, last = measure(lambda: calls.append(len(calls)) or len(calls), repeats=3, warmup=2)
    assert len(calls) == 5, calls
    assert len(stats.samples) == 3
    assert last == 5
    assert all(s >= 0 for s in stats.samples), stats.samples


# --------------------------------------------------------------------------------------
# Machine header
# --------------------------------------------------------------------------------------


def test_classify_blas_names_the_implementations() -> None:
    assert classify_blas("/usr/lib/x86_64-linux-gnu/blas/libblas.so.3.11.0") == (
        "reference BLAS (Netlib)"
    )
    assert classify_blas("/usr/lib/x86_64-linux-gnu/openblas-pthread/libblas.so.3") == "OpenBLAS"
    assert classify_blas("/opt/lib/libmkl_rt.so") == "Intel MKL"
    assert classify_blas("/usr/lib/x86_64-linux-gnu/blis-openmp/libblas.so.3") == "BLIS"


def test_machine_header_reports_versions_blas_and_the_pin() -> None:
    from threadpoolctl import threadpool_info

    with pinned_blas_threads(1) as limit:
        info = machine_info(limit)
        pinned = [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]
    assert limit == 1
    assert pinned, "threadpoolctl saw no BLAS library"
    assert set(pinned) == {1}, pinned
    data = info.to_json_dict()
    assert set(data) == MACHINE_FIELDS
    assert data["versions"]["numpy"] == np.__version__
    libraries = [b["library"] for b in data["blas"]]
    assert "numpy" in libraries, libraries
    assert any(lib.startswith("SuiteSparse") for lib in libraries), libraries
    assert "GTSAM" in libraries, libraries
    header = info.header()
    assert "BLAS threads: pinned to 1 thread(s)" in header, header
    assert all(line.startswith("# ") for line in header.splitlines()), header


# --------------------------------------------------------------------------------------
# bench on data files
# --------------------------------------------------------------------------------------


def test_bench_cli_json_has_documented_fields(tiny_linear: Path, tmp_path: Path) -> None:
    out, md = tmp_path / "bench.json", tmp_path / "bench.md"
    code = main(
        [
            "bench", str(tiny_linear), "--repeats", "1", "--warmup", "0", "--quiet",
            "--json", str(out), "--markdown", str(md),
        ]
    )  # fmt: skip
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["schema"] == "slam-xcheck.bench/1"
    assert set(doc["machine"]) == MACHINE_FIELDS
    assert doc["config"]["repeats"] == 1
    (d,) = doc["datasets"]
    assert set(d) == DATASET_FIELDS
    assert d["n_measurements"] == 29 + d["n_observations"]
    assert set(d["phases"]) >= {"load", "native_build", "gtsam_build", "gtsam_linearize"}
    for phase in d["phases"].values():
        assert set(phase) == STATS_FIELDS
        assert phase["min"] <= phase["median"] <= phase["max"], phase
    measured = [m for m in d["native"] + d["gtsam"] if m["skipped"] is None]
    assert {m["method"] for m in d["native"]} >= {"default", "lu", "lu_colamd", "lu_mmd"}
    assert len(d["gtsam"]) == 12, [m["method"] for m in d["gtsam"]]  # 3 orderings x 4 solvers
    for m in d["native"] + d["gtsam"]:
        assert set(m) == METHOD_FIELDS, m
    costs = np.array([m["cost"] for m in measured])
    np.testing.assert_allclose(costs, costs[0], rtol=COST_RTOL)
    fill = {(r["backend"], r["method"]): r for r in d["fill_in"]}
    assert ("native", "lu_colamd") in fill
    assert ("gtsam", "direct/metis/multifrontal_cholesky") in fill
    for r in d["fill_in"]:
        assert r["factor_nnz"] == next(
            m["factor_nnz"]
            for m in measured
            if (m["backend"], m["method"]) == (r["backend"], r["method"])
        )
    medians = {(e["backend"], e["method"]): e["time"]["median"] for e in d["end_to_end"]}
    assert d["ratios"], d["end_to_end"]
    for r in d["ratios"]:
        np.testing.assert_allclose(
            r["ratio"], medians["gtsam", r["gtsam"]] / medians["native", r["native"]], rtol=1e-12
        )
    assert any("MMD_AT_PLUS_A" in note for note in d["notes"]), d["notes"]
    text = md.read_text()
    assert "| method |" in text, text[:500]
    assert "fill-in" in text, text[:500]


def test_bench_bearing_range_times_gauss_newton_and_optimizers(tiny_nonlinear: Path) -> None:
    config = BenchConfig(
        repeats=1,
        warmup=0,
        methods=("lu_colamd", "lu_mmd"),
        gtsam_configs=("/metis/multifrontal_cholesky",),
    )
    report = run_bench([tiny_nonlinear], config)
    (d,) = report.datasets
    assert d.model == "bearing_range"
    assert [m.method for m in d.gtsam] == [
        "gn/metis/multifrontal_cholesky",
        "lm/metis/multifrontal_cholesky",
        "dogleg/metis/multifrontal_cholesky",
    ]
    for m in (*d.native, *d.gtsam):
        assert m.time is not None, m.skipped
        assert m.iterations is not None, m.method
        assert m.iterations >= 2, (m.method, m.iterations)
    costs = [m.cost for m in (*d.native, *d.gtsam)]
    np.testing.assert_allclose(costs, costs[0], rtol=COST_RTOL)
    table = report.course_table()
    assert "tiny_nonlinear: native (average of 1 runs)" in table, table
    assert "average time [s]" in table
    assert "gn/metis/multifrontal_cholesky" in table


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench"], "give one or more DATA files, or --scaling"),
        (["bench", "missing.npz"], "missing.npz: no such file"),
        (["bench", "x.npz", "--scaling"], "give no DATA with it"),
        (["bench", "--scaling", "--max-measurements", "10"], "no rung at or below 10"),
    ],
)
def test_bench_cli_bad_requests_are_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"slam-xcheck: error: {message}" or message in err, err
    assert len(err.splitlines()) == 1, err


def test_bench_cli_unknown_method(tiny_linear: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", str(tiny_linear), "--methods", "lu_fancy"]) == 2
    err = capsys.readouterr().err
    assert "unknown method(s) lu_fancy" in err, err
    assert "lu_colamd" in err, err


# --------------------------------------------------------------------------------------
# Scaling ladder
# --------------------------------------------------------------------------------------


def test_fit_slope_recovers_a_power_law() -> None:
    n = np.array([1e4, 3e4, 1e5, 3e5])
    np.testing.assert_allclose(fit_slope(n, 2e-7 * n**1.7), 1.7, rtol=0, atol=SLOPE_ATOL)
    with pytest.raises(ValueError, match="two points"):
        fit_slope([1.0], [1.0])


def _problem(target: int, n_cols: int, model: str = "linear") -> Problem:
    return Problem(
        model,
        target,
        n_cols // 2 - target // 100,
        target // 100,
        target,
        target,
        2 * target,
        n_cols,
        0.0,
    )


def _ok_run(target: int, seconds: float, peak: int = 200 * 2**20) -> Run:
    return Run(
        "linear", target, target, "native", "lu_colamd", "ok",
        phases={"end_to_end": seconds}, peak_rss_bytes=peak, baseline_rss_bytes=100 * 2**20,
    )  # fmt: skip


def test_skip_rules_give_reasons() -> None:
    config = ScalingConfig()
    big = _problem(100_000, 22_000)
    assert "dense pinv" in (skip_reason(big, "native", "pinv", [], config) or "")
    assert "NATURAL ordering" in (skip_reason(big, "native", "lu", [], config) or "")
    assert "NATURAL ordering" in (skip_reason(big, "gtsam", "natural", [], config) or "")
    assert skip_reason(big, "native", "lu_colamd", [], config) is None
    # t ∝ n²: 10 s at 10k and 40 s at 20k extrapolate to 1000 s at 100k, over the budget
    history = [_ok_run(10_000, 10.0), _ok_run(20_000, 40.0)]
    reason = skip_reason(big, "native", "lu_colamd", history, config) or ""
    assert reason.startswith("extrapolated 1,000 s"), reason
    # memory: 0.5 GiB over baseline at 10k, 1 GiB at 20k, linear -> 5 GiB at 100k: fits 8 GiB
    fast = [
        _ok_run(10_000, 0.1, 2**29 + 100 * 2**20),
        _ok_run(20_000, 0.2, 2**30 + 100 * 2**20),
    ]
    assert skip_reason(big, "native", "lu_colamd", fast, config) is None
    # ...but over a 4 GiB budget
    tight = ScalingConfig(memory_budget_bytes=4 * 2**30)
    assert "extrapolated peak" in (skip_reason(big, "native", "lu_colamd", fast, tight) or "")
    failed = [Run("linear", 20_000, 20_000, "native", "lu_colamd", "timeout", reason="killed")]
    assert "timeout at 20,000" in (skip_reason(big, "native", "lu_colamd", failed, config) or "")


def test_ladder_targets_are_the_speed_up_and_memory_ratio_over_metis() -> None:
    def run(backend: str, method: str, seconds: float, extra_mib: int) -> Run:
        return Run(
            "linear", 10_000, 10_000, backend, method, "ok", phases={"end_to_end": seconds},
            peak_rss_bytes=(100 + extra_mib) * 2**20, baseline_rss_bytes=100 * 2**20,
        )  # fmt: skip

    report = ScalingReport(
        config=ScalingConfig(models=("linear",)),
        machine=None,  # type: ignore[arg-type]
        problems=(_problem(10_000, 2_200),),
        runs=(run("native", "cholmod", 0.1, 40), run("gtsam", "metis", 0.25, 100)),
    )
    targets = {t["name"]: t for t in report.targets()}
    speed = targets["linear 10,000: GTSAM METIS / native cholmod end to end"]
    assert speed["limit"] == TARGET_SPEEDUP
    assert speed["value"] == pytest.approx(2.5)
    assert not speed["passed"]
    memory = targets["linear 10,000: native cholmod / GTSAM METIS peak memory"]
    assert memory["limit"] == TARGET_MEMORY_RATIO
    assert memory["value"] == pytest.approx(0.4)
    assert memory["passed"]
    # a ladder of another model alone still gets its per-rung targets
    bearing = ScalingReport(
        config=ScalingConfig(models=("bearing_range",)),
        machine=None,  # type: ignore[arg-type]
        problems=(_problem(10_000, 2_200, "bearing_range"),),
        runs=tuple(dataclasses.replace(r, model="bearing_range") for r in report.runs),
    )
    names = [t["name"] for t in bearing.targets()]
    assert "bearing_range 10,000: GTSAM METIS / native cholmod end to end" in names


def test_simulation_config_hits_the_target_size() -> None:
    config = ScalingConfig()
    sim = simulation_config("linear", 100_000, config)
    assert (sim.n_poses, sim.n_landmarks) == (10_000, 1_000)
    np.testing.assert_allclose(sim.area[0] * sim.area[1], sim.n_landmarks / config.landmark_density)


def test_scaling_ladder_two_smallest_rungs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plot, out = tmp_path / "scaling.png", tmp_path / "scaling.json"
    smallest = ScalingConfig().ladder()[:2]
    code = main(
        [
            "bench", "--scaling", "--max-measurements", str(smallest[-1]), "--quiet",
            "--methods", "lu_mmd", "--gtsam", "metis", "--sample-seconds", "0",
            "--plot", str(plot), "--json", str(out),
        ]
    )  # fmt: skip
    assert code == 0
    stdout = capsys.readouterr().out
    assert "log-log slopes" in stdout, stdout
    assert "targets:" in stdout, stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    doc = json.loads(out.read_text())
    assert doc["schema"] == "slam-xcheck.scaling/1"
    problems = doc["problems"]
    assert [(p["model"], p["target"]) for p in problems] == [
        (m, t) for m in ("linear", "bearing_range") for t in smallest
    ]
    for p in problems:
        np.testing.assert_allclose(p["n_measurements"], p["target"], rtol=SIZE_RTOL)
    runs = {(r["model"], r["target"], r["backend"], r["method"]): r for r in doc["runs"]}
    assert len(runs) == 2 * len(smallest) * 2
    for key, r in runs.items():
        assert r["status"] == "ok", (key, r["reason"])
        assert r["peak_rss_bytes"] > r["baseline_rss_bytes"] > 0, r
        assert r["phases"]["end_to_end"] >= r["phases"]["solve"] > 0, r["phases"]
    for model in ("linear", "bearing_range"):
        for target in smallest:
            costs = [r["cost"] for k, r in runs.items() if k[:2] == (model, target) and r["cost"]]
            np.testing.assert_allclose(costs, costs[0], rtol=COST_RTOL)
    slope_keys = {(s["model"], s["backend"], s["method"], s["phase"]) for s in doc["slopes"]}
    assert ("linear", "native", "*", "build") in slope_keys
    assert ("linear", "native", "lu_mmd", "peak_rss_extra") in slope_keys
    assert ("bearing_range", "gtsam", "metis", "end_to_end") in slope_keys
    assert any(t["name"].startswith("native build + lu_mmd") for t in doc["targets"])
