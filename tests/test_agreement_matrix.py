"""Native vs GTSAM agreement on the course files and the project's datasets in ``data/``:
every native solver against every GTSAM configuration (cells), every result against the
reference, the per-factor linearization, the Gauss-Newton iterations and the marginals.

Every test name here contains ``agreement`` and carries the ``agreement`` marker
(`conftest.pytest_collection_modifyitems`): ``pytest -k agreement`` and ``pytest -m
agreement`` run exactly these. Each dataset is solved once per session (`run_matrix`,
through `conftest.session_cache`, which remembers failures too), the tests only read the
verdicts.

GTSAM configurations: all of them (`slam_gtsam.configurations`) on ``2d_nonlinear``,
``sim_linear`` and ``sim_bearing_range``. On the loops the natural ordering is left out
where it is slow and adds nothing: eliminating every pose before any landmark fills a
loop's factor densely, and QR on that fill takes 3-45 s per configuration on
``2d_linear_loop`` (measured; the iterative optimizers re-eliminate it every step), so
``sim_linear_loop`` runs all but natural + QR and ``2d_linear_loop`` every direct
configuration but natural + QR plus each iterative optimizer with COLAMD and METIS (with
multifrontal Cholesky and sequential QR). On the course's large ``2d_linear`` (N = 2200)
a representative set: every optimizer with COLAMD + multifrontal Cholesky, and the direct
solve with every ordering and with sequential Cholesky; QR elimination is covered on the
other files.
``pinv`` (a dense N×N pseudo-inverse) runs wherever N <= `PINV_MAX_COLS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
from conftest import DATA_DIR, course_path, session_cache

import slam_gtsam
from compare import Tolerances, assert_agreement, run_matrix
from compare.bench.machine import pinned_blas_threads
from compare.checks.matrix import MatrixResult
from compare.problem import course_problem
from native.schema.dataset import Model, RunId, load
from native.solvers.registry import available_methods
from slam_gtsam import GtsamConfig

TOLERANCES = Tolerances()
"""The defaults: the agreement suite proves that the shipped tolerances hold."""

NATIVE_METHODS = available_methods()
"""Every installed native solver."""


def _slow_natural(config: GtsamConfig) -> bool:
    return config.ordering == "natural" and config.linear_solver.endswith("qr")


def _direct_and(*iterative: tuple[str, str, str]) -> tuple[GtsamConfig, ...]:
    """Every direct (linear) configuration but natural + QR, plus the given iterative ones."""
    direct = tuple(
        c
        for c in slam_gtsam.configurations("linear")
        if c.optimizer == "direct" and not _slow_natural(c)
    )
    more = (GtsamConfig(optimizer=o, ordering=r, linear_solver=s) for o, r, s in iterative)  # type: ignore[arg-type]
    return direct + tuple(more)


@dataclass(frozen=True)
class Case:
    """One dataset of the suite and what runs on it."""

    name: str
    """File stem."""
    source: str
    """``course`` (via `conftest.course_path`) or ``data`` (the repository's ``data/``)."""
    model: Model
    """Its measurement model (to list the configurations without loading it)."""
    configs: tuple[GtsamConfig, ...]
    """GTSAM configurations run on it."""
    pinv: bool
    """Whether the dense ``pinv`` solver runs on it."""

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(m for m in NATIVE_METHODS if m != "pinv" or self.pinv)

    def path(self) -> Path:
        return course_path(self.name) if self.source == "course" else DATA_DIR / f"{self.name}.npz"


_ITERATIVE_LOOP = tuple(
    (o, r, s)
    for o in ("gn", "lm", "dogleg")
    for r in ("colamd", "metis")
    for s in ("multifrontal_cholesky", "sequential_qr")
)

CASES: tuple[Case, ...] = (
    Case(
        "2d_linear",
        "course",
        "linear",
        tuple(
            GtsamConfig(optimizer=o, ordering=r, linear_solver=s)  # type: ignore[arg-type]
            for o, r, s in (
                ("direct", "colamd", "multifrontal_cholesky"),
                ("direct", "metis", "multifrontal_cholesky"),
                ("direct", "natural", "multifrontal_cholesky"),
                ("direct", "colamd", "sequential_cholesky"),
                ("gn", "colamd", "multifrontal_cholesky"),
                ("lm", "colamd", "multifrontal_cholesky"),
                ("dogleg", "colamd", "multifrontal_cholesky"),
            )
        ),
        pinv=False,
    ),
    Case("2d_linear_loop", "course", "linear", _direct_and(*_ITERATIVE_LOOP), pinv=True),
    Case(
        "2d_nonlinear", "course", "bearing_range", slam_gtsam.configurations("bearing_range"), True
    ),
    Case("sim_linear", "data", "linear", slam_gtsam.configurations("linear"), pinv=True),
    Case(
        "sim_linear_loop",
        "data",
        "linear",
        tuple(c for c in slam_gtsam.configurations("linear") if not _slow_natural(c)),
        pinv=True,
    ),
    Case(
        "sim_bearing_range",
        "data",
        "bearing_range",
        slam_gtsam.configurations("bearing_range"),
        pinv=True,
    ),
)
CASE_BY_NAME = {c.name: c for c in CASES}


def matrix_of(name: str) -> MatrixResult:
    """The dataset's full matrix, solved once per session (`conftest.session_cache`): a
    run that raised is remembered too, and every later test of it fails at once."""
    case = CASE_BY_NAME[name]

    def solve() -> MatrixResult:
        dataset = load(case.path())
        assert dataset.model == case.model, (dataset.model, case.model)
        with pinned_blas_threads(1):  # 2 shared cores: a threaded dense pinv only contends
            return run_matrix(dataset, case.methods, case.configs, tol=TOLERANCES)

    return session_cache(f"agreement-matrix:{name}", solve)


def _native_label(case: Case, method: str) -> str:
    return RunId("native", method, None if case.model == "linear" else "gn").label


def _config_id(config: GtsamConfig) -> str:
    return "gtsam_" + config.label.replace("/", "_")


CELLS = [
    pytest.param(case.name, method, config, id=f"{case.name}-{method}-{_config_id(config)}")
    for case in CASES
    for method in case.methods
    for config in case.configs
]


@pytest.mark.parametrize(("name", "method", "config"), CELLS)
def test_agreement_cell(name: str, method: str, config: GtsamConfig) -> None:
    """One native solver against one GTSAM configuration, by the agreement rule: native's
    decrement, the separation and the costs (`compare.checks.agreement`)."""
    matrix = matrix_of(name)
    cell = matrix.cell(_native_label(CASE_BY_NAME[name], method), config.run_id.label)
    problem = course_problem(load(CASE_BY_NAME[name].path()))
    verdict = assert_agreement(matrix.result(cell.a_label), matrix.result(cell.b_label), problem)
    assert verdict.criteria[0].result == "ok", "native itself must be optimal, never named"


@pytest.mark.parametrize("name", [c.name for c in CASES])
def test_agreement_versus_reference(name: str) -> None:
    """Every result, native or GTSAM, against the reference (GTSAM's default configuration)."""
    matrix = matrix_of(name)
    failing = [a.pretty_str() for a in matrix.versus_reference if not a.passed]
    assert not failing, "\n\n".join(failing)
    assert matrix.reference == CASE_BY_NAME[name].configs[0].run_id.label
    assert not matrix.skipped, matrix.skipped


@pytest.mark.parametrize("name", [c.name for c in CASES])
def test_agreement_linearization(name: str) -> None:
    """Each factor's AᵢᵀAᵢ and Aᵢᵀbᵢ at the common start point."""
    check = matrix_of(name).linearization
    assert check is not None
    assert check.passed, check.pretty_str()
    assert check.n_mismatched == 0


@pytest.mark.parametrize("name", [c.name for c in CASES if c.model == "bearing_range"])
def test_agreement_iterations(name: str) -> None:
    """Bearing-range: the cost after every Gauss-Newton iteration, native vs GTSAM ``gn``."""
    matrix = matrix_of(name)
    n_gn = sum(c.optimizer == "gn" for c in CASE_BY_NAME[name].configs)
    # every native run against the first GTSAM gn run, every other GTSAM gn run against the
    # first native run (`compare.checks.matrix._iteration_checks`)
    assert len(matrix.iterations) == len(CASE_BY_NAME[name].methods) + n_gn - 1
    failing = [c.pretty_str() for c in matrix.iterations if not c.passed]
    assert not failing, "\n\n".join(failing)


@pytest.mark.parametrize("name", [c.name for c in CASES])
def test_agreement_marginals(name: str) -> None:
    """2×2 marginal covariance blocks of evenly spaced poses and landmarks."""
    check = matrix_of(name).marginals
    assert check is not None
    assert check.passed, check.pretty_str()


@pytest.mark.parametrize("name", [c.name for c in CASES])
def test_agreement_matrix_verdict(name: str) -> None:
    """The matrix as a whole, printed: what ``slam-xcheck compare`` reports."""
    matrix = matrix_of(name)
    print(matrix.pretty_str().split("\n\n")[0])
    for criterion, (value, pair) in matrix.worst_figures().items():
        print(f"  worst {criterion}: {value:.3g} ({pair})")
    print("  seconds:", {phase: round(t, 3) for phase, t in matrix.timings.items()})
    assert matrix.passed, matrix.pretty_str()
