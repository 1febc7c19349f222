"""The candidate implementations the diagnosis tries on failing measurement blocks.

A *hypothesis* is a mistake turned into the information blocks it would produce
(``Gₖ = Aₖᵀ Aₖ``, ``gₖ = Aₖᵀ bₖ``, at some row pair and columns). Families, per kind of
measurement (``H`` the unwhitened Jacobian, ``e = z - h`` the residual, ``W`` the course's
symmetric ``Σ^{-1/2}`` of the measurement's own covariance)::

    whitening   A = W_A H, b = W_b e with W_A and W_b chosen *independently* among
                `whitening_family`: Σ^{-1/2}, the Cholesky L⁻¹, cholesky(Σ⁻¹) untransposed,
                L⁻ᵀ, Σ⁻¹, Σ, Σ^{1/2}, diag(Σ)^{-1/2}, the diagonal or the off-diagonal of
                Σ^{-1/2}, of Σ_odom and of Σ_landmark, and I
    rows        sign flip of each single entry of A = W H (8), of H before whitening (8)
                and of b = W e (2); each 2 x 2 half of W H transposed; only the diagonal
                (off-diagonal) of each half
    signs       b = h - z; the pose (landmark) half of H negated; the bearing (range)
                row of H negated
    bearing     residual off by π, wrapped to [0, 2π), not wrapped; range residual wrapped
    placement   rows shifted by ±1..±3 measurements; pose/landmark indices swapped;
                landmark offset missing or 2 n_landmarks; indices off by one (0- vs
                1-based); odometry poses swapped or shifted

Every family is finite and listed, so a search that finds nothing can say what it tried.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from native.course.noise import sqrt_information

from ..checks.blocks import FactorTable
from ..reference import wrap_angle

SAME_MATRIX_RTOL = 1e-12
"""Two candidate whitening matrices this close (relative, max-norm) are one candidate (the
first name is kept): isotropic or diagonal covariances make many of them coincide."""


@dataclass(frozen=True)
class Whitening:
    """A matrix a student may have whitened with, in place of ``Σ^{-1/2}``."""

    label: str
    """How the card names it (``Σ_landmark^(-1/2)``, ``I (no whitening)``)."""
    W: np.ndarray
    """The matrix, shape (2, 2)."""
    valid: bool
    """``WᵀW = Σ⁻¹`` of the measurement's own covariance: an equivalent square root."""
    symmetric_root: bool = False
    """The course's own ``Σ^{-1/2}`` of the measurement's covariance."""


@dataclass(frozen=True)
class Hypothesis:
    """A suspected mistake: where the student's blocks would be, and what they would hold."""

    name: str
    """Short name (``row offset``), also the family in the search's account."""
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


def covariance_names(kind: str) -> tuple[str, str]:
    """(own, other) covariance names of a measurement kind."""
    return ("Σ_odom", "Σ_landmark") if kind == "odometry" else ("Σ_landmark", "Σ_odom")


def whitening_family(
    own: np.ndarray, other: np.ndarray, own_name: str, other_name: str
) -> tuple[Whitening, ...]:
    """Candidate whitening matrices of one kind of measurement, most likely first,
    numerically equal ones merged (the first label is kept).

    Parameters
    ----------
    own, other : ndarray, shape (2, 2)
        The measurement's covariance and the other kind's.
    own_name, other_name : str
        Their names on the card.
    """
    info = np.linalg.inv(own)
    raw: list[tuple[str, np.ndarray]] = []
    for S, n in ((own, own_name), (other, other_name)):
        W = sqrt_information(S)
        L = np.linalg.cholesky(S)
        raw += [
            (f"{n}^(-1/2)", W),
            (f"the Cholesky L⁻¹ of {n} = L Lᵀ", np.linalg.inv(L)),
            (
                f"cholesky({n}⁻¹) untransposed (a lower factor C = cholesky(Σ⁻¹) has "
                f"CCᵀ = Σ⁻¹, so the whitening matrix is Cᵀ)",
                np.linalg.cholesky(np.linalg.inv(S)),
            ),
            (f"L⁻ᵀ of {n} = L Lᵀ (the Cholesky factor transposed)", np.linalg.inv(L).T),
            (f"{n}⁻¹", np.linalg.inv(S)),
            (f"{n}^(1/2)", np.real(scipy.linalg.sqrtm(S))),
            (f"{n} itself", np.array(S, dtype=float)),
            (f"diag({n})^(-1/2) (the correlation ignored)", np.diag(1 / np.sqrt(np.diag(S)))),
            (
                f"only the diagonal of {n}^(-1/2) (off-diagonal entries of the whitened "
                "Jacobian dropped; an elementwise W * H?)",
                np.diag(np.diag(W)),
            ),
            (f"only the off-diagonal of {n}^(-1/2)", W - np.diag(np.diag(W))),
        ]
    raw.append(("I (no whitening)", np.eye(2)))
    out: list[Whitening] = []
    for k, (label, W) in enumerate(raw):
        scale = max(float(np.abs(W).max()), np.finfo(float).tiny)
        if any(np.abs(W - w.W).max() <= SAME_MATRIX_RTOL * scale for w in out):
            continue
        gram = W.T @ W
        valid = bool(np.abs(gram - info).max() <= 1e-9 * np.abs(info).max())
        out.append(Whitening(label, W, valid, symmetric_root=k == 0))
    return tuple(out)


def row_hypotheses(
    table: FactorTable, ks: np.ndarray, kind: str, W: np.ndarray, own_name: str
) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """Mistakes in single entries or halves of the course's rows ``J = W H``, ``r = W e``.

    Returns
    -------
    list of (name, text, J, r)
        ``J`` shape (m, 2, 4), ``r`` shape (m, 2): the rows under each hypothesis.
    """
    H, e = table.H[ks], table.error[ks]
    J = np.einsum("rs,ksj->krj", W, H)
    r = e @ W.T
    halves = ("pose t", "pose t+1") if kind == "odometry" else ("robot", "landmark")
    out: list[tuple[str, str, np.ndarray, np.ndarray]] = []
    for row in range(2):
        for col in range(4):
            Jf = J.copy()
            Jf[:, row, col] *= -1
            out.append(
                (
                    "sign flip",
                    f"sign flip of one entry: A[{row}, {col}] of every {kind} block "
                    f"({halves[col // 2]} half, column {col % 2}) has the wrong sign",
                    Jf,
                    r,
                )
            )
    difference = np.array([[-1.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 1.0]])
    linear = bool(np.array_equal(H, np.broadcast_to(difference, H.shape)))
    rows = ("Δx", "Δy") if linear else ("bearing", "range")
    for row in range(2):
        for col in range(4):
            Hf = H.copy()
            Hf[:, row, col] *= -1
            out.append(
                (
                    "sign flip",
                    f"sign flip of one Jacobian entry: ∂{rows[row]}/∂{'xyxy'[col]} of the "
                    f"{halves[col // 2]} (H[{row}, {col}], before whitening) has the wrong sign",
                    np.einsum("rs,ksj->krj", W, Hf),
                    r,
                )
            )
    for row in range(2):
        rf = r.copy()
        rf[:, row] *= -1
        out.append(("sign flip", f"sign flip of one entry: b[{row}] of every {kind} block", J, rf))
    Jt = J.copy()
    Jt[:, :, :2] = np.transpose(J[:, :, :2], (0, 2, 1))
    Jt[:, :, 2:] = np.transpose(J[:, :, 2:], (0, 2, 1))
    out.append(
        (
            "transposed blocks",
            f"transposed blocks: each 2 x 2 half of the {kind} Jacobian {own_name}^(-1/2) H is "
            "written transposed (rows and columns exchanged)",
            Jt,
            r,
        )
    )
    eye = np.eye(2, dtype=bool)
    for keep, what in ((eye, "diagonal"), (~eye, "off-diagonal")):
        mask = np.concatenate([keep, keep], axis=1)
        out.append(
            (
                "kept part",
                f"only the {what} of each 2 x 2 half of the whitened {kind} Jacobian "
                f"{own_name}^(-1/2) H is kept",
                J * mask,
                r,
            )
        )
    return out


def placement_hypotheses(
    table: FactorTable,
    ks: np.ndarray,
    kind: str,
    n_poses: int,
    n_landmarks: int,
    shifts: tuple[int, ...],
    describe: Callable[[np.ndarray], str],
) -> tuple[list[Hypothesis], list[Hypothesis]]:
    """Row-offset hypotheses, and wrong-column hypotheses (``describe`` names examples)."""
    gram, grad, cols = table.gram[ks], table.grad[ks], table.columns[ks]
    out: list[Hypothesis] = []
    columns: list[Hypothesis] = []

    def rows(p: int) -> str:
        return f"rows {2 * p}–{2 * p + 1}"

    for d in shifts:

        def shifted(hit: np.ndarray, d: int = d) -> str:
            q = int(hit[0])
            way = "earlier" if d < 0 else "later"
            return (
                f"row offset off by {abs(d)} measurement(s): {hit.size} {kind} block(s) sit "
                f"{2 * abs(d)} rows {way} than the course's order, e.g. "
                f"{table.describe(q)} is in {rows(q + d)} instead of {rows(q)}"
                + (
                    f", overwriting {table.describe(q + d)}"
                    if 0 <= q + d < table.n and table.kind[q + d] != kind
                    else ""
                )
            )

        out.append(Hypothesis("row offset", shifted, ks + d, cols, gram, grad))
    if kind == "prior":
        return out, columns
    candidates = _column_candidates(
        kind, table.pose_id[ks], table.other_id[ks], n_poses, n_landmarks
    )
    n_cols = 2 * (n_poses + n_landmarks)
    for text, c in candidates:
        valid = np.all((c >= 0) & (c < n_cols), axis=1) & np.any(c != cols, axis=1)

        def wrong_column(hit: np.ndarray, text: str = text) -> str:
            return f"wrong column: {text}; {hit.size} {kind} block(s), e.g. {describe(hit)}"

        columns.append(Hypothesis("wrong column", wrong_column, ks, c, gram, grad, valid))
    return out, columns


def _column_candidates(
    kind: str, pose: np.ndarray, other: np.ndarray, n_poses: int, n_landmarks: int
) -> list[tuple[str, np.ndarray]]:
    """(what went wrong, the 4 columns each block would then have) of the wrong-column
    mistakes for ``kind`` blocks between ``pose`` and ``other`` (landmark or next pose)."""
    lm0 = 2 * n_poses

    def blocks(first: np.ndarray, second: np.ndarray) -> np.ndarray:
        return np.column_stack([first, first + 1, second, second + 1]).astype(np.int64)

    if kind == "observation":
        return [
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
                "landmark index off by one (columns of landmark j-1: indices taken as 1-based)",
                blocks(2 * pose, lm0 + 2 * (other - 1)),
            ),
            (
                "landmark index off by one (columns of landmark j+1)",
                blocks(2 * pose, lm0 + 2 * (other + 1)),
            ),
            (
                "pose index off by one (columns of pose i-1: indices taken as 1-based)",
                blocks(2 * (pose - 1), lm0 + 2 * other),
            ),
            (
                "pose index off by one (columns of pose i+1)",
                blocks(2 * (pose + 1), lm0 + 2 * other),
            ),
            (
                "pose and landmark indices both off by one (taken as 1-based: columns of "
                "pose i-1 and landmark j-1)",
                blocks(2 * (pose - 1), lm0 + 2 * (other - 1)),
            ),
        ]
    # odometry t: poses (t, t+1)
    return [
        ("odometry columns off by one pose (poses t+1, t+2)", blocks(2 * other, 2 * other + 2)),
        ("odometry columns off by one pose (poses t-1, t)", blocks(2 * pose - 2, 2 * pose)),
        ("odometry poses swapped (columns of t+1, then t)", blocks(2 * other, 2 * pose)),
    ]


def info_blocks(H: np.ndarray, C_inv: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Hᵀ C⁻¹ H`` and ``Hᵀ C⁻¹ e`` for a stack of H (m, 2, 4), one C⁻¹ (2, 2), e (m, 2)."""
    gram = np.einsum("kri,rs,ksj->kij", H, C_inv, H)
    grad = np.einsum("kri,rs,ks->ki", H, C_inv, e)
    return gram, grad


def counted(text: str, kind: str, describe: Callable[[np.ndarray], str]):
    """A hypothesis message: ``text``, how many blocks, examples."""

    def message(hit: np.ndarray) -> str:
        return f"{text}; {hit.size} {kind} block(s), e.g. {describe(hit)}"

    return message


def sign_and_bearing_hypotheses(
    table: FactorTable,
    ks: np.ndarray,
    kind: str,
    sigma_odom: np.ndarray,
    sigma_landmark: np.ndarray,
    describe: Callable[[np.ndarray], str],
) -> list[Hypothesis]:
    """Sign and bearing hypotheses, at the reference rows and columns."""
    cols = table.columns[ks]
    gram_r, grad_r = table.gram[ks], table.grad[ks]
    H, e, e_raw = table.H[ks], table.error[ks], table.raw_error[ks]
    out: list[Hypothesis] = []

    def hyp(name: str, text: str, gram: np.ndarray, grad: np.ndarray, valid=None) -> None:
        out.append(Hypothesis(name, counted(text, kind, describe), ks, cols, gram, grad, valid))

    if kind == "prior":
        return out
    own = sigma_odom if kind == "odometry" else sigma_landmark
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
    if kind != "observation":
        return out
    _observation_hypotheses(hyp, H, e, e_raw, np.linalg.inv(own), gram_r)
    return out


def _observation_hypotheses(
    hyp: Callable[..., None],
    H: np.ndarray,
    e: np.ndarray,
    e_raw: np.ndarray,
    info: np.ndarray,
    gram_r: np.ndarray,
) -> None:
    """The bearing-range mistakes (a Jacobian row's sign, the bearing off by π or wrapped
    wrongly, the range wrapped), each added by ``hyp(name, text, gram, grad, valid)``."""
    for row, what in ((0, "bearing"), (1, "range")):
        S = np.eye(2)
        S[row, row] = -1.0
        Hs = np.einsum("rs,ksj->krj", S, H)
        g, v = info_blocks(Hs, info, e)
        hyp(
            "sign flip",
            f"sign flip: the {what} row of the measurement Jacobian has the wrong sign",
            g,
            v,
        )
    e_pi = e.copy()
    e_pi[:, 0] = np.mod(e[:, 0] + 2 * np.pi, 2 * np.pi) - np.pi
    _, v = info_blocks(H, info, e_pi)
    hyp(
        "bearing off by π",
        "the predicted bearing is off by π (arctan(dy/dx) instead of arctan2(dy, dx), or "
        "the angle from the landmark to the robot)",
        gram_r,
        v,
    )
    e_02 = e.copy()
    e_02[:, 0] = np.mod(e[:, 0], 2 * np.pi)
    _, v = info_blocks(H, info, e_02)
    hyp(
        "bearing wrapped to [0, 2π)",
        "bearing residual wrapped to [0, 2π) instead of [-π, π) (check warp2pi)",
        gram_r,
        v,
        e[:, 0] < 0,
    )
    unwrapped = np.abs(e_raw[:, 0] - e[:, 0]) > 1.0
    _, v = info_blocks(H, info, e_raw)
    hyp(
        "bearing not wrapped",
        "bearing residual not wrapped: z_bearing - h_bearing is used as is instead of "
        "warp2pi(...) (the residual is off by a multiple of 2π)",
        gram_r,
        v,
        unwrapped,
    )
    e_range = e.copy()
    e_range[:, 1] = wrap_angle(e[:, 1])
    _, v = info_blocks(H, info, e_range)
    hyp(
        "range wrapped",
        "range residual wrapped like an angle: warp2pi is applied to the whole residual, "
        "not to its bearing only (a range residual beyond ±π changes)",
        gram_r,
        v,
        np.abs(e[:, 1]) > np.pi,
    )
