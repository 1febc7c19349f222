"""Recognising what is wrong in a student's blocks, not only that something is.

Each diagnosis is a *hypothesis* about the mistake, turned into the blocks it would
produce, and tested on the failing measurements (`blocks.block_errors` within
`HYPOTHESIS_RTOL`). A measurement is explained by the first hypothesis that reproduces it;
the report names each hypothesis with how many measurements it explains and an example.

Placement (rows, columns), tested by cutting the student's rows elsewhere::

    row offset       measurement q sits in row pair q + d (d = ±1..±3): the rows it should
                     own are left zero or overwritten by another measurement
    same rows        every measurement of a kind written into one row pair
    wrong column     pose/landmark indices swapped, landmark offset missing or using
                     n_landmarks, index off by one

Values (right rows and columns), tested against rebuilt blocks ``G = Hᵀ C⁻¹ H``,
``g = Hᵀ C⁻¹ e`` (``H`` unwhitened, ``e = z - h``)::

    wrong covariance        C = the other measurement's Σ
    missing whitening       C = I
    Σ⁻¹ for Σ^{-1/2}        C = Σ²        (A = Σ⁻¹ H)
    Σ^{1/2} for Σ^{-1/2}    C = Σ⁻¹
    b (or A) not whitened   g = Hᵀ Σ^{-1/2} e  (or G = HᵀH)
    sign flip               g = -g_ref; one variable's half negated
    bearing row sign        H with its bearing (or range) row negated
    bearing not wrapped     e with the raw bearing difference
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from native.noise import sqrt_information

from .blocks import Cut, FactorTable, StudentRows, block_errors, cut
from .tolerances import HYPOTHESIS_RTOL

MAX_EXAMPLES = 3
"""Failing measurements named per diagnosis."""

ROW_SHIFTS: tuple[int, ...] = (-1, 1, -2, 2, -3, 3)
"""Row-pair offsets tried for the row-offset diagnosis (most likely first)."""


@dataclass(frozen=True)
class Finding:
    """One recognised pattern among the failing measurements of a kind."""

    name: str
    """Short name of the pattern (``wrong covariance``)."""
    message: str
    """The sentence for the report card."""
    count: int
    """Failing measurements it explains."""


@dataclass(frozen=True)
class Hypothesis:
    """A suspected mistake: where the student's blocks would be, and what they would hold."""

    name: str
    """Short name (``row offset``)."""
    message: Callable[[np.ndarray], str]
    """Sentence for the explained measurements (indices into the table)."""
    pairs: np.ndarray
    """Student row pair to cut for each failing measurement, shape (m,)."""
    columns: np.ndarray
    """Columns to cut at, shape (m, 4)."""
    gram: np.ndarray
    """Expected ``AᵢᵀAᵢ`` under the hypothesis, shape (m, 4, 4)."""
    grad: np.ndarray
    """Expected ``Aᵢᵀbᵢ``, shape (m, 4)."""
    valid: np.ndarray | None = None
    """Measurements the hypothesis applies to (others cannot match), shape (m,)."""


def _info_blocks(H: np.ndarray, C_inv: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Hᵀ C⁻¹ H`` and ``Hᵀ C⁻¹ e`` for a stack of H (m, 2, 4), one C⁻¹ (2, 2), e (m, 2)."""
    gram = np.einsum("kri,rs,ksj->kij", H, C_inv, H)
    grad = np.einsum("kri,rs,ks->ki", H, C_inv, e)
    return gram, grad


def _ids(table: FactorTable, ks: np.ndarray) -> str:
    shown = "; ".join(table.describe(int(k)) for k in ks[:MAX_EXAMPLES])
    more = f" and {ks.size - MAX_EXAMPLES} more" if ks.size > MAX_EXAMPLES else ""
    return shown + more


def _rows(p: int) -> str:
    return f"rows {2 * p}–{2 * p + 1}"


def diagnose(
    table: FactorTable,
    student: StudentRows,
    failing: np.ndarray,
    *,
    kind: str,
    sigma_odom: np.ndarray,
    sigma_landmark: np.ndarray,
    n_poses: int,
    n_landmarks: int,
    student_cut: Cut,
) -> list[Finding]:
    """Explain the failing measurements of one kind.

    Parameters
    ----------
    table : FactorTable
        The reference.
    student : StudentRows
        The student's system.
    failing : ndarray of int
        Indices (into ``table``) of the failing measurements, all of kind ``kind``.
    kind : {'prior', 'odometry', 'observation'}
    sigma_odom, sigma_landmark : ndarray, shape (2, 2)
    n_poses, n_landmarks : int
    student_cut : Cut
        The student's rows cut at the reference columns (from `blocks.compare_factors`).

    Returns
    -------
    list of Finding
        Recognised patterns, most explained first; an "unrecognised" finding for the rest.
    """
    failing = np.asarray(failing, dtype=np.int64)
    if failing.size == 0:
        return []
    left = failing.copy()
    findings: list[Finding] = []
    n_pairs_student = student.shape[0] // 2

    # -- Same rows: every measurement of this kind written into one row pair. ----------
    group = np.flatnonzero(table.kind == kind)
    if kind != "prior" and group.size > 2:
        empty = student_cut.empty[group]
        if empty.sum() >= group.size - 1 and failing.size >= group.size - 1:
            holders = _holders(table, student, group, np.arange(n_pairs_student))
            where = f"the same rows ({_rows(holders[0][0])})" if holders else "no rows at all"
            survivor = f"; only {table.describe(holders[0][1])} survives there" if holders else ""
            findings.append(
                Finding(
                    "same rows",
                    f"{kind} rows left zero: every {kind} is written into {where} (the row index "
                    f"does not advance with the measurement){survivor}",
                    int(left.size),
                )
            )
            return findings

    rows, columns = _placement_hypotheses(table, left, kind, n_poses, n_landmarks)
    values = _value_hypotheses(table, left, kind, sigma_odom, sigma_landmark)
    # Values before columns: for the linear model, the robot/landmark column swap and the
    # sign flip are the same matrix, and the sign flip is the likelier story.
    hypotheses = rows + values + columns
    explained = np.zeros(left.size, dtype=bool)
    for hyp in hypotheses:
        todo = ~explained if hyp.valid is None else ~explained & hyp.valid
        if not todo.any():
            continue
        idx = np.flatnonzero(todo)
        c = cut(student, hyp.pairs[idx], hyp.columns[idx])
        moved = hyp.name == "row offset"
        # A moved measurement may share its new rows with leftovers of the one it
        # overwrote (COO entries add up): judge it at its own columns only.
        err = block_errors(
            c.gram,
            c.grad,
            hyp.gram[idx],
            hyp.grad[idx],
            None if moved else c.stray_energy,
            None if moved else c.stray_grad,
        )
        ok = (err.gram <= HYPOTHESIS_RTOL) & (err.grad <= HYPOTHESIS_RTOL)
        if moved:
            ok &= ~c.empty  # an empty pair holds nothing
        if not ok.any():
            continue
        hit = idx[ok]
        explained[hit] = True
        findings.append(Finding(hyp.name, hyp.message(left[hit]), int(hit.size)))

    # -- Rows that hold nothing, and what the others hold instead. ----------------------
    empty = student_cut.empty[left]
    if empty.any():
        ks = left[empty]
        findings.append(
            Finding(
                "rows left zero",
                f"{ks.size} {kind} row pair(s) left zero: the rows of {_ids(table, ks)} "
                f"({_rows(int(ks[0]))}, ...) hold nothing",
                int((empty & ~explained).sum()),
            )
        )
    occupied = left[~explained & ~empty]
    if occupied.size:
        held = _holders(table, student, group, occupied)
        if held:
            text = "; ".join(
                f"{_rows(int(p))} ({table.describe(int(p))}) hold {table.describe(int(q))}"
                for p, q in held[:MAX_EXAMPLES]
            )
            more = f" and {len(held) - MAX_EXAMPLES} more" if len(held) > MAX_EXAMPLES else ""
            findings.append(
                Finding(
                    "overwritten",
                    f"{len(held)} {kind} row pair(s) overwritten by another measurement "
                    f"(wrong row offset): {text}{more}",
                    len(held),
                )
            )
            occupied = occupied[~np.isin(occupied, [p for p, _ in held])]
        if occupied.size:
            findings.append(_unrecognised(table, student_cut, occupied, kind))
    return sorted(findings, key=lambda f: -f.count)


def _holders(
    table: FactorTable, student: StudentRows, candidates: np.ndarray, pairs: np.ndarray
) -> list[tuple[int, int]]:
    """(pair, measurement) for each student row pair in ``pairs`` that holds, exactly, a
    reference measurement other than its own (searched at offsets ±1..±3 and among
    ``candidates``)."""
    pairs = np.asarray(pairs, dtype=np.int64)
    if pairs.size == 0:
        return []
    gram, grad = table.gram, table.grad
    found: dict[int, int] = {}
    offsets = np.array([d for d in ROW_SHIFTS], dtype=np.int64)
    cand_p = np.repeat(pairs, offsets.size)
    cand_q = cand_p + np.tile(offsets, pairs.size)
    # Also "everything in one pair": the pair holds the last measurement of the group.
    if candidates.size:
        cand_p = np.concatenate([cand_p, pairs])
        cand_q = np.concatenate([cand_q, np.full(pairs.size, candidates[-1])])
    ok = (cand_q >= 0) & (cand_q < table.n) & (cand_q != cand_p)
    cand_p, cand_q = cand_p[ok], cand_q[ok]
    c = cut(student, cand_p, table.columns[cand_q])
    err = block_errors(c.gram, c.grad, gram[cand_q], grad[cand_q])
    match = (err.gram <= HYPOTHESIS_RTOL) & (err.grad <= HYPOTHESIS_RTOL) & ~c.empty
    for p, q in zip(cand_p[match].tolist(), cand_q[match].tolist(), strict=True):
        found.setdefault(p, q)
    return sorted(found.items())


def _placement_hypotheses(
    table: FactorTable, ks: np.ndarray, kind: str, n_poses: int, n_landmarks: int
) -> tuple[list[Hypothesis], list[Hypothesis]]:
    """Row-offset hypotheses, and wrong-column hypotheses."""
    gram, grad, cols = table.gram[ks], table.grad[ks], table.columns[ks]
    out: list[Hypothesis] = []
    columns: list[Hypothesis] = []
    for d in ROW_SHIFTS:

        def shifted(hit: np.ndarray, d: int = d) -> str:
            q = int(hit[0])
            way = "earlier" if d < 0 else "later"
            return (
                f"row offset off by {abs(d)} measurement(s): {hit.size} {kind} block(s) sit "
                f"{2 * abs(d)} rows {way} than the course's order, e.g. "
                f"{table.describe(q)} is in {_rows(q + d)} instead of {_rows(q)}"
                + (
                    f", overwriting {table.describe(q + d)}"
                    if 0 <= q + d < table.n and table.kind[q + d] != kind
                    else ""
                )
            )

        out.append(Hypothesis("row offset", shifted, ks + d, cols, gram, grad))
    if kind == "prior":
        return out, columns
    pose, other = table.pose_id[ks], table.other_id[ks]
    lm0 = 2 * n_poses

    def blocks(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.column_stack([first, first + 1, second, second + 1]).astype(np.int64)

    if kind == "observation":
        candidates = [
            (
                "landmark j placed at pose j's columns (the 2·n_poses landmark offset is missing)",
                blocks(2 * pose, 2 * other),
            ),
            (
                "pose and landmark indices swapped (pose columns from j, landmark columns from i)",
                blocks(2 * other, lm0 + 2 * pose),
            ),
            (
                "landmark columns start at 2·n_landmarks instead of 2·n_poses",
                blocks(2 * pose, 2 * n_landmarks + 2 * other),
            ),
            (
                "landmark index off by one (columns of landmark j-1)",
                blocks(2 * pose, lm0 + 2 * (other - 1)),
            ),
            (
                "landmark index off by one (columns of landmark j+1)",
                blocks(2 * pose, lm0 + 2 * (other + 1)),
            ),
            (
                "pose index off by one (columns of pose i-1)",
                blocks(2 * (pose - 1), lm0 + 2 * other),
            ),
            (
                "pose index off by one (columns of pose i+1)",
                blocks(2 * (pose + 1), lm0 + 2 * other),
            ),
        ]
    else:  # odometry t: poses (t, t+1)
        candidates = [
            ("odometry columns off by one pose (poses t+1, t+2)", blocks(2 * other, 2 * other + 2)),
            ("odometry columns off by one pose (poses t-1, t)", blocks(2 * pose - 2, 2 * pose)),
            ("odometry poses swapped (columns of t+1, then t)", blocks(2 * other, 2 * pose)),
        ]
    n_cols = 2 * (n_poses + n_landmarks)
    for text, c in candidates:
        valid = np.all((c >= 0) & (c < n_cols), axis=1) & np.any(c != cols, axis=1)

        def wrong_column(hit: np.ndarray, text: str = text) -> str:
            return f"wrong column: {text}; {hit.size} {kind} block(s), e.g. {_ids(table, hit)}"

        columns.append(Hypothesis("wrong column", wrong_column, ks, c, gram, grad, valid))
    return out, columns


def _value_hypotheses(
    table: FactorTable,
    ks: np.ndarray,
    kind: str,
    sigma_odom: np.ndarray,
    sigma_landmark: np.ndarray,
) -> list[Hypothesis]:
    cols = table.columns[ks]
    gram_r, grad_r = table.gram[ks], table.grad[ks]
    H, e, e_raw = table.H[ks], table.error[ks], table.raw_error[ks]
    out: list[Hypothesis] = []

    def hyp(name: str, text: str, gram: np.ndarray, grad: np.ndarray, valid=None) -> None:
        def message(hit: np.ndarray) -> str:
            return f"{text}; {hit.size} {kind} block(s), e.g. {_ids(table, hit)}"

        out.append(Hypothesis(name, message, ks, cols, gram, grad, valid))

    if kind == "prior":
        return out
    own, other = (
        (sigma_odom, sigma_landmark) if kind == "odometry" else (sigma_landmark, sigma_odom)
    )
    own_name, other_name = (
        ("Σ_odom", "Σ_landmark") if kind == "odometry" else ("Σ_landmark", "Σ_odom")
    )
    ratio = np.trace(own) / np.trace(other)
    if not np.allclose(own, other, rtol=1e-12, atol=0):
        g, v = _info_blocks(H, np.linalg.inv(other), e)
        hyp(
            "wrong covariance",
            f"wrong covariance: {kind} rows whitened with {other_name} instead of {own_name} "
            f"(AᵀA off by a factor {ratio:.3g} = tr {own_name} / tr {other_name})",
            g,
            v,
        )
        g, v = _info_blocks(H, np.linalg.inv(other @ other), e)
        hyp(
            "wrong covariance",
            f"wrong covariance: {kind} rows whitened with {other_name}⁻¹ (instead of "
            f"{own_name}^(-1/2))",
            g,
            v,
        )
    eye = np.eye(2)
    W = sqrt_information(own)
    g, v = _info_blocks(H, eye, e)
    hyp(
        "missing whitening",
        f"missing whitening: {kind} rows are H and z - h(x) without {own_name}^(-1/2) "
        f"(AᵀA off by a factor ~{np.trace(own) / 2:.3g} = tr {own_name} / 2)",
        g,
        v,
    )
    g, v = _info_blocks(H, np.linalg.inv(own @ own), e)
    hyp(
        "whitening power",
        f"whitened with {own_name}⁻¹ instead of {own_name}^(-1/2) (A = Σ⁻¹ H, b = Σ⁻¹ (z - h))",
        g,
        v,
    )
    g, v = _info_blocks(H, own, e)
    hyp(
        "whitening power",
        f"whitened with {own_name}^(1/2) instead of {own_name}^(-1/2)",
        g,
        v,
    )
    hyp(
        "missing whitening",
        f"b not whitened: the {kind} rows of A are whitened but b holds z - h(x) without "
        f"{own_name}^(-1/2)",
        gram_r,
        np.einsum("kri,rs,ks->ki", H, W, e),
    )
    hyp(
        "missing whitening",
        f"A not whitened: b holds {own_name}^(-1/2) (z - h(x)) but the {kind} rows of A are "
        "H without it",
        np.einsum("kri,krj->kij", H, H),
        np.einsum("kri,rs,ks->ki", H, W, e),
    )
    hyp(
        "sign flip",
        f"sign flip: AᵀA matches but Aᵀb has the opposite sign: the {kind} Jacobian is -H "
        "(or b = h(x) - z instead of z - h(x); for a function of l - r, as both of the "
        "course's measurements are, also what swapping the two variables' columns gives)",
        gram_r,
        -grad_r,
    )
    first, second = np.diag([-1.0, -1.0, 1.0, 1.0]), np.diag([1.0, 1.0, -1.0, -1.0])
    names = ("pose t", "pose t+1") if kind == "odometry" else ("robot", "landmark")
    for D, who in ((first, names[0]), (second, names[1])):
        flipped = D @ gram_r @ D
        hyp(
            "sign flip",
            f"sign flip: the {who} half of the {kind} Jacobian has the wrong sign",
            flipped,
            np.einsum("ij,kj->ki", D, grad_r),
        )
        hyp(
            "sign flip",
            f"sign flip: the {names[1] if who == names[0] else names[0]} half of the {kind} "
            "Jacobian has the wrong sign (and b = h - z)",
            flipped,
            -np.einsum("ij,kj->ki", D, grad_r),
        )
    if kind == "observation":
        info = np.linalg.inv(own)
        for row, what in ((0, "bearing"), (1, "range")):
            S = np.eye(2)
            S[row, row] = -1.0
            Hs = np.einsum("rs,ksj->krj", S, H)
            g, v = _info_blocks(Hs, info, e)
            hyp(
                "sign flip",
                f"sign flip: the {what} row of the measurement Jacobian has the wrong sign",
                g,
                v,
            )
        e_pi = e.copy()
        e_pi[:, 0] = np.mod(e[:, 0] + 2 * np.pi, 2 * np.pi) - np.pi
        g, v = _info_blocks(H, info, e_pi)
        hyp(
            "bearing off by π",
            "the predicted bearing is off by π (arctan(dy/dx) instead of arctan2(dy, dx), or "
            "the angle from the landmark to the robot)",
            gram_r,
            v,
        )
        e_02 = e.copy()
        e_02[:, 0] = np.mod(e[:, 0], 2 * np.pi)
        g, v = _info_blocks(H, info, e_02)
        hyp(
            "bearing wrapped to [0, 2π)",
            "bearing residual wrapped to [0, 2π) instead of [-π, π) (check warp2pi)",
            gram_r,
            v,
            e[:, 0] < 0,
        )
        unwrapped = np.abs(e_raw[:, 0] - e[:, 0]) > 1.0
        g, v = _info_blocks(H, info, e_raw)
        hyp(
            "bearing not wrapped",
            "bearing residual not wrapped: z_bearing - h_bearing is used as is instead of "
            "warp2pi(...) (the residual is off by a multiple of 2π)",
            gram_r,
            v,
            unwrapped,
        )
    return out


def _unrecognised(table: FactorTable, c: Cut, ks: np.ndarray, kind: str) -> Finding:
    gram_r, grad_r = table.gram[ks], table.grad[ks]
    errs = block_errors(
        c.gram[ks], c.grad[ks], gram_r, grad_r, c.stray_energy[ks], c.stray_grad[ks]
    )
    ok_gram = errs.gram <= HYPOTHESIS_RTOL
    tr_s = np.trace(c.gram[ks], axis1=1, axis2=2)
    tr_r = np.trace(gram_r, axis1=1, axis2=2)
    ratio = np.median(tr_s / np.where(tr_r > 0, tr_r, 1.0))
    if ok_gram.all():
        what = "AᵀA matches GTSAM's but Aᵀb does not: the rows of b are wrong"
    elif (c.stray_energy[ks] > 0).any():
        what = "entries outside the measurement's columns (wrong column)"
    elif not (errs.grad <= HYPOTHESIS_RTOL).any():
        what = f"AᵀA off by a factor ~{ratio:.3g} (trace ratio) and Aᵀb wrong"
    else:
        what = f"AᵀA off by a factor ~{ratio:.3g} (trace ratio)"
    return Finding(
        "unrecognised",
        f"{ks.size} {kind} block(s) differ in a way no diagnosis recognises: {what}; "
        f"e.g. {_ids(table, ks)}",
        int(ks.size),
    )
