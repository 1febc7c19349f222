"""The exact form of a wrong measurement Jacobian: which mistake reproduces it.

A student's ``compute_meas_obs_jacobian`` returns ``J`` (2, 4) per probe; GTSAM's is
``H = [[dy/q, -dx/q, -dy/q, dx/q], [-dx/r, -dy/r, dx/r, dy/r]]`` with ``(dx, dy) = l - r``,
``q = dx² + dy²``, ``r = √q``. Each row of ``J`` is matched against the forms a student
writes, built from ``H`` and the geometry (`row_forms`):

* the row scaled by a function of the geometry — ``r``, ``q = r²``, ``1/r``, ``1/q`` — or
  by the chain-rule factors a derivation drops (``2r``: ``d(q)`` written for ``d(√q)``;
  ``2``, ``1/2``);
* a sign per entry (the landmark columns carrying the pose columns' sign, one entry);
* the other row in its place (rows swapped);
* derivatives with respect to the wrong variable: ``x`` and ``y`` swapped, the pose and
  landmark columns swapped (for this ``H`` the same as the row's sign flipped);

and their combinations of one of each kind. A form *reproduces* the row when every probe
agrees to within `rounding_bound`, a bound derived from the arithmetic (never measured):
the differences ``dx, dy`` carry a rounding of ``eps · max|coordinate|``, relative ``eps ·
max|coordinate| / r`` to the distance, and each entry is at most `OPERATIONS` further
roundings of ``eps`` away, on both sides (the student's formula and GTSAM's), so

    |J - form| ≤ 2 · OPERATIONS · eps · (1 + max|coordinate| / r) · max|row|

per row and probe. A wrong form misses by O(1) relative on almost every probe. The
simplest form that reproduces a row (fewest parts) is named.
"""

from __future__ import annotations

import ast
import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

OPERATIONS = 16
"""Floating-point operations an entry of a course Jacobian takes at most (the differences,
``q``, ``√q``, a quotient, a product by a geometric factor), counted generously; each
rounds by at most ``eps`` relative."""

ROW_NAMES = ("bearing", "range")
COLUMN_NAMES = ("∂/∂rx", "∂/∂ry", "∂/∂lx", "∂/∂ly")

_COLUMN_ORDERS: tuple[tuple[str, tuple[int, ...]], ...] = (
    ("", (0, 1, 2, 3)),
    ("x and y columns swapped (derivative w.r.t. y for x)", (1, 0, 3, 2)),
)
"""Column orders of the wrong-variable forms: (name, columns of H taken). The pose and
landmark columns swapped is no order of its own: the course's ``H`` has ``H[:, :2] =
-H[:, 2:]``, so it is the whole row's sign flipped (`_sign_name` says both)."""


@dataclass(frozen=True)
class Geometry:
    """The probes' geometry, each (K,)."""

    dx: np.ndarray
    """``lx - rx`` [m]."""
    dy: np.ndarray
    """``ly - ry`` [m]."""
    scale: np.ndarray
    """``max(|rx|, |ry|, |lx|, |ly|)`` [m]: the size the differences were rounded at."""

    @property
    def q(self) -> np.ndarray:
        """Squared range [m²]."""
        return self.dx**2 + self.dy**2

    @property
    def r(self) -> np.ndarray:
        """Range [m]."""
        return np.sqrt(self.q)

    @staticmethod
    def of(robots: np.ndarray, landmarks: np.ndarray) -> Geometry:
        """From (K, 2) robot and landmark positions [m]."""
        d = landmarks - robots
        scale = np.max(np.abs(np.concatenate([robots, landmarks], axis=1)), axis=1)
        return Geometry(d[:, 0], d[:, 1], scale)


def _scales(g: Geometry) -> tuple[tuple[str, np.ndarray], ...]:
    return (
        ("", np.ones_like(g.q)),
        ("scaled by r", g.r),
        ("scaled by q = r²", g.q),
        ("scaled by 1/r", 1.0 / g.r),
        ("scaled by 1/q", 1.0 / g.q),
        ("scaled by 2r (d(q) written for d(√q): the chain rule's 1/(2r) left out)", 2.0 * g.r),
        ("scaled by 2 (a chain-rule factor 2 too many)", np.full_like(g.q, 2.0)),
        ("scaled by 1/2 (a chain-rule factor 2 too few)", np.full_like(g.q, 0.5)),
    )


def _sign_name(signs: tuple[int, ...]) -> str:
    flipped = [k for k, s in enumerate(signs) if s < 0]
    if not flipped:
        return ""
    if flipped == [0, 1, 2, 3]:
        return (
            "the whole row's sign flipped (the same as the pose and landmark columns swapped: "
            "derivatives w.r.t. the landmark for the pose)"
        )
    if flipped == [2, 3]:
        return "the landmark columns carry the pose columns' sign"
    if flipped == [0, 1]:
        return "the pose columns carry the landmark columns' sign"
    return "the sign of " + ", ".join(COLUMN_NAMES[k] for k in flipped) + " flipped"


def row_forms(H: np.ndarray, g: Geometry, row: int) -> Iterator[tuple[int, str, np.ndarray]]:
    """Every candidate form of row ``row`` of ``J``: (parts, name, values (K, 4)), built
    from GTSAM's ``H`` (K, 2, 4) and the geometry."""
    sources = ((row, ""), (1 - row, f"the {ROW_NAMES[1 - row]} row in its place (rows swapped)"))
    signs = list(itertools.product((1, -1), repeat=4))
    for (src, src_name), (col_name, cols), (sc_name, sc) in itertools.product(
        sources, _COLUMN_ORDERS, _scales(g)
    ):
        base = H[:, src, list(cols)] * sc[:, None]
        for s in signs:
            names = [n for n in (src_name, col_name, sc_name, _sign_name(s)) if n]
            if names:
                yield len(names), ", ".join(names), base * np.array(s, dtype=float)


def rounding_bound(values: np.ndarray, form: np.ndarray, g: Geometry) -> np.ndarray:
    """The allowed ``|J - form|`` of each probe's row (K,): see the module docstring."""
    eps = np.finfo(float).eps
    size = np.maximum(np.max(np.abs(values), axis=1), np.max(np.abs(form), axis=1))
    return 2.0 * OPERATIONS * eps * (1.0 + g.scale / g.r) * size


def exact_form(J: np.ndarray, H: np.ndarray, g: Geometry, row: int) -> str | None:
    """The simplest form reproducing row ``row`` of the student's ``J`` (K, 2, 4) at every
    probe within `rounding_bound`; None when the row is right (some forms are identities of
    the course's ``H``: the range row is the bearing row with x and y swapped, times r, two
    signs flipped) or when no form reproduces it."""
    values = J[:, row, :]
    finite = np.isfinite(values).all(axis=1) & (g.q > 0)
    right = np.max(np.abs(values - H[:, row, :]), axis=1)
    if not finite.any() or np.all(right <= rounding_bound(values, H[:, row, :], g)):
        return None
    best: tuple[int, str] | None = None
    for parts, name, form in row_forms(H, g, row):
        if best is not None and parts >= best[0]:
            continue
        err = np.max(np.abs(values - form), axis=1)
        if np.all(err[finite] <= rounding_bound(values, form, g)[finite]):
            best = (parts, name)
    return None if best is None else best[1]


def jacobian_forms(
    J: np.ndarray, H: np.ndarray, g: Geometry, where: Path | None = None
) -> str | None:
    """One sentence naming the form of each wrong row of ``J`` (``the range row
    (nonlinear.py:62) scaled by r [reproduced exactly at every probe]``), or saying which
    rows no form reproduces; None when every row is right. ``where``: the student's
    ``nonlinear.py``, read (never run) for the line of each row (`row_line`)."""
    parts, exact = [], True
    for row, name in enumerate(ROW_NAMES):
        err = np.max(np.abs(J[:, row, :] - H[:, row, :]), axis=1)
        if np.all(err <= rounding_bound(J[:, row, :], H[:, row, :], g)):
            continue
        line = row_line(where, "compute_meas_obs_jacobian", row) if where else None
        at = f" ({line})" if line else ""
        form = exact_form(J, H, g, row)
        exact = exact and form is not None
        parts.append(f"the {name} row{at}: {form or 'no single form reproduces it'}")
    if not parts:
        return None
    if exact:
        return " and ".join(parts) + " [reproduced exactly at every probe]"
    return " and ".join(parts) + (
        " [tried exactly: scalings by r, q, 1/r, 1/q, 2r, 2, 1/2, a sign per entry, the "
        "rows swapped, pose/landmark and x/y columns swapped, and one of each combined]"
    )


def row_line(source: Path, function: str, row: int) -> str | None:
    """``nonlinear.py:62``: where ``function`` in ``source`` writes Jacobian row ``row`` —
    the row's element of a returned ``np.array([[...], [...]])``, an assignment
    ``J[row] = ...`` / ``J[row, :] = ...``, else the ``def`` line; None when the file does
    not parse or defines no such function. The file is parsed, never run."""
    try:
        tree = ast.parse(source.read_text(encoding="utf-8", errors="replace"))
    except (OSError, SyntaxError, ValueError):
        return None
    fn = next(
        (n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef) and n.name == function),
        None,
    )
    if fn is None:
        return None
    lineno = fn.lineno
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign) and _writes_row(node, row):
            lineno = node.lineno
            break
        if isinstance(node, ast.List | ast.Tuple) and len(node.elts) == 2:
            first = node.elts[row]
            if isinstance(first, ast.List | ast.Tuple) and len(first.elts) == 4:
                lineno = first.lineno
                break
    return f"{source.name}:{lineno}"


def _writes_row(node: ast.Assign, row: int) -> bool:
    for target in node.targets:
        if isinstance(target, ast.Subscript):
            index = target.slice
            first = index.elts[0] if isinstance(index, ast.Tuple) and index.elts else index
            if isinstance(first, ast.Constant) and first.value == row:
                return True
    return False
