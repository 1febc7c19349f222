"""Per-factor linearization of a pose graph: native's whitened rows against GTSAM's own
``linearize`` of the same graph at the same point, by factor kind — the sides built here,
compared by `compare.checks.factor_linearization` (the rule shared with the course)::

    H_k = A_kᵀ A_k = J_kᵀ Ω_k J_k     g_k = A_kᵀ b_k = -J_kᵀ Ω_k e_k     (w × w, w,)
    information   max|H_a - H_b| / (δH_a + δH_b)      δH: each side's rounding bound
    gradient      max|g_a - g_b| / (δg_a + δg_b)
    structure     a's squared entries in the factor's rows outside its columns (none pass)
    noise         max|Ω_a - Ω_b| / max|Ω_b| (0 passes: both read the file's numbers)

Kinds and their local columns (``w``): the gauge prior (x0, y0, θ0), relative pose
(x_i, y_i, θ_i, x_j, y_j, θ_j), landmark-xy and bearing-range (x_i, y_i, θ_i, l_x, l_y).
With a fixed gauge pose 0 is no unknown: GTSAM's equality factor and its pose-0 columns are
left out.

Named: GTSAM 4.3's ``Pose2::LogmapDerivative`` is not the exact derivative for small
rotation errors (`native.pose_graph.factors.Derivative`): below 1e-5 rad it drops the O(a)
terms, above it its closed form cancels. A factor beyond the bound is *named* ("GTSAM's
approximate LogmapDerivative") when native's blocks with GTSAM's own formula
(``derivative='gtsam'``) match GTSAM's within the same bound, that formula's cancellation
included on both sides (`compare.checks.gtsam_logmap`, derived per factor from its rotation
error); otherwise it fails. A fault in native's Jacobian, residual or weights is in both of
native's variants, so it is never named. The table says how many factors are named.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import scipy.sparse

from native.pose_graph import se2
from native.pose_graph.factors import relative_pose
from native.schema.pose_graph import PoseGraph

from ..problem import FactorBlock, FactorKind
from ..tolerances import Tolerances
from . import factor_linearization as fl
from . import gtsam_logmap
from .agreement import Check, Criterion
from .criteria import json_float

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

BLOCK_SHARE = 0.5
"""A column is named in the diagnosis when its difference is at least this share of the
factor's largest column difference."""

SCALE_FLOOR = 1e-300
"""Guards the relative noise difference of an all-zero information against 0/0."""

NAMED_AS = "GTSAM's approximate LogmapDerivative"
"""What a named factor is explained by."""

PROBLEM_KINDS: dict[str, FactorKind] = {
    "prior": "prior",
    "relative_pose": "relative_pose",
    "landmark_xy": "landmark_in_frame",
    "bearing_range": "bearing_range",
}
"""Each kind as the problem model (`compare.problem.FactorKind`) names it."""

BOUND = "δH, δg from gamma_64 of each Jacobian column, the residual's rho and gamma_d"
"""What the information and gradient bounds are derived from (`factor_linearization`)."""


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

    @property
    def block(self) -> FactorBlock:
        """The kind's rows as the problem model's `FactorBlock`."""
        return FactorBlock(PROBLEM_KINDS[self.kind], self.size, self.row0, self.dim)

    @property
    def columns(self) -> np.ndarray:
        """Each factor's layout columns, (k, width) int64."""
        cols = [self.first[:, None] + np.arange(3)]
        if self.width2:
            cols.append(self.second[:, None] + np.arange(self.width2))
        return np.concatenate(cols, axis=1).astype(np.int64)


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
    """Factors beyond the bound and not named (failed)."""
    n_named: int
    """Factors beyond the bound named as GTSAM's approximate ``LogmapDerivative``."""
    worst: int | None
    """Index (within the kind) of the worst failing factor, None when none fails."""
    worst_ids: tuple[int, int] | None
    """``(i, j)`` variable indices of that factor (j = -1 for the prior)."""
    blocks: tuple[str, ...] = ()
    """Where the worst factor differs: ``∂e/∂θ_i``-style columns, ``residual e_θ``-style
    components, ``Ω`` (the noise weights) or ``structure``."""
    details: tuple[str, ...] = ()
    """Lines showing both sides' numbers for the worst factor."""
    worst_ratio: float = 0.0
    """The largest difference / bound over the kind's factors (named ones included)."""
    named_ratio: float = 0.0
    """Over the named factors, the largest difference / bound of native with GTSAM's
    formula against GTSAM (<= 1: what names them)."""

    @property
    def passed(self) -> bool:
        """Every factor of this kind agrees or is named."""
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
        """``relative-pose factors: ∂e/∂θ_i differs, worst edge 17→18 (3 of 4830 ...)``."""
        name = f"{KIND_NAMES[self.kind]} factors"
        if self.passed:
            named = ""
            if self.n_named:
                named = (
                    f", {self.n_named} named: {NAMED_AS} (native with GTSAM's formula matches "
                    f"GTSAM within {self.named_ratio:.2g} of the bound)"
                )
            return f"{name} agree ({self.n_factors}{named})"
        what = ", ".join(self.blocks) or ", ".join(c.name for c in self.criteria if not c.passed)
        verb = "differs" if len(self.blocks) == 1 else "differ"
        return (
            f"{name}: {what} {verb}, worst {self.factor_name()} "
            f"({self.n_mismatched} of {self.n_factors} factors beyond the rounding bound)"
        )

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "kind": self.kind,
            "n_factors": self.n_factors,
            "passed": self.passed,
            "n_mismatched": self.n_mismatched,
            "n_named": self.n_named,
            "worst_ratio": json_float(self.worst_ratio),
            "named_ratio": json_float(self.named_ratio),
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
    """One per kind: its worst difference / rounding bound (named when only named factors
    are beyond it)."""
    kinds: tuple[KindLinearization, ...] = field(default_factory=tuple)
    """The per-kind checks, in row order."""

    @property
    def differing(self) -> tuple[str, ...]:
        """Kinds that differ, in row order."""
        return tuple(k.kind for k in self.kinds if not k.passed)

    @property
    def n_named(self) -> int:
        """Factors named in all kinds."""
        return sum(k.n_named for k in self.kinds)

    def pretty_str(self) -> str:
        """One line per kind, then the worst factor's numbers of each differing kind."""
        lines = self._header("DISAGREE", "linearization")
        for k in self.kinds:
            lines.append(f"  {k.summary()}")
            lines += [f"    {d}" for d in k.details]
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {**self._json_head(), "kinds": [k.to_json_dict() for k in self.kinds]}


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
    values: dict[str, np.ndarray] = field(default_factory=dict)
    """Per kind, the variables' values in each factor's columns at the point, (k, w) [m,
    rad]; empty when the point is not known (the residual bound then lacks ``|A| |x|``)."""
    measured: dict[str, np.ndarray] = field(default_factory=dict)
    """Per kind, each measurement's whitened magnitude ``||W||₂ max|z|`` (k,)."""
    formula: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Per kind, the bounds (k, d, w), (k, d) on each entry of A's and b's error from
    GTSAM's ``LogmapDerivative`` and ``Logmap`` (`compare.checks.gtsam_logmap`); only for a
    side that evaluates them."""
    dropped: bool = False
    """GTSAM's ``sparseJacobian_``: entries up to 1e-12 read as 0."""


def native_side(
    A: scipy.sparse.sparray,
    b: np.ndarray,
    graph: PoseGraph,
    information: dict[str, np.ndarray],
    prior_pose: int = 0,
    *,
    point: tuple[np.ndarray, np.ndarray] | None = None,
    gtsam_formula: bool = False,
) -> LinearizedSide:
    """A native whitened system (``A (n_rows, n_cols)``, pose 0's columns absent with a
    fixed gauge) as a `LinearizedSide`; ``point`` (poses, landmarks) where it was
    linearized, the gauge prior at its first pose; ``gtsam_formula``: ``A`` takes GTSAM's
    ``LogmapDerivative`` (``derivative='gtsam'``), whose cancellation its bound carries."""
    coo = scipy.sparse.coo_array(A)
    shift = graph.layout.n_cols - A.shape[1]  # 3 with a fixed gauge, else 0
    segs = segments(graph, 0, prior_pose)
    side = LinearizedSide(
        coo.row.astype(np.int64),
        coo.col.astype(np.int64) + shift,
        coo.data,
        np.asarray(b, dtype=float),
        segs,
        information,
    )
    return _at_point(side, graph, point, gtsam_formula)


def gtsam_side(
    triplets: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    graph: PoseGraph,
    *,
    point: tuple[np.ndarray, np.ndarray] | None = None,
) -> LinearizedSide:
    """`slam_gtsam.pose_graph.linearize_pose_graph`'s output as a `LinearizedSide` (with a
    fixed gauge, the equality factor's rows and pose 0's columns left out); ``point`` as
    for `native_side`."""
    rows, cols, vals, b = triplets
    if graph.gauge == "fixed":
        keep = (rows >= 3) & (cols >= 3)
        rows, cols, vals, b = rows[keep] - 3, cols[keep], vals[keep], b[3:]
    info = table_information(graph)
    side = LinearizedSide(rows, cols, vals, b, segments(graph, 0), info, dropped=True)
    return _at_point(side, graph, point, True)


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


def _at_point(
    side: LinearizedSide,
    graph: PoseGraph,
    point: tuple[np.ndarray, np.ndarray] | None,
    gtsam_formula: bool,
) -> LinearizedSide:
    """``side`` with the point's values, magnitudes and (``gtsam_formula``) the formula's
    rounding bound per kind."""
    if point is None:
        return side
    poses, landmarks = (np.asarray(p, dtype=float) for p in point)
    x = graph.layout.join(poses, landmarks)
    tables = {
        "relative_pose": graph.relative_pose,
        "landmark_xy": graph.landmark_xy,
        "bearing_range": graph.bearing_range,
    }
    values: dict[str, np.ndarray] = {}
    measured: dict[str, np.ndarray] = {}
    formula: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for seg in side.segments:
        cols = seg.columns
        values[seg.kind] = np.where(cols >= 0, x[np.maximum(cols, 0)], 0.0)
        info = side.information[seg.kind]
        norm_w = np.sqrt(np.abs(np.linalg.eigvalsh(info)).max(axis=1, initial=0.0))
        z = poses[seg.ids[:, 0]] if seg.kind == "prior" else tables[seg.kind].z
        measured[seg.kind] = norm_w * np.abs(z).max(axis=1, initial=0.0)
        if gtsam_formula and seg.kind == "relative_pose" and seg.size:
            rp = graph.relative_pose
            e = relative_pose(poses[rp.i], poses[rp.j], rp.z, jacobians=False)[0]
            hx = se2.between(poses[rp.i], poses[rp.j])
            da = gtsam_logmap.angle_rounding(poses[rp.i, 2], poses[rp.j, 2], rp.z[:, 2])
            formula[seg.kind] = gtsam_logmap.jacobian_rounding(e, hx, info, da)
    return replace(side, values=values, measured=measured, formula=formula)


def _blocks(side: LinearizedSide, seg: Segment, with_formula: bool) -> fl.SideBlocks:
    """``side``'s blocks of ``seg``'s kind with their rounding bounds."""
    A, b, stray = fl.gather(side.rows, side.cols, side.vals, side.b, seg.block, seg.columns)
    values = side.values.get(seg.kind, np.zeros((seg.size, seg.width)))
    formula = side.formula.get(seg.kind) if with_formula else None
    return fl.side_blocks(
        A,
        b,
        stray,
        values,
        measured=side.measured.get(seg.kind),
        dropped=side.dropped,
        formula=formula,
    )


def compare_pose_graph_linearization(
    native: LinearizedSide,
    reference: LinearizedSide,
    tol: Tolerances | None = None,
    *,
    gtsam_formula: LinearizedSide | None = None,
    labels: tuple[str, str] = ("native", "gtsam"),
) -> PoseGraphLinearizationCheck:
    """Compare two whitened pose-graph systems factor by factor, by kind.

    Parameters
    ----------
    native : LinearizedSide
        The first side (`native_side`, exact derivative).
    reference : LinearizedSide
        GTSAM's (`gtsam_side`), at the same point.
    tol : Tolerances, optional
        Unused: every bound is derived (`compare.checks.factor_linearization`).
    gtsam_formula : LinearizedSide, optional
        The first side linearized with GTSAM's ``LogmapDerivative`` formula
        (``native_side(..., gtsam_formula=True)``): a factor beyond the bound whose blocks
        here match GTSAM's within the bound (the formula's cancellation included) is named.
    labels : (str, str)

    Returns
    -------
    PoseGraphLinearizationCheck
    """
    del tol
    kinds = []
    for seg_b in reference.segments:
        if seg_b.size == 0:
            continue
        kinds.append(_kind_check(native, reference, seg_b, gtsam_formula))
    criteria = tuple(_kind_criterion(k) for k in kinds)
    return PoseGraphLinearizationCheck(labels[0], labels[1], criteria, tuple(kinds))


def _kind_criterion(k: KindLinearization) -> Criterion:
    """One kind as one criterion: its worst ratio against 1, named when it passes only by
    its named factors."""
    value = k.worst_ratio if k.passed else max((c.value for c in k.criteria[:2]), default=0.0)
    accepted = None
    if k.n_named or not k.passed:
        accepted = k.passed
    return Criterion(KIND_NAMES[k.kind], value, 1.0, "", k.summary(), accepted=accepted)


def _noise(a: LinearizedSide, b: LinearizedSide, kind: str) -> np.ndarray:
    """``max|Ω_a - Ω_b| / max|Ω_b|`` per factor (k,)."""
    O_a, O_b = a.information[kind], b.information[kind]
    scale = np.maximum(np.abs(O_b).max(axis=(1, 2), initial=0.0), SCALE_FLOOR)
    return np.asarray(np.abs(O_a - O_b).max(axis=(1, 2), initial=0.0) / scale)


def _kind_check(
    native: LinearizedSide,
    reference: LinearizedSide,
    seg_b: Segment,
    gtsam_formula: LinearizedSide | None,
) -> KindLinearization:
    """`KindLinearization` of one kind (see `compare_pose_graph_linearization`)."""
    seg_a = next(s for s in native.segments if s.kind == seg_b.kind)
    ref = _blocks(reference, seg_b, False)
    exact = fl.compare_blocks(_blocks(native, seg_a, False), ref)
    formula = None
    if gtsam_formula is not None:
        seg_g = next(s for s in gtsam_formula.segments if s.kind == seg_b.kind)
        ref_f = _blocks(reference, seg_b, True)
        formula = fl.compare_blocks(_blocks(gtsam_formula, seg_g, True), ref_f)
    noise = _noise(native, reference, seg_b.kind)
    v = fl.verdicts(exact, formula)
    failed = v.failed | ~(noise <= 0.0)
    named = v.named & ~failed
    where = _where_worst(seg_b, v.ratio)
    criteria = (
        fl.criterion("information AᵢᵀAᵢ", exact.information, v, where, NAMED_AS, BOUND),
        fl.criterion("gradient Aᵢᵀbᵢ", exact.gradient, v, where, NAMED_AS, BOUND),
        Criterion(
            "structure",
            fl.worst_of(exact.structure),
            0.0,
            "",
            "squares of entries outside the factor's columns: rounding creates none",
        ),
        Criterion(
            "noise Ω",
            fl.worst_of(noise),
            0.0,
            "",
            "relative; both sides whiten with the file's own numbers, no arithmetic between",
        ),
    )
    bad = np.flatnonzero(failed)
    n = (seg_b.kind, seg_b.size, criteria, int(bad.size), int(named.sum()))
    worst_ratio = fl.worst_of(v.ratio)
    named_ratio = fl.worst_of(formula.worst, named) if formula is not None and named.any() else 0.0
    if bad.size == 0:
        return KindLinearization(*n, None, None, worst_ratio=worst_ratio, named_ratio=named_ratio)
    pick = np.where(np.isnan(v.ratio[bad]), np.inf, v.ratio[bad] + noise[bad])
    f = int(bad[fl.worst_index(pick)])
    blocks, details = _where(native, reference, seg_a, seg_b, exact, noise, f)
    ids = (int(seg_b.ids[f, 0]), int(seg_b.ids[f, 1]))
    return KindLinearization(
        *n, f, ids, blocks, details, worst_ratio=worst_ratio, named_ratio=named_ratio
    )


def _where_worst(seg: Segment, ratio: np.ndarray) -> str:
    """``worst relative-pose factor 3 (4, 5)`` for the kind's largest ratio."""
    if ratio.size == 0:
        return "no factors"
    f = fl.worst_index(ratio)
    i, j = (int(v) for v in seg.ids[f])
    return f"worst {KIND_NAMES[seg.kind]} factor {f} ({i}, {j})"


def _where(
    a: LinearizedSide,
    b: LinearizedSide,
    seg_a: Segment,
    seg_b: Segment,
    e: fl.BlockComparison,
    noise: np.ndarray,
    f: int,
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Where factor ``f`` differs (block names) and both sides' numbers, from its
    unwhitened residual and Jacobian (each side's whitening undone with its own Ω)."""
    kind = seg_b.kind
    fmt: Any = {"float_kind": lambda v: f"{v:.6g}"}
    sa, sb = _blocks(a, seg_a, False), _blocks(b, seg_b, False)
    if sa.stray[f] > 0:
        return ("structure",), (
            f"native has entries outside the factor's columns "
            f"(sum of squares {sa.stray[f]:.3g}): it acts on other variables",
        )
    O_a, O_b = a.information[kind][f], b.information[kind][f]
    blocks: list[str] = []
    details = [
        f"AᵢᵀAᵢ native {np.array2string(e.H[0][f], formatter=fmt)}".replace("\n", " "),
        f"AᵢᵀAᵢ gtsam  {np.array2string(e.H[1][f], formatter=fmt)}".replace("\n", " "),
    ]
    if noise[f] > 0:
        blocks.append("Ω (the noise weights)")
        details.append(f"Ω native {np.array2string(O_a, formatter=fmt)}".replace("\n", " "))
        details.append(f"Ω gtsam  {np.array2string(O_b, formatter=fmt)}".replace("\n", " "))
    J, res, R = [], [], []
    for s, omega in ((sa, O_a), (sb, O_b)):
        try:
            R.append(np.linalg.cholesky(omega).T)
        except np.linalg.LinAlgError:
            return tuple(blocks) or ("Ω (the noise weights)",), tuple(details)
        J.append(np.linalg.solve(R[-1], s.A[f]))
        res.append(-np.linalg.solve(R[-1], s.b[f]))
    # whitened by the reference's R: a column (component) is named when it is beyond both
    # sides' rounding and among the largest differences
    dJ = np.abs(R[1] @ (J[0] - J[1]))
    if e.information[f] > 1.0:
        bound = sa.A_rounding[f] + sb.A_rounding[f]
        names = COLUMN_NAMES[kind]
        blocks += [f"∂e/∂{names[c]}" for c in _named(dJ.max(axis=0), _over(dJ, bound).max(axis=0))]
    de = np.abs(R[1] @ (res[0] - res[1]))
    if e.gradient[f] > 1.0:
        names = RESIDUAL_NAMES[kind]
        named = _named(de, _over(de, sa.b_rounding[f] + sb.b_rounding[f]))
        blocks += [f"residual {names[c]}" for c in named]
    details.append(
        f"e native {np.array2string(res[0], formatter=fmt)}, "
        f"gtsam {np.array2string(res[1], formatter=fmt)}"
    )
    return tuple(blocks), tuple(details)


def _over(diff: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """``diff / bound``, 0 where ``diff`` is 0 (inf where only the bound is)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(diff == 0.0, 0.0, diff / bound)


def _named(diff: np.ndarray, ratio: np.ndarray) -> np.ndarray:
    """Indices whose ``ratio`` is beyond 1 and whose ``diff`` is at least `BLOCK_SHARE` of
    the largest such."""
    beyond = ratio > 1.0
    if not beyond.any():
        return np.zeros(0, dtype=np.int64)
    top = float(diff[beyond].max())
    return np.flatnonzero(beyond & (diff >= BLOCK_SHARE * top))
