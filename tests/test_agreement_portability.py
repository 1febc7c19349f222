"""Portability of the agreement rule (`compare.checks.agreement`) on one machine: its verdict
on native against GTSAM does not change when the arithmetic does, and it is not blind.

Varied, each judged by `Judge` in the problem that was solved:

- the inputs, by a few ulp: every measurement (course ``odom`` and ``observations[:, 2:]``,
  pose-graph ``z``) multiplied by ``1 + k eps`` with ``k`` seeded in the integers
  ``[-4, 4]`` (`perturb`); both backends solve the perturbed copy again;
- the BLAS/OpenMP thread pools: native solved under ``threadpool_limits(1)`` and ``(2)``
  against the same GTSAM reference;
- GTSAM's elimination ordering: METIS and natural instead of COLAMD.

Every one of them must leave the verdict as it is on the unperturbed inputs (agree). The
same machinery with a real change must disagree, so that these tests can fail: native's
estimate moved by 10 σ of one pose's marginal, a pose rotated by 1e-3 rad, and native
solved on inputs changed by ``1e-4`` relative (`REAL_UNIT`) judged in the unchanged problem.

The SIMD code paths of numpy are varied from outside the process (``.ci/run`` runs the
agreement suite again with ``NPY_DISABLE_CPU_FEATURES`` and one BLAS thread); the figures
of every setting are in docs/portability.md. Every test prints the figures the verdict comes
from: ``λ`` (Newton decrement), ``τ`` (resolution of chi2) of each side and ``s`` (their
separation), in standard deviations of the estimate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from conftest import DATA_DIR, course_path
from perturb import EPS, figures, moved, perturb_dataset, perturb_graph, rotated
from public_data import data_path, spec

import slam_gtsam
from compare.checks.agreement import Agreement, Judge
from compare.problem import Problem, course_problem, pose_graph_problem
from native import io
from native.linear import solve_linear
from native.pose_graph.solver import PoseGraphSolverConfig, solve_pose_graph
from native.schema.dataset import Dataset, load
from native.schema.pose_graph import PoseGraph
from native.solvers.gauss_newton import gauss_newton
from slam_gtsam.pose_graph import PoseGraphGtsamConfig, initial_values, solve_pose_graph_gtsam

pytestmark = pytest.mark.agreement

COURSE = ("2d_linear", "2d_linear_loop", "2d_nonlinear")
"""The course files (`conftest.course_path`: fail in CI, skip elsewhere when absent)."""
DATA = ("sim_linear", "sim_linear_loop", "sim_bearing_range")
"""The project's own datasets in ``data/``."""
GRAPHS = ("simulation-pose-landmark.g2o", "intel-sesync.g2o", "w100.graph")
"""Small pose graphs: two public files (`public_data`) and one of the gtsam wheel."""
NAMES = (*COURSE, *DATA, *GRAPHS)

SEEDS = (1, 2, 3)
"""Seeds of the ulp perturbations: three perturbed copies of every input."""
REAL_UNIT = 1e-4
"""``unit`` of the real perturbation of the inputs (`perturb.factors`): measurements
changed by up to 4e-4 relative, ~1.8e12 ulp."""
COURSE_METHOD = "qr_colamd"
"""Native's linear solver on the course model (the pose graphs use native's default,
CHOLMOD)."""
THREAD_METHODS = ("qr_colamd", "cholmod")
"""Native solvers run under each thread limit: SPQR and supernodal CHOLMOD call the BLAS."""
THREADS = (1, 2)
ORDERINGS = ("metis", "natural")
"""GTSAM's orderings other than its default COLAMD."""
SLOW_NATURAL = ("intel-sesync.g2o",)
"""Left out of the natural ordering: eliminating the 1728 poses in file order through its loop
closures fills the factor densely, 20 s per solve here (COLAMD 0.15 s, METIS 0.2 s)."""
ORDERING_CASES = [
    (n, o) for n in NAMES for o in ORDERINGS if o != "natural" or n not in SLOW_NATURAL
]
SIGMAS = 10.0
"""How far the moved pose goes, in standard deviations of its marginal."""
ANGLE = 1e-3
"""How far the rotated pose turns [rad]."""


# --------------------------------------------------------------------------------------
# Inputs, solves and judges, cached at module scope
# --------------------------------------------------------------------------------------

Data = Dataset | PoseGraph


@dataclass(eq=False)
class Solved:
    """One input, its problem and judge, and both backends' estimates from one start."""

    data: Data
    problem: Problem
    judge: Judge
    start: tuple[np.ndarray, np.ndarray] | None
    native: Any
    gtsam: Any

    def agree(self, a: object | None = None, b: object | None = None) -> Agreement:
        """``a`` (default native) judged against ``b`` (default GTSAM) in this problem."""
        return self.judge.agree(self.native if a is None else a, self.gtsam if b is None else b)


_CACHE: dict[tuple[object, ...], Any] = {}


def cached(key: tuple[object, ...], compute: Callable[[], Any]) -> Any:
    """``compute()`` once per module run under ``key``."""
    if key not in _CACHE:
        _CACHE[key] = compute()
    return _CACHE[key]


def original(name: str) -> Data:
    """The unperturbed input ``name``: a course file, a ``data/`` file or a pose graph."""

    def read() -> Data:
        if name in COURSE:
            return load(course_path(name))
        if name in DATA:
            return load(DATA_DIR / f"{name}.npz")
        fmt, ignore, _ = spec(name)
        return io.read(data_path(name), fmt, ignore_tags=ignore)

    return cached(("data", name), read)


def perturbed(name: str, seed: int, unit: float = EPS) -> Data:
    """``original(name)`` with its measurements multiplied by ``1 + k unit`` (`perturb`)."""

    def make() -> Data:
        data, rng = original(name), np.random.default_rng(seed)
        if isinstance(data, Dataset):
            return perturb_dataset(data, rng, unit)
        return perturb_graph(data, rng, unit)

    return cached(("perturbed", name, seed, unit), make)


def start_of(data: Data) -> tuple[np.ndarray, np.ndarray] | None:
    """The common start of a pose graph (`initial_values`); None for the course (both
    backends chain the odometry alike)."""
    return initial_values(data) if isinstance(data, PoseGraph) else None


def problem_of(data: Data) -> Problem:
    """The problem both backends solve: the course's (unit prior) or the pose graph's, its
    gauge prior at the common start."""
    if isinstance(data, Dataset):
        return course_problem(data)
    start = start_of(data)
    assert start is not None
    return pose_graph_problem(data, start[0])


def solve_native(data: Data, method: str | None = None) -> Any:
    """Native's estimate: the linear solve or Gauss-Newton (course, ``method`` default
    `COURSE_METHOD`), or the SE(2) Gauss-Newton (pose graphs, CHOLMOD by default)."""
    if isinstance(data, Dataset):
        method = method or COURSE_METHOD
        if data.model == "linear":
            return solve_linear(data, method)[0]
        return gauss_newton(data, method=method)
    config = PoseGraphSolverConfig(method=method) if method else None
    return solve_pose_graph(data, config, initial=start_of(data))


def solve_gtsam(data: Data, ordering: str = "colamd") -> Any:
    """GTSAM's estimate with its default optimizer and linear solver, ``ordering``."""
    if isinstance(data, Dataset):
        config = slam_gtsam.GtsamConfig(ordering=ordering, factor=False)  # type: ignore[arg-type]
        return slam_gtsam.solve(data, config)
    config_pg = PoseGraphGtsamConfig(ordering=ordering)
    return solve_pose_graph_gtsam(data, config_pg, initial=start_of(data))


def solved(data: Data, key: tuple[object, ...]) -> Solved:
    """``data`` solved by both backends (default configurations), once per ``key``."""

    def solve() -> Solved:
        problem = problem_of(data)
        return Solved(
            data, problem, Judge(problem), start_of(data), solve_native(data), solve_gtsam(data)
        )

    return cached(("solved", *key), solve)


def baseline(name: str) -> Solved:
    """The unperturbed input solved, and its verdict asserted: agree (the portability tests
    compare every other verdict with it)."""
    base = solved(original(name), (name,))
    verdict = base.agree()
    assert verdict.passed, f"{name}: the unperturbed inputs disagree\n{verdict.pretty_str()}"
    return base


def poses_of(result: object) -> np.ndarray:
    """Poses (or course positions) and landmarks of an estimate, stacked."""
    poses = getattr(result, "poses", None)
    if poses is None:
        poses = result.trajectory  # type: ignore[attr-defined]
    return np.concatenate([np.ravel(poses), np.ravel(result.landmarks)])  # type: ignore[attr-defined]


def change(a: object, b: object) -> str:
    """How far apart two estimates of one input are: the largest coordinate difference
    [m, rad], and that in ulp of the largest coordinate."""
    x, y = poses_of(a), poses_of(b)
    gap = float(np.max(np.abs(x - y)))
    return f"{gap:.2e} ({gap / np.spacing(np.max(np.abs(x))):.3g} ulp)"


def middle_pose(problem: Problem) -> int:
    """A pose in the middle of the trajectory (never a fixed gauge pose)."""
    return max(problem.poses.count // 2, problem.poses.fixed)


# --------------------------------------------------------------------------------------
# (a) inputs perturbed by a few ulp
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_agreement_portability_ulp_perturbed_inputs(name: str) -> None:
    """Each perturbed copy solved again by both backends: the verdict is the baseline's."""
    base = baseline(name)
    print(f"{name} unperturbed: {figures(base.agree())}")
    for seed in SEEDS:
        copy = solved(perturbed(name, seed), (name, "ulp", seed))
        verdict = copy.agree()
        print(
            f"{name} seed {seed}: {figures(verdict)}; native moved "
            f"{change(copy.native, base.native)}, GTSAM {change(copy.gtsam, base.gtsam)}"
        )
        assert verdict.passed, verdict.pretty_str()


@pytest.mark.parametrize("name", NAMES)
def test_agreement_portability_ulp_inputs_judged_in_the_original_problem(name: str) -> None:
    """Native solved on a perturbed copy, judged in the unperturbed problem against GTSAM's
    unperturbed estimate: an input change of a few ulp moves the optimum by less than the
    arithmetic resolves."""
    base = baseline(name)
    for seed in SEEDS:
        copy = solved(perturbed(name, seed), (name, "ulp", seed))
        verdict = base.agree(copy.native)
        print(f"{name} seed {seed}, perturbed native in the original problem: {figures(verdict)}")
        assert verdict.passed, verdict.pretty_str()


# --------------------------------------------------------------------------------------
# (b) thread counts and GTSAM's ordering
# --------------------------------------------------------------------------------------


def _pools() -> str:
    from threadpoolctl import threadpool_info

    return ", ".join(f"{p['internal_api']} {p['num_threads']}" for p in threadpool_info())


@pytest.mark.parametrize("name", NAMES)
def test_agreement_portability_blas_threads(name: str) -> None:
    """Native under one and two BLAS/OpenMP threads against the same GTSAM reference."""
    from threadpoolctl import threadpool_limits

    from compare.bench.machine import load_numeric_libraries

    load_numeric_libraries()  # threadpoolctl limits only the libraries already loaded
    base = baseline(name)
    methods = THREAD_METHODS if isinstance(base.data, Dataset) else ("cholmod",)
    for method in methods:
        estimates = {}
        for threads in THREADS:
            with threadpool_limits(limits=threads):
                pools = _pools()
                estimates[threads] = solve_native(base.data, method)
            verdict = base.agree(estimates[threads])
            print(f"{name} {method}, threads {threads} ({pools}): {figures(verdict)}")
            assert verdict.passed, verdict.pretty_str()
        print(f"{name} {method}: 1 vs 2 threads {change(*estimates.values())} apart")


@pytest.mark.parametrize(("name", "ordering"), ORDERING_CASES)
def test_agreement_portability_gtsam_ordering(name: str, ordering: str) -> None:
    """GTSAM eliminating in another order, judged as the reference of native: agree."""
    base = baseline(name)
    other = cached(("gtsam", name, ordering), lambda: solve_gtsam(base.data, ordering))
    verdict = base.agree(base.native, other)
    print(f"{name} GTSAM {ordering}: {figures(verdict)}; {change(other, base.gtsam)} from COLAMD's")
    assert verdict.passed, verdict.pretty_str()


# --------------------------------------------------------------------------------------
# (c) the rule is not blind: real changes disagree
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", NAMES)
def test_agreement_portability_detects_a_moved_pose(name: str) -> None:
    """Native's estimate with one pose moved by 10 σ of its marginal: not optimal."""
    base = baseline(name)
    i = middle_pose(base.problem)
    verdict = base.agree(moved(base.problem, base.native, i, SIGMAS))
    print(f"{name} pose {i} moved {SIGMAS:g} σ: {figures(verdict)}")
    assert not verdict.passed
    assert "optimality" in {c.name for c in verdict.failed}
    assert verdict.optimality_a.decrement >= SIGMAS * 0.5


@pytest.mark.parametrize("name", GRAPHS)
def test_agreement_portability_detects_a_rotated_pose(name: str) -> None:
    """Native's estimate with one pose rotated by 1e-3 rad: not optimal."""
    base = baseline(name)
    i = middle_pose(base.problem)
    verdict = base.agree(rotated(base.problem, base.native, i, ANGLE))
    print(f"{name} pose {i} rotated {ANGLE:g} rad: {figures(verdict)}")
    assert not verdict.passed
    assert "optimality" in {c.name for c in verdict.failed}


@pytest.mark.parametrize("name", NAMES)
def test_agreement_portability_detects_perturbed_inputs(name: str) -> None:
    """Native solved on inputs changed by up to 4e-4 relative (the ulp machinery with
    ``unit = REAL_UNIT``), judged in the unchanged problem: it solved another problem."""
    base = baseline(name)
    other = cached(("native real", name), lambda: solve_native(perturbed(name, 1, REAL_UNIT)))
    verdict = base.agree(other)
    print(f"{name} inputs changed by {REAL_UNIT:g}·k relative: {figures(verdict)}")
    assert not verdict.passed
    assert "optimality" in {c.name for c in verdict.failed}
