"""Checks of ``solvers.py``: each method's ``x`` and its returned factor.

* ``solve(A, b, method)`` on GTSAM's own system of a linear dataset: ``x`` against GTSAM's
  solution (`compare.checks.agreement.agree`: shape, offset and cost).
* ``solve_<method>(A, b)`` on small general systems that SLAM matrices may not exercise: one
  where SuperLU must pivot rows of ``AᵀA`` (a badly scaled column), and a square one. The
  oracle is ``numpy.linalg.lstsq``.
* The returned factor by its identity, as far as it is checkable:

  ``U`` of ``lu``/``lu_colamd``: upper-triangular, and ``Pr AᵀA Pc = L U`` with SuperLU's own
  ``L``, ``Pr``, ``Pc`` for that ordering (a student returns ``U`` alone); when that does
  not hold (another matrix or pivoting), ``Σ log|U_ii| = log det AᵀA`` is what is left.
  ``R`` of ``qr``/``qr_colamd``: upper-triangular, ``RᵀR = Eᵀ AᵀA E`` with SPQR's ``E`` for
  that ordering (identity for NATURAL), else ``2 Σ log|R_ii| = log det AᵀA``. A returned
  ``SuperLU`` object is checked in full, with its own ``L``, ``perm_r``, ``perm_c``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from native.schema.dataset import Result, RunId

from ..card import CheckLine
from ..reference import Reference
from ..sandbox.child.protocol import Opaque, SuperLUParts
from ..sandbox.runner import Worker
from ..tolerances import FACTOR_RTOL, LOGDET_RTOL, SOLVE_RTOL
from .common import call_failure, fmt, stand_in_remarks

METHODS: tuple[str, ...] = ("default", "pinv", "lu", "lu_colamd", "qr", "qr_colamd")
"""The course's methods."""

FACTOR_KIND: dict[str, tuple[str, str] | None] = {
    "default": None,
    "pinv": None,
    "lu": ("U", "NATURAL"),
    "lu_colamd": ("U", "COLAMD"),
    "qr": ("R", "NATURAL"),
    "qr_colamd": ("R", "COLAMD"),
}
"""Which factor each method returns and with which column ordering."""

TRIANGULAR_RTOL = 1e-12
"""Largest below-diagonal entry, relative to the largest entry, for "upper-triangular"."""


@dataclass(frozen=True)
class SmallSystem:
    """A small least-squares problem with a dense oracle."""

    name: str
    """What it exercises."""
    A: sp.csr_array
    """System matrix, shape (M, N)."""
    b: np.ndarray
    """Right-hand side, shape (M,)."""

    @property
    def x(self) -> np.ndarray:
        """``numpy.linalg.lstsq`` solution."""
        return np.linalg.lstsq(self.A.toarray(), self.b, rcond=None)[0]


@cache
def small_systems() -> tuple[SmallSystem, ...]:
    """The general systems (deterministic): one that makes SuperLU pivot rows of ``AᵀA``
    under the NATURAL ordering, and a square non-symmetric one."""
    out = []
    for seed in range(100):
        rng = np.random.default_rng(seed)
        M, N = 30, 10
        dense = rng.normal(size=(M, N)) * (rng.random((M, N)) < 0.4)
        dense[:N] += np.eye(N)
        dense[:, 0] *= 0.05  # a badly scaled first column: its diagonal loses to others
        A = sp.csr_array(dense)
        lu = spla.splu(sp.csc_matrix(A.T @ A), permc_spec="NATURAL")
        if np.any(lu.perm_r != np.arange(N)):
            out.append(SmallSystem(f"SuperLU row pivoting ({M} x {N})", A, rng.normal(size=M)))
            break
    rng = np.random.default_rng(11)
    M, N = 24, 8
    dominant = np.vstack([np.eye(N), 0.05 * rng.normal(size=(M - N, N))])
    out.append(
        SmallSystem(
            f"well-scaled, no pivoting ({M} x {N})", sp.csr_array(dominant), rng.normal(size=M)
        )
    )
    rng = np.random.default_rng(7)
    N = 8
    square = rng.normal(size=(N, N)) + 3 * np.eye(N)
    out.append(
        SmallSystem(f"square non-symmetric ({N} x {N})", sp.csr_array(square), rng.normal(size=N))
    )
    return tuple(out)


def check_solvers(
    worker: Worker,
    references: Sequence[Reference],
    methods: Sequence[str] = METHODS,
    *,
    figures: Any = None,
    dataset_methods: Sequence[str] | None = None,
) -> list[CheckLine]:
    """Every method on the small systems, and ``dataset_methods`` (default: every method)
    on the first linear dataset's GTSAM system."""
    lines: list[CheckLine] = []
    systems = small_systems()
    for method in methods:
        lines.append(_small_line(worker, method, systems))
    ref = references[0] if references else None
    if ref is None:
        return lines
    A, b = ref.system
    AtA = sp.csc_array(A.T @ A)
    logdet = _logdet(AtA)
    for method in methods if dataset_methods is None else dataset_methods:
        outcome = worker.call("solvers", "solve", A, b, method)
        check = f"solve(A, b, {method!r}): x vs GTSAM"
        if not outcome.ok:
            lines.append(call_failure("solvers.solve", check, outcome, ref.dataset.name))
            continue
        value = outcome.value
        if not (isinstance(value, tuple) and len(value) == 2):
            lines.append(
                CheckLine(
                    "solvers.solve",
                    check,
                    "fail",
                    ref.dataset.name,
                    f"returned {outcome.types!r}, expected (x, factor)",
                )
            )
            continue
        x, factor = value
        lines.append(x_contract_line(method, x, outcome, ref.dataset.n_cols, ref.dataset.name))
        lines.append(_solution_line(ref, method, x, outcome, check))
        lines.append(
            _factor_line(
                method, factor, outcome.types[1], A, AtA, logdet, ref.dataset.name, figures
            )
        )
    return lines


def x_contract(
    x: Any, type_name: Any, n: int, shim_calls: Sequence[str] = ()
) -> tuple[list[str], list[str]]:
    """``(problems, remarks)`` of a returned ``x`` against the course's contract
    (docs/homework-rules.md, R2): a numpy array of N real floats, shape ``(N,)`` or
    ``(N, 1)`` (the course's ``solvers.py`` documents "x (N, 1) state vector"). An
    ``(N, 1)`` or ``np.matrix`` x is a remark: whether the student's own loop copes is
    judged by running it (`compare.homework.checks.scripts`)."""
    tname = type_name if isinstance(type_name, str) else "?"
    if not isinstance(x, np.ndarray):
        return [f"x is a {tname}, not a numpy array"], []
    problems: list[str] = []
    remarks: list[str] = []
    if x.shape not in ((n,), (n, 1)):
        problems.append(f"x has shape {x.shape}, expected ({n},) or ({n}, 1)")
    elif x.shape == (n, 1):
        why = (
            "sparseqr.rz returns z as (N, 1) and spsolve_triangular keeps that shape"
            if shim_calls
            else "allowed by the course's solvers.py"
        )
        remarks.append(
            f"x has shape ({n}, 1) ({why}); the course's starter loop x = x + dx would "
            f"broadcast it to ({n}, {n}): the scripts' own loops are judged by running them"
        )
    if "matrix" in tname:
        remarks.append(
            f"x is a {tname} {x.shape}: np.matrix arithmetic keeps two dimensions "
            "(np.asarray(x).ravel() gives the course's (N,))"
        )
    if x.dtype.kind != "f":
        problems.append(f"x has dtype {x.dtype}, expected a real float dtype")
    return problems, remarks


def x_contract_line(method: str, x: Any, outcome, n: int, dataset: str) -> CheckLine:
    """The card line of `x_contract` for ``solve(A, b, method)``."""
    tname = outcome.types[0] if isinstance(outcome.types, tuple) else outcome.types
    problems, remarks = x_contract(x, tname, n, outcome.shim_calls)
    shape = getattr(x, "shape", "?")
    return CheckLine(
        f"solvers.solve_{method}",
        "returns x as N floats, (N,) or (N, 1)",
        "fail" if problems else "pass",
        dataset,
        problems[0] if problems else f"x {shape} {getattr(x, 'dtype', '?')}",
        tuple(problems + remarks),
        category="contract",
    )


def _small_line(worker: Worker, method: str, systems: Sequence[SmallSystem]) -> CheckLine:
    function = f"solvers.solve_{method}"
    check = "x on small general systems vs lstsq"
    errs = []
    for system in systems:
        outcome = worker.call("solvers", f"solve_{method}", system.A, system.b)
        if not outcome.ok:
            return call_failure(function, check, outcome, what=system.name)
        value = outcome.value
        x = value[0] if isinstance(value, tuple) and value else value
        try:
            x = np.asarray(x, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            return CheckLine(function, check, "fail", "", f"{system.name}: x is {outcome.types!r}")
        ref = system.x
        if x.shape != ref.shape:
            return CheckLine(
                function,
                check,
                "fail",
                "",
                f"{system.name}: x has {x.size} entries, expected {ref.size}",
            )
        errs.append((float(np.linalg.norm(x - ref) / np.linalg.norm(ref)), system.name))
    worst = max(e for e, _ in errs)
    failed = not worst <= SOLVE_RTOL
    diagnosis = []
    if failed:
        bad = {n for e, n in errs if not e <= SOLVE_RTOL}
        diagnosis.append(f"wrong x on: {', '.join(sorted(bad))}")
        kind = FACTOR_KIND[method]
        if kind is not None and kind[0] == "U":
            pivots = {sy.name for sy in systems if _pivots(sy.A, kind[1])}
            if bad <= pivots and pivots != {sy.name for sy in systems}:
                diagnosis.insert(
                    0,
                    "exactly the systems on which SuperLU pivots rows fail: the solve ignores "
                    "the row permutation (use lu.solve, or apply perm_r and perm_c around the "
                    "triangular solves with L and U)",
                )
        if "colamd" in method:
            diagnosis.insert(
                0,
                "a column-permuted factorization solves for the permuted unknowns: map them "
                "back (x = E y, or x[perm_c] = y)",
            )
    detail = ", ".join(f"{n}: {fmt(e)}" for e, n in errs)
    return CheckLine(
        function,
        check,
        "fail" if failed else "pass",
        "",
        f"relative error {detail}",
        tuple(diagnosis),
    )


def _solution_line(ref: Reference, method: str, x: Any, outcome, check: str) -> CheckLine:
    d = ref.dataset
    try:
        x = np.asarray(x, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return CheckLine("solvers.solve", check, "fail", d.name, f"x is {outcome.types!r}")
    if x.size != d.n_cols:
        return CheckLine(
            "solvers.solve",
            check,
            "fail",
            d.name,
            f"x has {x.size} entries, expected N = {d.n_cols}",
        )
    return agreement_line(
        "solvers.solve", check, ref, x, method, outcome.seconds, stand_in_remarks(outcome)
    )


def agreement_line(
    function: str,
    check: str,
    ref: Reference,
    x: np.ndarray,
    method: str,
    seconds: float,
    remarks: Sequence[str] = (),
    figures: tuple[str, ...] = (),
) -> CheckLine:
    """Compare a student's state with GTSAM's solution by the agreement rule (the student's
    decrement, the separation and the cost, in standard deviations; shape, offset and the
    relative cost shown for people)."""
    d = ref.dataset
    if not np.all(np.isfinite(x)):
        return CheckLine(
            function,
            check,
            "fail",
            d.name,
            f"x has {int((~np.isfinite(x)).sum())} non-finite entries",
        )
    traj, lms = d.layout.split(x)
    student = Result(RunId("external", method), d.model, traj, lms, ref.cost(x))
    verdict = ref.judge.agree(student, ref.solution)
    by_name = {c.name: c.value for c in verdict.criteria}
    shape = max(by_name["pose shape"], by_name["landmark shape"])
    detail = (
        f"λ {fmt(by_name['optimality'])} σ, separation {fmt(by_name['separation'])} σ; "
        f"shape {fmt(shape)} m, offset {fmt(by_name['offset'])} m, cost rel. "
        f"{fmt(by_name['cost rel'])} ({fmt(student.cost)} vs {fmt(ref.solution.cost)})"
    )
    diagnosis = list(remarks)
    if not verdict.passed:
        diagnosis += [
            f"{c.name}: {fmt(c.value)} > {fmt(c.tolerance)} {c.unit} ({c.detail})"
            for c in verdict.failed
        ]
    return CheckLine(
        function,
        check,
        "pass" if verdict.passed else "fail",
        d.name,
        detail,
        tuple(diagnosis),
        figures,
        seconds,
    )


def _pivots(A: sp.csr_array, ordering: str) -> bool:
    """Whether SuperLU pivots rows of ``AᵀA`` with this column ordering."""
    lu = spla.splu(sp.csc_matrix(A.T @ A), permc_spec=ordering)
    return bool(np.any(lu.perm_r != lu.perm_c))


def _logdet(AtA: sp.csc_array) -> float:
    lu = spla.splu(sp.csc_matrix(AtA), permc_spec="COLAMD")
    return float(np.sum(np.log(np.abs(lu.U.diagonal()))))


def _as_sparse(factor: Any) -> sp.csr_array | None:
    if sp.issparse(factor):
        return sp.csr_array(factor)
    if isinstance(factor, np.ndarray) and factor.ndim == 2:
        return sp.csr_array(factor)
    return None


def _upper_error(F: sp.csr_array) -> float:
    low = sp.tril(F, k=-1)
    top = abs(F).max() if F.nnz else 0.0
    return float(abs(low).max() / top) if low.nnz and top > 0 else 0.0


def _factor_line(
    method: str, factor: Any, type_name: Any, A, AtA, logdet: float, name: str, figures: Any
) -> CheckLine:
    function = f"solvers.solve_{method}"
    check = "returned factor by its identity"
    kind = FACTOR_KIND[method]
    N = AtA.shape[0]
    if kind is None:
        if factor is None:
            return CheckLine(function, check, "pass", name, "returns no factor (none expected)")
        F = _as_sparse(factor)
        nnz = f", nnz {F.nnz}" if F is not None else ""
        return CheckLine(
            function,
            check,
            "pass",
            name,
            f"returns a {type_name}{nnz} (none expected; not checked)",
        )
    letter, ordering = kind
    if factor is None:
        return CheckLine(
            function,
            check,
            "fail",
            name,
            f"returns no factor; the course returns {letter} for the spy plot",
        )
    if isinstance(factor, Opaque):
        return CheckLine(
            function,
            check,
            "fail",
            name,
            f"returns a {factor.type_name}, not a matrix: {factor.text}",
        )
    if isinstance(factor, SuperLUParts):
        return _superlu_line(function, check, factor, AtA, name, figures, method)
    F = _as_sparse(factor)
    if F is None or F.shape != (N, N):
        shape = getattr(factor, "shape", None)
        return CheckLine(
            function, check, "fail", name, f"{letter} has shape {shape}, expected {N} x {N}"
        )
    figs = _spy(figures, F, f"{name}-{method}-{letter}", f"{method}: {letter}")
    upper = _upper_error(F)
    checks = [f"nnz({letter}) = {F.nnz}"]
    if upper > TRIANGULAR_RTOL:
        return CheckLine(
            function,
            check,
            "fail",
            name,
            f"{letter} is not upper-triangular (below-diagonal entries up to "
            f"{fmt(upper)} of the largest); nnz {F.nnz}",
            (),
            figs,
        )
    err = _identity_error(letter, ordering, F, A, AtA)
    wrong = None if err <= FACTOR_RTOL else _wrong_ordering(function, letter, ordering, F, A, AtA)
    if wrong is not None:
        detail, why = wrong
        return CheckLine(function, check, "fail", name, detail, (why,), figs, category="contract")
    ok, found, notes = _identity(letter, ordering, F, err, logdet)
    return CheckLine(
        function, check, "pass" if ok else "fail", name, "; ".join(checks + found), notes, figs
    )


FILL_RATIO = 2.0
"""How much more fill one ordering's factor must have than the other's before the fill
alone tells which ordering a factor was made with (where neither identity holds)."""

ORDERING_FIX: dict[str, str] = {
    "COLAMD": "the bonus question's point is the fill-reducing ordering: pass "
    "permc_spec='COLAMD' (or apply a COLAMD permutation yourself)",
    "NATURAL": "the plain method must not reorder the columns (splu and the course's rz "
    "order with COLAMD unless told otherwise): pass permc_spec='NATURAL'",
}
"""What to do about a factor made with the wrong ordering, by the ordering expected."""


def _wrong_ordering(
    function: str, letter: str, ordering: str, F: sp.csr_array, A, AtA
) -> tuple[str, str] | None:
    """``(detail, diagnosis)`` when the factor ``F``, whose identity does not hold under
    ``ordering``, was made with the other ordering (docs/homework-rules.md, R3): its
    identity holds with the other ordering's permutations, or (neither holding) its fill
    is that ordering's; None otherwise."""
    other = "NATURAL" if ordering == "COLAMD" else "COLAMD"
    fill = {o: _reference_fill(letter, o, A, AtA) for o in (ordering, other)}
    by_identity = _identity_error(letter, other, F, A, AtA) <= FACTOR_RTOL
    apart = max(fill.values()) >= FILL_RATIO * min(fill.values())
    nearer_other = abs(np.log(F.nnz / fill[other])) < abs(np.log(F.nnz / fill[ordering]))
    if not (by_identity or (apart and nearer_other)):
        return None
    solver = function.removeprefix("solvers.")
    how = "factorizes with" if by_identity else "has the fill of"
    detail = f"{letter} has {F.nnz} non-zeros, {ordering}'s has {fill[ordering]}"
    return detail, f"{solver} {how} {other}, not {ordering}: {ORDERING_FIX[ordering]}"


def _identity(
    letter: str, ordering: str, F: sp.csr_array, err: float, logdet: float
) -> tuple[bool, list[str], tuple[str, ...]]:
    """Whether the triangular factor ``F`` (``U`` or ``R``) factors ``AᵀA`` with SuperLU's /
    SPQR's permutations for ``ordering`` (``err``: `_identity_error`), else by its
    determinant: ``(ok, what was checked, notes)``."""
    checks: list[str] = []
    notes: list[str] = []
    if letter == "U":
        if err <= FACTOR_RTOL:
            checks.append(f"Pr AᵀA Pc = L U with SuperLU's L, Pr, Pc ({ordering}): {fmt(err)}")
            return True, checks, ()
        notes.append(
            f"Pr AᵀA Pc = L U does not hold with SuperLU's L, Pr, Pc for "
            f"{ordering} ({fmt(err)}): L and the permutations were not returned, so "
            "only the determinant is checkable"
        )
        diag = np.abs(F.diagonal())
        value = float(np.sum(np.log(diag))) if np.all(diag > 0) else -np.inf
    else:
        if err <= FACTOR_RTOL:
            checks.append(f"RᵀR = Eᵀ AᵀA E with SPQR's E ({ordering}): {fmt(err)}")
            return True, checks, ()
        notes.append(
            f"RᵀR = Eᵀ AᵀA E does not hold with SPQR's E for {ordering} "
            f"({fmt(err)}): E was not returned, so only the determinant is checkable"
        )
        diag = np.abs(F.diagonal())
        value = 2.0 * float(np.sum(np.log(diag))) if np.all(diag > 0) else -np.inf
    rel = abs(value - logdet) / max(abs(logdet), 1.0)
    checks.append(f"log det: {fmt(value)} vs log det AᵀA {fmt(logdet)}")
    ok = rel <= LOGDET_RTOL
    if not ok:
        notes.append(
            f"the factor's determinant differs from det AᵀA (relative {fmt(rel)}): "
            f"it is not a factor of AᵀA"
        )
    return ok, checks, tuple(notes)


def _identity_error(letter: str, ordering: str, F: sp.csr_array, A, AtA) -> float:
    """Relative error of ``Pr AᵀA Pc = L U`` (SuperLU's L, Pr, Pc) or ``RᵀR = Eᵀ AᵀA E``
    (SPQR's E) for the factor ``F`` under ``ordering``."""
    if letter == "U":
        L, Pr, Pc = _superlu_reference(AtA, ordering)
        return _rel(Pr @ AtA @ Pc - L @ F, AtA)
    N = AtA.shape[0]
    E = _spqr_permutation(A, ordering)
    P = sp.csr_array((np.ones(N), (E, np.arange(N))), shape=(N, N))
    return _rel(F.T @ F - P.T @ AtA @ P, AtA)


def _reference_fill(letter: str, ordering: str, A, AtA) -> int:
    """Non-zeros of SuperLU's ``U`` of ``AᵀA`` / SPQR's ``R`` of ``A`` under ``ordering``."""
    if letter == "U":
        return int(spla.splu(sp.csc_matrix(AtA), permc_spec=ordering).U.nnz)
    import sparseqr

    code = getattr(sparseqr.lib, f"SPQR_ORDERING_{ordering}")
    _, R, _, _ = sparseqr.rz(sp.coo_matrix(A), np.zeros(A.shape[0]), ordering=code)
    return int(R.nnz)


def _superlu_line(function, check, lu: SuperLUParts, AtA, name, figures, method) -> CheckLine:
    L, U = sp.csr_array(lu.L), sp.csr_array(lu.U)
    N = AtA.shape[0]
    Pr = sp.csr_array((np.ones(N), (lu.perm_r, np.arange(N))), shape=(N, N))
    Pc = sp.csr_array((np.ones(N), (np.arange(N), lu.perm_c)), shape=(N, N))
    err = _rel(Pr @ AtA @ Pc - L @ U, AtA)
    figs = _spy(figures, U, f"{name}-{method}-U", f"{method}: U")
    ok = err <= FACTOR_RTOL
    detail = f"returns the SuperLU object: Pr AᵀA Pc = L U to {fmt(err)}; nnz(U) {U.nnz}"
    ordering = FACTOR_KIND[method][1]  # type: ignore[index]
    natural = bool(np.all(np.asarray(lu.perm_c) == np.arange(N)))
    if ok and natural != (ordering == "NATURAL"):
        used = "NATURAL" if natural else "a column permutation"
        fill = _reference_fill("U", ordering, None, AtA)
        return CheckLine(
            function,
            check,
            "fail",
            name,
            f"U has {U.nnz} non-zeros, {ordering}'s has {fill}",
            (
                f"{function.removeprefix('solvers.')} factorizes with {used}, not {ordering}: "
                + ORDERING_FIX[ordering],
            ),
            figs,
            category="contract",
        )
    return CheckLine(
        function,
        check,
        "pass" if ok else "fail",
        name,
        detail,
        () if ok else ("the SuperLU object does not factor AᵀA",),
        figs,
    )


def _superlu_reference(AtA, ordering: str):
    lu = spla.splu(sp.csc_matrix(AtA), permc_spec=ordering)
    N = AtA.shape[0]
    Pr = sp.csr_array((np.ones(N), (lu.perm_r, np.arange(N))), shape=(N, N))
    Pc = sp.csr_array((np.ones(N), (np.arange(N), lu.perm_c)), shape=(N, N))
    return sp.csr_array(lu.L), Pr, Pc


def _spqr_permutation(A, ordering: str) -> np.ndarray:
    N = A.shape[1]
    if ordering == "NATURAL":
        return np.arange(N)
    import sparseqr

    code = getattr(sparseqr.lib, f"SPQR_ORDERING_{ordering}")
    _, _, E, _ = sparseqr.rz(sp.coo_matrix(A), np.zeros(A.shape[0]), ordering=code)
    return np.asarray(E, dtype=np.int64)


def _rel(diff, ref) -> float:
    return float(spla.norm(sp.csr_array(diff)) / max(spla.norm(sp.csr_array(ref)), 1e-300))


def _spy(figures: Any, F, key: str, title: str) -> tuple[str, ...]:
    if figures is None or not figures.enabled:
        return ()
    return (figures.spy(F, key, title),)
