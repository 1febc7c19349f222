"""Perturbations for the portability tests (`test_agreement_portability`): the inputs scaled
by a few ulp (or by a real amount), an estimate moved by a number of its standard
deviations or rotated, and the rule's figures as one line.

The datasets and pose graphs are frozen, read-only objects: the perturbed copies are built
through their constructors (`native.schema.dataset.from_arrays`, `FactorTable`), so they
are validated like anything read from a file.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from compare.checks.agreement import Agreement
from compare.problem import Estimate, Problem
from native.pose_graph import se2
from native.schema.dataset import Dataset, from_arrays
from native.schema.pose_graph import FactorTable, PoseGraph

EPS = float(np.finfo(float).eps)
"""Machine epsilon of IEEE double, ``2**-52``: one ulp of 1.0."""

ULPS = 4
"""``k`` is drawn from the integers in ``[-ULPS, ULPS]``."""


def factors(rng: np.random.Generator, shape: tuple[int, ...], unit: float = EPS) -> np.ndarray:
    """``1 + k unit`` with ``k`` uniform in the integers ``[-ULPS, ULPS]``, shape ``shape``.

    With ``unit = EPS`` each factor is exactly representable and moves a value by at most
    ``ULPS`` ulp (plus the product's own rounding); a larger ``unit`` (1e-5) is a real change
    of the data, made by the same machinery.
    """
    k = rng.integers(-ULPS, ULPS + 1, size=shape)
    return 1.0 + k * unit


def perturb_dataset(dataset: Dataset, rng: np.random.Generator, unit: float = EPS) -> Dataset:
    """A copy of ``dataset`` with its measurements (``odom`` and ``observations[:, 2:]``)
    multiplied by `factors`; ground truth, indices and covariances unchanged."""
    arrays = {k: np.array(v) for k, v in dataset.to_npz_dict().items()}
    arrays["odom"] = arrays["odom"] * factors(rng, arrays["odom"].shape, unit)
    obs = arrays["observations"]
    obs[:, 2:] = obs[:, 2:] * factors(rng, obs[:, 2:].shape, unit)
    return from_arrays(arrays, dataset.model, name=dataset.name)


def _table(table: FactorTable, rng: np.random.Generator, unit: float) -> FactorTable:
    if not table.size:
        return table
    z = table.z * factors(rng, table.z.shape, unit)
    return FactorTable(i=table.i, j=table.j, z=z, information=table.information, line=table.line)


def perturb_graph(graph: PoseGraph, rng: np.random.Generator, unit: float = EPS) -> PoseGraph:
    """A copy of ``graph`` with every factor's measurement ``z`` multiplied by `factors`;
    vertices (initial values), information matrices and the gauge unchanged."""
    return dataclasses.replace(
        graph,
        relative_pose=_table(graph.relative_pose, rng, unit),
        landmark_xy=_table(graph.landmark_xy, rng, unit),
        bearing_range=_table(graph.bearing_range, rng, unit),
    )


def _pose_columns(problem: Problem, i: int) -> np.ndarray:
    block = problem.poses
    if i < block.fixed:
        raise ValueError(f"pose {i} is fixed: it has no columns")
    first = block.first_column + block.width * (i - block.fixed)
    return np.arange(first, first + block.width)


def marginal(problem: Problem, result: object, i: int) -> np.ndarray:
    """The marginal covariance of pose ``i`` at ``result`` under the Gauss-Newton
    covariance ``(AᵀA)⁻¹`` of ``problem`` (2×2 for the course, 3×3 for SE(2) poses, in
    the tangent of the pose)."""
    A, _ = problem.linearize(Estimate.of(result))
    A = scipy.sparse.csc_array(A)
    H = scipy.sparse.csc_array(A.T @ A)
    cols = _pose_columns(problem, i)
    unit = np.zeros((problem.n_cols, cols.size))
    unit[cols, np.arange(cols.size)] = 1.0
    inverse = scipy.sparse.linalg.splu(H).solve(unit)
    block = inverse[cols]
    return np.asarray(0.5 * (block + block.T))


def moved(problem: Problem, result: object, i: int, sigmas: float) -> Estimate:
    """``result`` with pose ``i`` moved by ``sigmas`` standard deviations along the major
    axis of its marginal (`marginal`); every other variable where it was."""
    w, v = np.linalg.eigh(marginal(problem, result, i))
    step = sigmas * np.sqrt(w[-1]) * v[:, -1]
    return _with_pose(problem, result, i, step, f"moved {sigmas:g} σ")


def rotated(problem: Problem, result: object, i: int, angle: float) -> Estimate:
    """``result`` with SE(2) pose ``i`` rotated in place by ``angle`` [rad]."""
    if problem.poses.kind != "pose":
        raise ValueError("only SE(2) poses have a heading to rotate")
    return _with_pose(problem, result, i, np.array([0.0, 0.0, angle]), f"rotated {angle:g} rad")


def _with_pose(problem: Problem, result: object, i: int, step: np.ndarray, what: str) -> Estimate:
    estimate = Estimate.of(result)
    poses = np.array(estimate.poses)
    if problem.poses.kind == "pose":
        poses[i] = se2.retract(poses[i : i + 1], step[None, :])[0]
    else:
        poses[i] = poses[i] + step
    label = f"{estimate.label} (pose {i} {what})"
    return Estimate(poses, np.array(estimate.landmarks), label)


def figures(agreement: Agreement) -> str:
    """``agree: λ_a 6.6e-09 τ_a 2.4e-05 | λ_b 2.7e-05 τ_b 2.4e-05 (named) | s 2.7e-05``:
    the figures the verdict is derived from."""
    oa, ob = agreement.optimality_a, agreement.optimality_b
    verdict = "agree" if agreement.passed else f"DISAGREE ({', '.join(_failed(agreement))})"
    named = " (named)" if agreement.named else ""
    return (
        f"{verdict}: λ_a {oa.decrement:.2e} τ_a {oa.resolution:.2e} | λ_b {ob.decrement:.2e} "
        f"τ_b {ob.resolution:.2e}{named} | s {agreement.separation:.2e} σ, "
        f"|Δchi2| {abs(agreement.cost_a - agreement.cost_b):.2e}"
    )


def _failed(agreement: Agreement) -> list[str]:
    return [c.name for c in agreement.failed]
