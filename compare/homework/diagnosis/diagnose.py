"""Recognising what is wrong in a student's blocks, not only that something is.

Each diagnosis is a *hypothesis* about the mistake (`hypotheses`: the families, listed),
turned into the blocks it would produce and tested on the failing measurements
(`blocks.block_errors` within `HYPOTHESIS_RTOL`). A measurement is explained by the first
hypothesis that reproduces it; the report names each hypothesis with how many
measurements it explains, an example and the evidence (how exactly it reproduces them,
and the ratio of ``AᵀA`` traces). The search is bounded: when nothing matches, the card
says how many hypotheses of which families were tried, and which came closest.

Order of the search (the likelier story first where two hypotheses give the same blocks)::

    row placement    measurement q in row pair q + d (d = ±1..±3)
    signs, bearings  b = h - z, a half of H negated, a row of H negated, bearing off by π,
                     wrapped to [0, 2π), not wrapped, range residual wrapped
    whitening        A = W_A H, b = W_b e over every pair (W_A, W_b) of the family
    rows             one entry of A or b negated, halves transposed, parts kept
    columns          swapped / shifted / 1-based indices

The structure of ``A`` (non-zeros per block against the course's ``Σ^{-1/2} H``) is added
as evidence when it differs.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from native.course.noise import sqrt_information

from ..checks.blocks import Cut, FactorTable, StudentRows, block_errors, cut
from ..tolerances import HYPOTHESIS_RTOL
from .hypotheses import (
    Hypothesis,
    counted,
    covariance_names,
    placement_hypotheses,
    row_hypotheses,
    sign_and_bearing_hypotheses,
    whitening_family,
)

MAX_EXAMPLES = 3
"""Failing measurements named per diagnosis."""

ROW_SHIFTS: tuple[int, ...] = (-1, 1, -2, 2, -3, 3)
"""Row-pair offsets tried for the row-offset diagnosis (most likely first)."""

NNZ_RTOL = 1e-12
"""An entry of the course's ``Σ^{-1/2} H`` below this fraction of the block's largest is a
structural zero (for the non-zero pattern evidence)."""


@dataclass(frozen=True)
class Finding:
    """One recognised pattern among the failing measurements of a kind."""

    name: str
    """Short name of the pattern (``wrong covariance``)."""
    message: str
    """The sentence for the report card."""
    count: int
    """Failing measurements it explains."""


@dataclass
class _Search:
    """Bookkeeping of one search: what was tried, what came closest."""

    tried: Counter[str]
    best: tuple[float, str] = (np.inf, "")

    def saw(self, name: str, errors: np.ndarray, label: str, count: int = 1) -> None:
        self.tried[name] += count
        if errors.size:
            e = float(np.median(errors))
            if e < self.best[0]:
                self.best = (e, label)


def _rows_blocks(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``JᵀJ`` and ``Jᵀr`` of rows J (m, 2, 4), r (m, 2)."""
    return np.einsum("kri,krj->kij", J, J), np.einsum("kri,kr->ki", J, r)


def _ids(table: FactorTable, ks: np.ndarray) -> str:
    shown = "; ".join(table.describe(int(k)) for k in ks[:MAX_EXAMPLES])
    more = f" and {ks.size - MAX_EXAMPLES} more" if ks.size > MAX_EXAMPLES else ""
    return shown + more


def _rows(p: int) -> str:
    return f"rows {2 * p}–{2 * p + 1}"


def _evidence(err: np.ndarray, gram_s: np.ndarray, gram_r: np.ndarray) -> str:
    """`` [reproduced to 3e-16, AᵀA trace ratio to GTSAM's 0.944]``."""
    tr_s = np.trace(gram_s, axis1=1, axis2=2)
    tr_r = np.trace(gram_r, axis1=1, axis2=2)
    ratio = float(np.median(tr_s / np.where(tr_r > 0, tr_r, 1.0)))
    return f" [reproduced to {float(np.max(err)):.0e}, AᵀA trace ratio to GTSAM's {ratio:.4g}]"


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
        Recognised patterns, most explained first; an "unrecognised" finding for the rest
        (naming the hypotheses tried and the closest).
    """
    failing = np.asarray(failing, dtype=np.int64)
    if failing.size == 0:
        return []
    left = failing.copy()
    findings: list[Finding] = []

    group = np.flatnonzero(table.kind == kind)
    same = _same_rows(table, student, failing, kind, group, student_cut)
    if same is not None:
        return [same]
    search = _Search(Counter())

    def describe(hit: np.ndarray) -> str:
        return _ids(table, hit)

    rows, columns = placement_hypotheses(
        table, left, kind, n_poses, n_landmarks, ROW_SHIFTS, describe
    )
    explained = np.zeros(left.size, dtype=bool)
    sigmas = (sigma_odom, sigma_landmark)
    values = sign_and_bearing_hypotheses(table, left, kind, *sigmas, describe)
    findings += _run(table, student, left, kind, rows + values, explained, search)
    if kind != "prior":
        findings += _whitening_search(table, left, kind, *sigmas, student_cut, explained, search)
        own, _ = covariance_names(kind)
        W = sqrt_information(sigma_odom if kind == "odometry" else sigma_landmark)
        row_hyps = [
            Hypothesis(name, counted(text, kind, describe), left, table.columns[left], *blocks)
            for name, text, J, r in row_hypotheses(table, left, kind, W, own)
            for blocks in [_rows_blocks(J, r)]
        ]
        findings += _run(table, student, left, kind, row_hyps + columns, explained, search)
    else:
        findings += _prior_findings(table, student_cut, left, explained)

    findings += _leftovers(table, student, student_cut, left, kind, group, explained, search)
    structure = _structure(table, student_cut, left, kind, sigma_odom, sigma_landmark)
    return sorted(findings, key=lambda f: -f.count) + structure


def _same_rows(
    table: FactorTable,
    student: StudentRows,
    failing: np.ndarray,
    kind: str,
    group: np.ndarray,
    student_cut: Cut,
) -> Finding | None:
    """Every measurement of this kind written into one row pair, or None."""
    if kind == "prior" or group.size <= 2:
        return None
    empty = student_cut.empty[group]
    if not (empty.sum() >= group.size - 1 and failing.size >= group.size - 1):
        return None
    holders = _holders(table, student, group, np.arange(student.shape[0] // 2))
    where = f"the same rows ({_rows(holders[0][0])})" if holders else "no rows at all"
    survivor = f"; only {table.describe(holders[0][1])} survives there" if holders else ""
    return Finding(
        "same rows",
        f"{kind} rows left zero: every {kind} is written into {where} (the row index "
        f"does not advance with the measurement){survivor}",
        int(failing.size),
    )


def _leftovers(
    table: FactorTable,
    student: StudentRows,
    student_cut: Cut,
    left: np.ndarray,
    kind: str,
    group: np.ndarray,
    explained: np.ndarray,
    search: _Search,
) -> list[Finding]:
    """Rows that hold nothing, and what the others hold instead; the rest unrecognised."""
    findings: list[Finding] = []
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
            findings.append(_unrecognised(table, student_cut, occupied, kind, search))
    return findings


def _run(
    table: FactorTable,
    student: StudentRows,
    left: np.ndarray,
    kind: str,
    hypotheses: list[Hypothesis],
    explained: np.ndarray,
    search: _Search,
) -> list[Finding]:
    """Try ``hypotheses`` in order on the unexplained measurements (updates ``explained``)."""
    findings = []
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
        worst = np.maximum(err.gram, err.grad)
        search.saw(hyp.name, worst, hyp.message(left[idx[:1]]).split(";")[0])
        ok = worst <= HYPOTHESIS_RTOL
        if moved:
            ok &= ~c.empty  # an empty pair holds nothing
        if not ok.any():
            continue
        hit = idx[ok]
        explained[hit] = True
        evidence = _evidence(worst[ok], c.gram[ok], table.gram[left[hit]])
        findings.append(Finding(hyp.name, hyp.message(left[hit]) + evidence, int(hit.size)))
    return findings


def _whitening_search(
    table: FactorTable,
    left: np.ndarray,
    kind: str,
    sigma_odom: np.ndarray,
    sigma_landmark: np.ndarray,
    c_all: Cut,
    explained: np.ndarray,
    search: _Search,
) -> list[Finding]:
    """Every pair (W_A, W_b) of `hypotheses.whitening_family`: ``A = W_A H``,
    ``b = W_b e``. ``AᵀA`` depends on W_A alone, so it is matched first and the pairs are
    tried only where it matches (updates ``explained``)."""
    odometry = kind == "odometry"
    own, other = (sigma_odom, sigma_landmark) if odometry else (sigma_landmark, sigma_odom)
    own_name, other_name = covariance_names(kind)
    family = whitening_family(own, other, own_name, other_name)
    H, e = table.H[left], table.error[left]
    gram_s, grad_s = c_all.gram[left], c_all.grad[left]
    stray_e, stray_g = c_all.stray_energy[left], c_all.stray_grad[left]
    zeros = np.zeros_like(grad_s)
    grams, gram_ok = [], []
    for w in family:
        J = np.einsum("rs,ksj->krj", w.W, H)
        g = np.einsum("kri,krj->kij", J, J)
        grams.append((J, g))
        e_gram = block_errors(gram_s, zeros, g, zeros, stray_e).gram
        search.saw("whitening (A, b)", e_gram, f"A whitened with {w.label}", count=0)
        gram_ok.append(e_gram <= HYPOTHESIS_RTOL)
    pairs = []
    for ia, a in enumerate(family):
        for ib, b in enumerate(family):
            if ia == ib and a.valid:
                continue  # the correct system
            priority = 0 if ia == ib else (1 if a.symmetric_root or b.symmetric_root else 2)
            pairs.append((priority, ia, ib))
    pairs.sort()
    search.tried["whitening (A, b)"] += len(pairs)
    findings = []
    for _, ia, ib in pairs:
        todo = ~explained & gram_ok[ia]
        if not todo.any():
            continue
        idx = np.flatnonzero(todo)
        J, g = grams[ia]
        r = e[idx] @ family[ib].W.T
        v = np.einsum("kri,kr->ki", J[idx], r)
        err = block_errors(gram_s[idx], grad_s[idx], g[idx], v, stray_e[idx], stray_g[idx])
        worst = np.maximum(err.gram, err.grad)
        ok = worst <= HYPOTHESIS_RTOL
        if not ok.any():
            continue
        hit = idx[ok]
        explained[hit] = True
        name, text = _whitening_text(family[ia], family[ib], ia == ib, kind, own, other)
        evidence = _evidence(worst[ok], gram_s[hit], table.gram[left[hit]])
        findings.append(
            Finding(
                name,
                f"{text}; {hit.size} {kind} block(s), e.g. {_ids(table, left[hit])}{evidence}",
                int(hit.size),
            )
        )
    return findings


def _whitening_text(a, b, same: bool, kind: str, own, other) -> tuple[str, str]:
    own_name, other_name = covariance_names(kind)
    if same:
        if a.label == f"{other_name}^(-1/2)":
            ratio = np.trace(own) / np.trace(other)
            return (
                "wrong covariance",
                f"wrong covariance: {kind} rows whitened with {other_name} instead of "
                f"{own_name} (AᵀA off by a factor {ratio:.3g} = tr {own_name} / tr {other_name})",
            )
        if a.label.startswith("I "):
            return (
                "missing whitening",
                f"missing whitening: {kind} rows are H and z - h(x) without {own_name}^(-1/2) "
                f"(AᵀA off by a factor ~{np.trace(own) / 2:.3g} = tr {own_name} / 2)",
            )
        if a.label == f"{own_name}⁻¹":
            return (
                "whitening power",
                f"whitened with {own_name}⁻¹ instead of {own_name}^(-1/2) (A = Σ⁻¹ H, "
                "b = Σ⁻¹ (z - h))",
            )
        return "whitening", f"{kind} rows (A and b) whitened with {a.label} instead of " + (
            f"{own_name}^(-1/2)"
        )
    if a.symmetric_root and b.label.startswith("I "):
        return (
            "missing whitening",
            f"b not whitened: the {kind} rows of A are whitened but b holds z - h(x) without "
            f"{own_name}^(-1/2)",
        )
    if a.label.startswith("I ") and b.symmetric_root:
        return (
            "missing whitening",
            f"A not whitened: b holds {own_name}^(-1/2) (z - h(x)) but the {kind} rows of A "
            "are H without it",
        )
    return (
        "whitening",
        f"A and b whitened differently: {kind} rows of A whitened with {a.label}, b with "
        f"{b.label} (both must use the same square root of {own_name}⁻¹)",
    )


def _prior_findings(
    table: FactorTable, c: Cut, left: np.ndarray, explained: np.ndarray
) -> list[Finding]:
    """The prior's own mistakes: a weight that does not anchor pose 0, a wrong b."""
    k = int(left[0])
    if explained[0] or c.empty[k]:
        return []
    G = c.gram[k][:2, :2]
    g = c.grad[k][:2]
    eig = np.linalg.eigvalsh(0.5 * (G + G.T))
    out = []
    if c.stray_energy[k] > 0:
        out.append(
            Finding(
                "prior columns",
                "the prior rows (0–1) have entries outside pose 0's columns (0, 1): the prior "
                "must anchor pose 0 only",
                1,
            )
        )
    elif eig[0] <= 1e-12 * max(eig[-1], np.finfo(float).tiny):
        out.append(
            Finding(
                "prior weight",
                f"the prior's weight is singular (AᵀA of rows 0–1 has eigenvalues "
                f"{eig[0]:.3g}, {eig[-1]:.3g}): pose 0 is not anchored, AᵀA is singular",
                1,
            )
        )
    else:
        r0 = -table.grad[k][:2]  # GTSAM's unit prior: g = -r0
        expect = G @ (-r0)
        if np.allclose(g, -expect, rtol=1e-6, atol=1e-12):
            text = "the prior's b has the wrong sign: b = P r0 instead of P (0 - r0)"
        else:
            text = (
                f"the prior's Aᵀb is {np.round(g, 6).tolist()}; with its weight it must be "
                f"{np.round(expect, 6).tolist()} (b = P (0 - r0)) or 0 (b = 0, the course's)"
            )
        out.append(Finding("prior b", text, 1))
    explained[0] = True
    return out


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


def _unrecognised(
    table: FactorTable, c: Cut, ks: np.ndarray, kind: str, search: _Search
) -> Finding:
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
    tried = ", ".join(f"{n} {name}" for name, n in search.tried.items())
    total = sum(search.tried.values())
    closest = (
        f"; closest: {search.best[1]} (median rel. error {search.best[0]:.2g})"
        if np.isfinite(search.best[0])
        else ""
    )
    return Finding(
        "unrecognised",
        f"{ks.size} {kind} block(s) differ in a way no diagnosis recognises: {what}; "
        f"e.g. {_ids(table, ks)}; tried {total} hypotheses ({tried}){closest}",
        int(ks.size),
    )


def _structure(
    table: FactorTable,
    c: Cut,
    ks: np.ndarray,
    kind: str,
    sigma_odom: np.ndarray,
    sigma_landmark: np.ndarray,
) -> list[Finding]:
    """Evidence from the non-zero pattern: the student's non-zeros per block (inside and
    outside the measurement's columns) against those of the course's ``Σ^{-1/2} H``."""
    if kind == "prior":
        return []
    W = sqrt_information(sigma_odom if kind == "odometry" else sigma_landmark)
    course = np.abs(np.einsum("rs,ksj->krj", W, table.H[ks]))
    floor = NNZ_RTOL * course.reshape(len(ks), -1).max(axis=1)[:, None, None]
    expected = (course > floor).reshape(len(ks), -1).sum(axis=1)
    inside = (c.sub[ks] != 0).reshape(len(ks), -1).sum(axis=1)
    outside = c.stray_count[ks]
    if np.all((inside == expected) & (outside == 0)):
        return []
    got_in = int(np.median(inside))
    got_out = int(np.median(outside))
    want = int(np.median(expected))
    extra = f", and {got_out} outside its columns" if got_out else ""
    return [
        Finding(
            "structure",
            f"structure: a failing {kind} block holds {got_in} non-zero(s) at its columns"
            f"{extra} where the course's {covariance_names(kind)[0]}^(-1/2) H has {want} "
            f"(median over {len(ks)} failing blocks)",
            0,
        )
    ]
