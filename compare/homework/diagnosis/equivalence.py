"""What the checker accepts although it differs from GTSAM's numbers: the rules.

Each rule is mathematically exact; a line that passes by one says so in a remark.

1. **Any symmetric positive-definite prior weight on pose 0** (`prior_verdict`). Every
   factor but the prior depends on position differences only, so the optimum puts pose 0
   exactly where the prior says for any invertible weight ``P``, and every other variable
   where it would be with ``P = I``::

       argmin_x ‖P (r0 - 0)‖² + Σ ‖Wᵢ (zᵢ - hᵢ(x))‖²   is the same x for every P with PᵀP ≻ 0

   Only the marginal covariances (the gauge's) change. Its ``b`` may be ``P (0 - r0)``
   (GTSAM's, a prior on the pose) or ``0`` (the course's nonlinear starter: a prior on the
   step, the same where ``r0 = 0``, as at the course's start).
2. **Any valid whitening square root** (`blocks`): measurement blocks are compared through
   ``AᵢᵀAᵢ`` and ``Aᵢᵀbᵢ``, which are the same for every ``W`` with ``WᵀW = Σ⁻¹`` (the
   symmetric ``Σ^{-1/2}``, the Cholesky ``L⁻¹``, ``cholesky(Σ⁻¹)ᵀ``, any ``Q Σ^{-1/2}`` with
   Q orthogonal), provided A and b use the same one.
3. **Sparse formats and dense returns** (`protocol`, `blocks.StudentRows`): ``A`` may be any
   scipy sparse format (``csr``, ``csc``, ``coo``, …, matrix or array) or a dense
   ``ndarray``; ``b`` may be ``(M,)`` or ``(M, 1)`` (a remark names the difference). The
   solvers' ``x`` is held to the contract instead (`checks_solvers`): the course's loop
   ``x = x + dx`` needs ``(N,)``.
"""

from __future__ import annotations

import numpy as np

from ..checks.blocks import Cut, FactorTable
from ..tolerances import BLOCK_RTOL

SPD_RTOL = 1e-10
"""Smallest eigenvalue of the prior's ``PᵀP`` relative to its largest for "positive
definite" (a singular weight leaves pose 0 free and ``AᵀA`` singular)."""

MARGINALS_NOTE = (
    "same estimate for any symmetric positive-definite prior weight (every other factor is "
    "translation-invariant); only the marginal covariances differ"
)


def _rel(a: np.ndarray, b: np.ndarray, scale: float) -> float:
    return float(np.linalg.norm(a - b) / max(scale, np.finfo(float).tiny))


def prior_verdict(table: FactorTable, c: Cut, sigma_odom: np.ndarray) -> tuple[bool, list[str]]:
    """Rule 1: does the student's prior (row pair 0) anchor pose 0 equivalently?

    Parameters
    ----------
    table : FactorTable
        GTSAM's blocks (its prior: unit weight, ``b = -r0``).
    c : Cut
        The student's row pairs cut at the reference columns.
    sigma_odom : ndarray, shape (2, 2)
        To name the course errata's weight ``Σ_odom^(-1/2)``.

    Returns
    -------
    (bool, list of str)
        Whether the prior passes, and the remark naming its weight and ``b`` convention.
    """
    if c.stray_energy[0] > 0 or c.empty[0]:
        return False, []
    G = c.gram[0][:2, :2]
    g = c.grad[0][:2]
    g_ref = table.grad[0][:2]  # -r0 for GTSAM's unit weight
    G = 0.5 * (G + G.T)
    eig = np.linalg.eigvalsh(G)
    if not eig[0] > SPD_RTOL * eig[-1] > 0:
        return False, []
    norm_g = float(np.linalg.norm(G))
    scale = float(np.linalg.norm(G @ g_ref)) + np.sqrt(norm_g)
    if _rel(g, G @ g_ref, scale) <= BLOCK_RTOL:
        b_note = ""
    elif _rel(g, np.zeros(2), scale) <= BLOCK_RTOL:
        b_note = (
            "prior b = 0 (anchors the step at pose 0, not the pose; the same as GTSAM's "
            "b = -r0 wherever r0 = 0, as at the course's start)"
        )
    else:
        return False, []
    notes = [b_note] if b_note else []
    info_odom = np.linalg.inv(sigma_odom)
    c_iso = float(np.trace(G) / 2)
    if _rel(G, np.eye(2), np.sqrt(2.0)) <= BLOCK_RTOL:
        return True, notes
    if _rel(G, info_odom, float(np.linalg.norm(info_odom))) <= BLOCK_RTOL:
        notes.append(
            f"prior whitened with Σ_odom^(-1/2) (the course errata's weight; {MARGINALS_NOTE})"
        )
    elif _rel(G, c_iso * np.eye(2), norm_g) <= BLOCK_RTOL:
        notes.append(f"prior weight {np.sqrt(c_iso):.4g}·I, not I ({MARGINALS_NOTE})")
    else:
        notes.append(
            f"prior weight P with PᵀP = {np.round(G, 6).tolist()}, not I ({MARGINALS_NOTE})"
        )
    return True, notes
