"""Per-factor linearization of a pose graph: native's whitened rows against GTSAM's own
``linearize`` of the same graph at the same point, by factor kind.

The two sides whiten with square roots that may differ, so each factor is compared by its
contribution to the normal equations, as for the course model
(`compare.checks.linearization`)::

    H_k = A_kᵀ A_k = J_kᵀ Ω_k J_k     g_k = A_kᵀ b_k = -J_kᵀ Ω_k e_k     (w × w, w,)
    information   max|H_a - H_b| / s_H                        s_H = max|H_b|
    gradient      max|g_a - g_b| / (sqrt(s_H) max(max|b_b|, 1))
    structure     (a's squared entries in the factor's rows outside its columns) / s_H
    noise         max|Ω_a - Ω_b| / max|Ω_b|      Ω: the information each side whitens with

Kinds and their local columns (``w``): the gauge prior (x0, y0, θ0), relative pose
(x_i, y_i, θ_i, x_j, y_j, θ_j), landmark-xy and bearing-range (x_i, y_i, θ_i, l_x, l_y).
With a fixed gauge pose 0 is no unknown: GTSAM's equality factor and its pose-0 columns are
left out.

GTSAM-limited: GTSAM 4.3's ``Pose2::LogmapDerivative`` is approximate for rotation errors
|a| < 1e-2 (`native.pose_graph.factors.Derivative`): below 1e-5 it drops the O(a) terms,
above it its closed form cancels (an error of ~eps |v| / a³, up to ~3e-3 of the factor's
information on w10000). A relative-pose factor beyond `linearization_rel` passes as
GTSAM-limited when |a| < `CANCELLING`, its difference stays within
`GTSAM_LIMITED_LINEARIZATION`, and native's blocks with GTSAM's own formula
(``derivative='gtsam'``) are closer to GTSAM's by at least `FORMULA_SHARE`: GTSAM's formula
explains the difference. A fault in native's Jacobian or residual is in both variants, so
it fails that test. The table says how many factors are GTSAM-limited.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse

from native.pose_graph.factors import GTSAM_LOGMAP_SMALL
from native.schema.pose_graph import PoseGraph

from ..tolerances import Tolerances
from .agreement import Check, Criterion

KINDS: tuple[str, ...] = ("prior", "relative_pose", "landmark_xy", "bearing_range")
"""Pose-graph factor kinds, in row order."""

KIND_NAMES: dict[str, str] = {
    "prior": "gauge prior",
    "relative_pose": "relative-pose",
    "landmark_xy": "landmark-xy",
    "bearing_range": "bearing-range",
}
"""How the diagnosis names each kind."""

COLUMN_NAMES: dict[str, tuple[str, ...]] = {
    "prior": ("x_0", "y_0", "θ_0"),
    "relative_pose": ("x_i", "y_i", "θ_i", "x_j", "y_j", "θ_j"),
    "landmark_xy": ("x_i", "y_i", "θ_i", "l_x", "l_y"),
    "bearing_range": ("x_i", "y_i", "θ_i", "l_x", "l_y"),
}
"""Variable components of each kind's local columns (``∂e/∂θ_i`` names column 2)."""

RESIDUAL_NAMES: dict[str, tuple[str, ...]] = {
    "prior": ("e_x", "e_y", "e_θ"),
    "relative_pose": ("e_x", "e_y", "e_θ"),
    "landmark_xy": ("e_x", "e_y"),
    "bearing_range": ("e_bearing", "e_range"),
}
"""Components of each kind's residual."""

GTSAM_LIMITED_LINEARIZATION = 1e-2
"""Largest per-factor relative difference of native's exact relative-pose blocks from
GTSAM's accepted as GTSAM's ``LogmapDerivative`` cancellation (measured worst 1.25e-3,
intel-sesync at |a| = 1.4e-5; the error grows as 1/a³ down to GTSAM's switch at 1e-5, so
2.7x more there), and only with `GTSAM_FORMULA_REL` agreement."""

FORMULA_SHARE = 0.5
"""A factor is GTSAM-limited only if native with GTSAM's formula is at most this share of
the exact variant's difference from GTSAM (measured worst 0.17, w10000; 2e-3 on
intel-sesync; ~1e-5 where GTSAM truncates its series). Under a fault both variants carry
the same error: the share is ~1."""

ROUNDING_FLOOR = 1e-7
"""Below `CANCELLING`, a relative difference up to this passes as GTSAM's rounding even
where native's copy of GTSAM's formula rounds no closer (measured 1.2e-8, w10000 at
|a| = 3e-3: both cancel, each its own way)."""

ROUNDING_FACTOR = 10.0
"""Below `CANCELLING`, a relative difference up to ``ROUNDING_FACTOR eps (1 + |v|) / |a|³``
passes as the cancellation of GTSAM's closed form (``v / a - v cot(a/2) / 2`` with ``1 - cos
a`` known to eps / (a²/2)): it covers the factors whose |a| is GTSAM's branch point 1e-5 to
the last digit, where the two sides may take different branches (measured 7.8e-3 on
w10000 at |a| = 1e-5, |v| = 0.06: bound 2.3, capped by `GTSAM_LIMITED_LINEARIZATION`)."""

CANCELLING = 1e-2
"""Rotation errors |a| [rad] below which GTSAM's ``LogmapDerivative`` is approximate."""

BLOCK_SHARE = 0.5
"""A column is named in the diagnosis when its difference is at least this share of the
factor's largest column difference."""

SCALE_FLOOR = 1e-300
"""Guards relative errors of all-zero blocks."""


@dataclass(frozen=True)
class Segment:
    """The rows and variables of one factor kind in a whitened system."""

    kind: str
    """One of `KINDS`."""
    row0: int
    """First row of the kind's block."""
    dim: int
    """Rows per factor (residual dimension)."""
    first: np.ndarray
    """First column of each factor's pose, (k,) int64 (layout columns)."""
    second: np.ndarray
    """First column of each factor's second variable, (k,) int64; -1 for the prior."""
    width2: int
    """Columns of the second variable (3 pose, 2 landmark, 0 prior)."""
    ids: np.ndarray
    """``(i, j)`` variable indices of each factor, (k, 2) int64 (j = -1 for the prior)."""

    @property
    def size(self) -> int:
        """Factors of this kind."""
        return int(self.first.shape[0])

    @property
    def width(self) -> int:
        """Local columns per factor."""
        return 3 + self.width2


def segments(graph: PoseGraph, row0: int, prior_pose: int = 0) -> list[Segment]:
    """The kinds of ``graph`` in row order from ``row0``: the gauge prior (on ``prior_pose``,
    when ``graph.gauge == 'prior'``), then the three factor tables."""
    layout = graph.layout
    out = []
    if graph.gauge == "prior" and graph.n_poses:
        first = layout.pose_columns(np.array([prior_pose]))
        ids = np.array([[prior_pose, -1]])
        out.append(Segment("prior", row0, 3, first, np.array([-1]), 0, ids))
        row0 += 3
    for kind, table, dim in (
        ("relative_pose", graph.relative_pose, 3),
        ("landmark_xy", graph.landmark_xy, 2),
        ("bearing_range", graph.bearing_range, 2),
    ):
        is_pose = kind == "relative_pose"
        second = layout.pose_columns(table.j) if is_pose else layout.landmark_columns(table.j)
        ids = np.column_stack([table.i, table.j]).astype(np.int64)
        first = layout.pose_columns(table.i)
        out.append(Segment(kind, row0, dim, first, second, 3 if is_pose else 2, ids))
        row0 += table.size * dim
    return out


def gather(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, b: np.ndarray, seg: Segment
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One kind's blocks from triplets of a whitened ``A``: ``(A_k (k, d, w), b_k (k, d),
    stray (k,))``, stray the sum of squares of the entries outside the factor's columns."""
    k, d, w = seg.size, seg.dim, seg.width
    blocks = np.zeros((k, d, w))
    stray = np.zeros(k)
    inside = (rows >= seg.row0) & (rows < seg.row0 + k * d)
    r, c, v = rows[inside] - seg.row0, cols[inside], vals[inside]
    f, local_row = r // d, r % d
    slot = c - seg.first[f]
    in_first = (slot >= 0) & (slot < 3)
    slot2 = c - seg.second[f]
    in_second = ~in_first & (seg.second[f] >= 0) & (slot2 >= 0) & (slot2 < seg.width2)
    slot = np.where(in_first, slot, 3 + slot2)
    ok = in_first | in_second
    blocks[f[ok], local_row[ok], slot[ok]] = v[ok]
    np.add.at(stray, f[~ok], v[~ok] ** 2)
    rhs = b[seg.row0 : seg.row0 + k * d].reshape(k, d)
    return blocks, rhs, stray


@dataclass(frozen=True)
class KindLinearization:
    """The linearization check of one factor kind."""

    kind: str
    """One of `KINDS`."""
    n_factors: int
    """Factors of this kind."""
    criteria: tuple[Criterion, ...]
    """Information, gradient, structure, noise."""
    n_mismatched: int
    """Factors beyond tolerance (after the GTSAM-limited allowance)."""
    n_gtsam_limited: int
    """Factors beyond `linearization_rel` that pass as GTSAM-limited."""
    worst: int | None
    """Index (within the kind) of the worst mismatching factor, None when all agree."""
    worst_ids: tuple[int, int] | None
    """``(i, j)`` variable indices of that factor (j = -1 for the prior)."""
    blocks: tuple[str, ...] = ()
    """Where the worst factor differs: ``∂e/∂θ_i``-style columns, ``residual e_θ``-style
    components, ``Ω`` (the noise weights) or ``structure``."""
    details: tuple[str, ...] = ()
    """Lines showing both sides' numbers for the worst factor."""

    @property
    def passed(self) -> bool:
        """Every factor of this kind agrees (GTSAM-limited ones included)."""
        return all(c.passed for c in self.criteria)

    def factor_name(self) -> str:
        """``edge 17→18``, ``pose 3 → landmark 5``, ``prior on pose 0``."""
        if self.worst_ids is None:
            return ""
        i, j = self.worst_ids
        if self.kind == "prior":
            return f"prior on pose {i}"
        if self.kind == "relative_pose":
            return f"edge {i}→{j}"
        return f"pose {i} → landmark {j}"

    def summary(self) -> str:
        """``relative-pose factors: ∂e/∂θ_i differs, worst edge 17→18 (4830 of 4830)``."""
        name = f"{KIND_NAMES[self.kind]} factors"
        if self.passed:
            limited = f", {self.n_gtsam_limited} GTSAM-limited" if self.n_gtsam_limited else ""
            return f"{name} agree ({self.n_factors}{limited})"
        what = ", ".join(self.blocks) or ", ".join(c.name for c in self.criteria if not c.passed)
        verb = "differs" if len(self.blocks) == 1 else "differ"
        return (
            f"{name}: {what} {verb}, worst {self.factor_name()} "
            f"({self.n_mismatched} of {self.n_factors} factors beyond tolerance)"
        )

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "kind": self.kind,
            "n_factors": self.n_factors,
            "passed": self.passed,
            "n_mismatched": self.n_mismatched,
            "n_gtsam_limited": self.n_gtsam_limited,
            "worst": self.worst,
            "worst_ids": None if self.worst_ids is None else list(self.worst_ids),
            "blocks": list(self.blocks),
            "details": list(self.details),
            "criteria": [c.to_json_dict() for c in self.criteria],
        }


@dataclass(frozen=True)
class PoseGraphLinearizationCheck(Check):
    """Per-factor linearization of a pose graph, by kind."""

    a_label: str
    """The first side (``native``)."""
    b_label: str
    """The reference (``gtsam``)."""
    criteria: tuple[Criterion, ...]
    """One per kind: its worst relative error (after the GTSAM-limited allowance)."""
    kinds: tuple[KindLinearization, ...] = field(default_factory=tuple)
    """The per-kind checks, in row order."""

    @property
    def differing(self) -> tuple[str, ...]:
        """Kinds that differ, in row order."""
        return tuple(k.kind for k in self.kinds if not k.passed)

    def pretty_str(self) -> str:
        """One line per kind, then the worst factor's numbers of each differing kind."""
        lines = self._header("DISAGREE", "linearization")
        for k in self.kinds:
            lines.append(f"  {k.summary()}")
            lines += [f"    {d}" for d in k.details]
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            **self._json_head(),
            "kinds": [k.to_json_dict() for k in self.kinds],
        }


@dataclass(frozen=True)
class LinearizedSide:
    """One side's whitened system at the common point, as triplets in layout columns."""

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    b: np.ndarray
    segments: list[Segment]
    information: dict[str, np.ndarray]
    """Per kind, the information matrices the side whitens with, (k, d, d)."""


def native_side(
    A: scipy.sparse.sparray,
    b: np.ndarray,
    graph: PoseGraph,
    information: dict[str, np.ndarray],
    prior_pose: int = 0,
) -> LinearizedSide:
    """A native whitened system (``A (n_rows, n_cols)``, pose 0's columns absent with a
    fixed gauge) as a `LinearizedSide`."""
    coo = scipy.sparse.coo_array(A)
    shift = graph.layout.n_cols - A.shape[1]  # 3 with a fixed gauge, else 0
    return LinearizedSide(
        coo.row.astype(np.int64),
        coo.col.astype(np.int64) + shift,
        coo.data,
        np.asarray(b, dtype=float),
        segments(graph, 0, prior_pose),
        information,
    )


def gtsam_side(
    triplets: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], graph: PoseGraph
) -> LinearizedSide:
    """`slam_gtsam.pose_graph.linearize_pose_graph`'s output as a `LinearizedSide` (with a
    fixed gauge, the equality factor's rows and pose 0's columns left out)."""
    rows, cols, vals, b = triplets
    if graph.gauge == "fixed":
        keep = (rows >= 3) & (cols >= 3)
        rows, cols, vals, b = rows[keep] - 3, cols[keep], vals[keep], b[3:]
    return LinearizedSide(rows, cols, vals, b, segments(graph, 0), table_information(graph))


def table_information(graph: PoseGraph) -> dict[str, np.ndarray]:
    """Per kind, the information matrices of ``graph`` (the prior's ``I / sigma²``)."""
    out = {
        "relative_pose": graph.relative_pose.information,
        "landmark_xy": graph.landmark_xy.information,
        "bearing_range": graph.bearing_range.information,
    }
    if graph.gauge == "prior" and graph.n_poses:
        out["prior"] = np.eye(3)[None] / graph.prior_sigma**2
    return out


@dataclass(frozen=True)
class _Errors:
    """Per-factor relative errors of one kind."""

    info: np.ndarray
    grad: np.ndarray
    stray: np.ndarray
    noise: np.ndarray
    H: tuple[np.ndarray, np.ndarray]
    g: tuple[np.ndarray, np.ndarray]

    @property
    def worst(self) -> np.ndarray:
        out = np.fmax(np.fmax(self.info, self.grad), np.fmax(self.stray, self.noise))
        nan = np.isnan(self.info + self.grad + self.stray + self.noise)
        return np.where(nan, np.nan, out)


def _errors(a: LinearizedSide, b: LinearizedSide, seg_a: Segment, seg_b: Segment) -> _Errors:
    """Relative errors of every factor of one kind (module docstring)."""
    A_a, b_a, stray = gather(a.rows, a.cols, a.vals, a.b, seg_a)
    A_b, b_b, _ = gather(b.rows, b.cols, b.vals, b.b, seg_b)
    H_a, H_b = (np.einsum("kri,krj->kij", M, M) for M in (A_a, A_b))
    g_a = np.einsum("kri,kr->ki", A_a, b_a)
    g_b = np.einsum("kri,kr->ki", A_b, b_b)
    h_scale = np.maximum(np.abs(H_b).max(axis=(1, 2), initial=0.0), SCALE_FLOOR)
    g_scale = np.sqrt(h_scale) * np.maximum(np.abs(b_b).max(axis=1, initial=0.0), 1.0)
    info = np.abs(H_a - H_b).max(axis=(1, 2), initial=0.0) / h_scale
    grad = np.abs(g_a - g_b).max(axis=1, initial=0.0) / g_scale
    row_sq = (A_a**2).sum(axis=(1, 2)) + stray
    stray_rel = np.where(stray > 1e-12 * row_sq, stray / h_scale, 0.0)
    O_a, O_b = a.information[seg_a.kind], b.information[seg_b.kind]
    o_scale = np.maximum(np.abs(O_b).max(axis=(1, 2), initial=0.0), SCALE_FLOOR)
    noise = np.abs(O_a - O_b).max(axis=(1, 2), initial=0.0) / o_scale
    return _Errors(info, grad, stray_rel, noise, (H_a, H_b), (g_a, g_b))


def compare_pose_graph_linearization(
    native: LinearizedSide,
    reference: LinearizedSide,
    tol: Tolerances,
    *,
    gtsam_formula: LinearizedSide | None = None,
    residual: np.ndarray | None = None,
    labels: tuple[str, str] = ("native", "gtsam"),
) -> PoseGraphLinearizationCheck:
    """Compare two whitened pose-graph systems factor by factor, by kind.

    Parameters
    ----------
    native : LinearizedSide
        The first side (`native_side`).
    reference : LinearizedSide
        GTSAM's (`gtsam_side`), at the same point.
    tol : Tolerances
        ``linearization_rel``.
    gtsam_formula : LinearizedSide, optional
        The first side linearized with GTSAM's ``LogmapDerivative`` formula: where it
        agrees, a relative-pose factor within `GTSAM_LIMITED_LINEARIZATION` is GTSAM-limited.
    residual : ndarray, shape (n_relative_pose, 3), optional
        Each relative-pose factor's residual ``(v_x, v_y, a)`` at the point [m, m, rad];
        required with ``gtsam_formula`` (only factors with |a| below `CANCELLING` can be
        GTSAM-limited).
    labels : (str, str)

    Returns
    -------
    PoseGraphLinearizationCheck
    """
    kinds = []
    for seg_b in reference.segments:
        if seg_b.size == 0:
            continue
        kinds.append(_kind_check(native, reference, seg_b, tol, gtsam_formula, residual))
    criteria = tuple(
        Criterion(
            f"{KIND_NAMES[k.kind]}",
            max((c.value for c in k.criteria), default=0.0),
            tol.linearization_rel,
            "",
            k.summary(),
        )
        for k in kinds
    )
    return PoseGraphLinearizationCheck(labels[0], labels[1], criteria, tuple(kinds))


def _kind_check(
    native: LinearizedSide,
    reference: LinearizedSide,
    seg_b: Segment,
    tol: Tolerances,
    gtsam_formula: LinearizedSide | None,
    residual: np.ndarray | None,
) -> KindLinearization:
    """`KindLinearization` of one kind (see `compare_pose_graph_linearization`)."""
    limit = tol.linearization_rel
    seg_a = next(s for s in native.segments if s.kind == seg_b.kind)
    e = _errors(native, reference, seg_a, seg_b)
    worst = e.worst
    limited = np.zeros(seg_b.size, dtype=bool)
    if gtsam_formula is not None and residual is not None and seg_b.kind == "relative_pose":
        seg_g = next(s for s in gtsam_formula.segments if s.kind == seg_b.kind)
        formula = _errors(gtsam_formula, reference, seg_g, seg_b).worst
        a = np.abs(residual[:, 2])
        limited = ~(worst <= limit) & (a < CANCELLING) & (worst <= GTSAM_LIMITED_LINEARIZATION)
        explained = formula <= np.maximum(limit, FORMULA_SHARE * worst)
        v = np.hypot(residual[:, 0], residual[:, 1])
        with np.errstate(divide="ignore"):
            bound = ROUNDING_FACTOR * np.finfo(float).eps * (1.0 + v) / a**3
        # the cancellation is in GTSAM's closed form only, from its branch point up
        noise = np.where(
            a >= 0.999999 * GTSAM_LOGMAP_SMALL, np.maximum(ROUNDING_FLOOR, bound), ROUNDING_FLOOR
        )
        limited &= explained | (worst <= noise)
    judged = np.where(limited, 0.0, worst)
    bad = np.flatnonzero(~(judged <= limit))
    criteria = tuple(
        _criterion(name, np.where(limited, 0.0, err), limit, seg_b)
        for name, err in (
            ("information AᵢᵀAᵢ", e.info),
            ("gradient Aᵢᵀbᵢ", e.grad),
            ("structure", e.stray),
            ("noise Ω", e.noise),
        )
    )
    if bad.size == 0:
        return KindLinearization(
            seg_b.kind, seg_b.size, criteria, 0, int(limited.sum()), None, None
        )
    f = int(bad[np.argmax(np.nan_to_num(judged[bad], nan=np.inf))])
    blocks, details = _where(native, reference, seg_a, seg_b, e, f)
    ids = (int(seg_b.ids[f, 0]), int(seg_b.ids[f, 1]))
    return KindLinearization(
        seg_b.kind, seg_b.size, criteria, int(bad.size), int(limited.sum()), f, ids, blocks, details
    )


def _criterion(name: str, errors: np.ndarray, limit: float, seg: Segment) -> Criterion:
    """The worst factor of ``errors`` as a criterion, its ids in the detail."""
    nan = np.isnan(errors)
    f = int(np.flatnonzero(nan)[0]) if nan.any() else int(np.argmax(errors))
    n_bad = int(np.count_nonzero(~(errors <= limit)))
    i, j = (int(v) for v in seg.ids[f])
    return Criterion(
        name,
        float(errors[f]),
        limit,
        "",
        f"relative; worst {KIND_NAMES[seg.kind]} factor {f} ({i}, {j}); "
        f"{n_bad} of {errors.size} beyond tolerance",
    )


def _where(
    a: LinearizedSide,
    b: LinearizedSide,
    seg_a: Segment,
    seg_b: Segment,
    e: _Errors,
    f: int,
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Where factor ``f`` differs (block names) and both sides' numbers, from its
    unwhitened residual and Jacobian (each side's whitening undone with its own Ω)."""
    kind = seg_b.kind
    fmt: Any = {"float_kind": lambda v: f"{v:.6g}"}
    A_a, b_a, stray = gather(a.rows, a.cols, a.vals, a.b, seg_a)
    A_b, b_b, _ = gather(b.rows, b.cols, b.vals, b.b, seg_b)
    if stray[f] > 0 or e.stray[f] > 0:
        return ("structure",), (
            f"native has entries outside the factor's columns "
            f"(sum of squares {stray[f]:.3g}): it acts on other variables",
        )
    O_a, O_b = a.information[kind][f], b.information[kind][f]
    blocks: list[str] = []
    details = [
        f"AᵢᵀAᵢ native {np.array2string(e.H[0][f], formatter=fmt)}".replace("\n", " "),
        f"AᵢᵀAᵢ gtsam  {np.array2string(e.H[1][f], formatter=fmt)}".replace("\n", " "),
    ]
    if e.noise[f] > 0:
        blocks.append("Ω (the noise weights)")
        details.append(f"Ω native {np.array2string(O_a, formatter=fmt)}".replace("\n", " "))
        details.append(f"Ω gtsam  {np.array2string(O_b, formatter=fmt)}".replace("\n", " "))
    J, res = [], []
    for A, rhs, omega in ((A_a[f], b_a[f], O_a), (A_b[f], b_b[f], O_b)):
        try:
            R = np.linalg.cholesky(omega).T
        except np.linalg.LinAlgError:
            return tuple(blocks) or ("Ω (the noise weights)",), tuple(details)
        J.append(np.linalg.solve(R, A))
        res.append(-np.linalg.solve(R, rhs))
    scale_j = max(float(np.abs(J[1]).max()), SCALE_FLOOR)
    col = np.abs(J[0] - J[1]).max(axis=0) / scale_j
    if col.max() > 1e-9:
        names = COLUMN_NAMES[kind]
        blocks += [f"∂e/∂{names[c]}" for c in np.flatnonzero(col >= BLOCK_SHARE * col.max())]
    scale_e = max(float(np.abs(res[1]).max()), 1e-12)
    comp = np.abs(res[0] - res[1]) / scale_e
    if comp.max() > 1e-9:
        names = RESIDUAL_NAMES[kind]
        blocks += [f"residual {names[c]}" for c in np.flatnonzero(comp >= BLOCK_SHARE * comp.max())]
    details.append(
        f"e native {np.array2string(res[0], formatter=fmt)}, "
        f"gtsam {np.array2string(res[1], formatter=fmt)}"
    )
    return tuple(blocks), tuple(details)
