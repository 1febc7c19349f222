"""The report card: one line per (function, check, dataset), with verdict, figures and diagnosis.

Rendered three ways: a terminal card (`ReportCard.pretty_str`), Markdown with the figures
linked (`ReportCard.to_markdown`), and plain JSON (`ReportCard.to_json_dict`).

The terminal card leads with a summary block: the verdict, then one line per *root cause*
(`root_causes`: a student function and what is wrong with it, with how many failed checks
it explains), then the failures, most important first (`importance`: wrong values, then
broken contracts, crashes, dependence on globals; root causes before the end-to-end lines
they explain), then the passing checks collapsed to one line per function (``verbose``
lists every line in run order; ``failures_only`` leaves the passes out).
"""

from __future__ import annotations

import math
import re
import shutil
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

Verdict = Literal["pass", "fail", "skip"]
"""``skip``: the check could not run (a file absent from the folder, a prerequisite failed);
the line says why. Skips do not fail the card."""

VERDICT_MARK: dict[str, str] = {"pass": "PASS", "fail": "FAIL", "skip": "skip"}

CATEGORY_RANK: dict[str, int] = {"value": 0, "contract": 1, "crash": 2, "isolation": 3}
"""Order of failures on the card by `CheckLine.category`: a wrong number first, a crash of
an optional path later."""

MAX_REMARKS = 6
"""Distinct remarks of passing lines shown on the collapsed card (``verbose`` shows all)."""


@dataclass(frozen=True)
class CheckLine:
    """One line of the report card."""

    function: str
    """The student's function, ``module.name`` (``linear.create_linear_system``)."""
    check: str
    """What was checked, short (``odometry blocks vs GTSAM``)."""
    verdict: Verdict
    """Outcome of the check."""
    dataset: str = ""
    """Dataset the check ran on; empty for probes that use no dataset."""
    detail: str = ""
    """The measured figures behind the verdict (worst error, counts, nnz)."""
    diagnosis: tuple[str, ...] = ()
    """For a failure: what is wrong, as specifically as the pattern allows (first failing
    blocks with ids, the recognised mistake). Also remarks on a pass (a convention that
    differs from GTSAM's but is equivalent)."""
    figures: tuple[str, ...] = ()
    """Figure files written for this line, relative to the report folder."""
    seconds: float = float("nan")
    """Time the student's code took for this check, when measured."""
    category: str = "value"
    """What kind of check: ``value`` (numbers against GTSAM), ``contract`` (shapes, types
    of what is returned), ``crash`` (the call raised, timed out or died), ``isolation``
    (dependence on arguments only); orders the failures on the card."""
    caused_by: tuple[str, ...] = ()
    """For an end-to-end line: the student's functions it called whose own checks failed
    (its likely causes; the line is then a consequence, not a root cause)."""
    calls: tuple[str, ...] = ()
    """Student functions the check's call actually ran (``module.function``), when traced."""
    inherits: tuple[str, ...] = ()
    """For a line that fails on its own: the failing callees whose mistakes it inherits
    too (the run with their references in place still failed, differently;
    `compare.homework.checks.substitution`)."""

    @property
    def failed(self) -> bool:
        """True for a failed check."""
        return self.verdict == "fail"

    def with_diagnosis(self, *extra: str) -> CheckLine:
        """This line with ``extra`` appended to its diagnosis (a new line; frozen)."""
        return replace(self, diagnosis=(*self.diagnosis, *extra))

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "function": self.function,
            "check": self.check,
            "verdict": self.verdict,
            "dataset": self.dataset,
            "detail": self.detail,
            "diagnosis": list(self.diagnosis),
            "figures": list(self.figures),
            "seconds": self.seconds if math.isfinite(self.seconds) else None,
            "category": self.category,
            "caused_by": list(self.caused_by),
            "calls": list(self.calls),
            "inherits": list(self.inherits),
        }


@dataclass(frozen=True)
class RootCause:
    """One mistake of one student function, and the failed checks it explains."""

    function: str
    """The student's function (``linear.create_linear_system``)."""
    what: str
    """What is wrong: the first diagnosis of its first failed line without counts and
    examples (up to its first ``;``, ``, e.g.`` or ``[reproduced``), else its detail."""
    lines: tuple[int, ...]
    """Indices (into `ReportCard.lines`) of the failed lines it explains: its own, and the
    end-to-end lines that called the function (`CheckLine.caused_by`)."""
    category: str = "value"
    """The `CheckLine.category` of its own lines."""
    consequences: tuple[str, ...] = ()
    """Other functions whose failed checks it explains (its callers', inherited), in order."""
    inherits: tuple[str, ...] = ()
    """Callees whose mistakes its function inherits besides this one of its own."""

    @property
    def explains(self) -> int:
        """Number of failed checks it explains."""
        return len(self.lines)

    def summary(self) -> str:
        """``explains 9 checks, including nonlinear.create_linear_system's blocks, ...``
        and, when its function inherits too, which mistakes."""
        text = f"explains {self.explains} check{'s' if self.explains != 1 else ''}"
        if self.consequences:
            text += ", including " + ", ".join(_owned(f) for f in self.consequences)
        if self.inherits:
            text += (
                f"; {self.function} fails on its own and also inherits the mistake of "
                + ", ".join(self.inherits)
            )
        return text

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "function": self.function,
            "what": self.what,
            "explains": self.explains,
            "lines": list(self.lines),
            "category": self.category,
            "consequences": list(self.consequences),
            "inherits": list(self.inherits),
        }


def _owned(function: str) -> str:
    """``create_linear_system's blocks``, ``nonlinear.py (script)``'s runs."""
    if function.endswith("(script)"):
        return f"the runs of {function.removesuffix(' (script)')}"
    if function.endswith("create_linear_system"):
        return f"{function}'s blocks"
    return f"{function}'s checks"


_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?([eE][-+]?\d+)?")


def _cause_text(line: CheckLine) -> str:
    """The first diagnosis (else the detail) without its counts and examples: up to its
    first ``; ``, ``, e.g.`` or `` [reproduced`` (the evidence)."""
    text = line.diagnosis[0] if line.diagnosis else line.detail
    for stop in ("; ", ", e.g.", " [reproduced"):
        text = text.split(stop)[0]
    return text.strip() or line.check


def _cause_key(line: CheckLine) -> tuple[str, str]:
    """Lines of one function whose causes differ only in their figures (counts, ratios,
    indices: the same mistake on another dataset) share a root cause."""
    return line.function, _NUMBER.sub("#", _cause_text(line))


def root_causes(lines: Sequence[CheckLine]) -> tuple[RootCause, ...]:
    """The root causes of the failed ``lines``, most important first.

    A failed line with no `CheckLine.caused_by` is a root cause's own line; lines of one
    function with the same cause text are one root cause. A line with ``caused_by`` is a
    consequence: it is counted by the first root cause of each function it names (and is a
    root cause of its own only when none of them has one).
    """
    groups: dict[tuple[str, str], list[int]] = {}
    categories: dict[tuple[str, str], str] = {}
    texts: dict[tuple[str, str], str] = {}
    consequences = []
    for k, line in enumerate(lines):
        if not line.failed:
            continue
        if line.caused_by:
            consequences.append(k)
            continue
        key = _cause_key(line)
        groups.setdefault(key, []).append(k)
        categories.setdefault(key, line.category)
        texts.setdefault(key, _cause_text(line))

    def rank(key: tuple[str, str]) -> tuple[int, int, int]:
        return (CATEGORY_RANK.get(categories[key], 9), -len(groups[key]), groups[key][0])

    order = sorted(groups, key=rank)
    first_of: dict[str, tuple[str, str]] = {}
    for key in order:
        first_of.setdefault(key[0], key)
    inherited = {lines[k].function: lines[k].caused_by for k in consequences}

    def roots(function: str, seen: frozenset[str] = frozenset()) -> list[tuple[str, str]]:
        """The root causes a consequence naming ``function`` counts under: that
        function's first, or (a function whose failures are all inherited) its causes'."""
        if function in first_of:
            return [first_of[function]]
        if function in seen or function not in inherited:
            return []
        return [r for f in inherited[function] for r in roots(f, seen | {function})]

    for k in consequences:
        owners = [r for f in lines[k].caused_by for r in roots(f)]
        if not owners:
            key = _cause_key(lines[k])
            groups.setdefault(key, []).append(k)
            categories.setdefault(key, lines[k].category)
            texts.setdefault(key, _cause_text(lines[k]))
            if key not in order:
                order.append(key)
        for key in dict.fromkeys(owners):
            groups[key].append(k)
    out = []
    for key in order:
        ks = sorted(groups[key])
        others = tuple(dict.fromkeys(lines[k].function for k in ks if lines[k].function != key[0]))
        inherits = tuple(dict.fromkeys(f for k in ks for f in lines[k].inherits))
        out.append(RootCause(key[0], texts[key], tuple(ks), categories[key], others, inherits))
    return tuple(out)


def importance(lines: Sequence[CheckLine]) -> list[int]:
    """Indices of the failed ``lines``, most important first: by root cause (in
    `root_causes` order), a root cause's own lines before its consequences, then run order."""
    rank: dict[int, tuple[int, int]] = {}
    for r, cause in enumerate(root_causes(lines)):
        for k in cause.lines:
            rank.setdefault(k, (r, 1 if lines[k].caused_by else 0))
    failed = [k for k, line in enumerate(lines) if line.failed]
    return sorted(failed, key=lambda k: (*rank.get(k, (len(rank), 1)), k))


@dataclass(frozen=True)
class PhaseTime:
    """Where one phase of a check spent its time: in the student's code, or in ours."""

    phase: str
    """``start`` (the sandbox and the child), ``reference`` (GTSAM's answers), a check
    group (``linear``, ``solvers``, ``nonlinear``, ``end_to_end``, ``isolation``), or
    ``close``."""
    seconds: float
    """Wall time of the phase [s]."""
    theirs: float
    """Of it, seconds inside calls of the student's code in the child [s] (the child's own
    measure of each call; a call that timed out or died counts whole)."""
    cpu: float = float("nan")
    """CPU seconds the grading process itself used in the phase [s]: our share as the
    machine's load leaves it out (wall time includes waiting for a core)."""

    @property
    def ours(self) -> float:
        """The rest [s]: the grader (references, comparisons, diagnoses, transfers)."""
        return max(0.0, self.seconds - self.theirs)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "phase": self.phase,
            "seconds": self.seconds,
            "theirs": self.theirs,
            "ours": self.ours,
            "ours_cpu": self.cpu if math.isfinite(self.cpu) else None,
        }


def timing_line(timing: Sequence[PhaseTime]) -> str:
    """``time: theirs 6.2 s, ours 4.6 s; per phase (theirs/ours): start 0.0/1.4, ...``."""
    theirs = sum(p.theirs for p in timing)
    ours = sum(p.ours for p in timing)
    phases = ", ".join(f"{p.phase} {p.theirs:.1f}/{p.ours:.1f}" for p in timing)
    return f"time: theirs {theirs:.1f} s, ours {ours:.1f} s; per phase (theirs/ours s): {phases}"


@dataclass(frozen=True)
class ReportCard:
    """Every check of one student folder."""

    folder: str
    """The student's folder as given."""
    datasets: tuple[str, ...]
    """Names of the datasets checked on, in order."""
    lines: tuple[CheckLine, ...]
    """The checks, in the order they ran."""
    notes: tuple[str, ...] = ()
    """Remarks on the run as a whole: stand-in modules, the ``rz`` shim, worker restarts."""
    seconds: float = float("nan")
    """Wall time of the whole check."""
    environment: dict[str, str] = field(default_factory=dict)
    """Versions the student's code ran with (python, numpy, scipy, sparseqr)."""
    timing: tuple[PhaseTime, ...] = ()
    """The time of each phase, split into the student's and ours."""

    @property
    def passed(self) -> bool:
        """No line failed."""
        return not any(line.failed for line in self.lines)

    @property
    def counts(self) -> dict[str, int]:
        """Number of lines per verdict."""
        out = {"pass": 0, "fail": 0, "skip": 0}
        for line in self.lines:
            out[line.verdict] += 1
        return out

    def failures(self) -> tuple[CheckLine, ...]:
        """The failed lines."""
        return tuple(line for line in self.lines if line.failed)

    def summary(self) -> str:
        """One line: the verdict and the counts."""
        c = self.counts
        verdict = "PASS" if self.passed else "FAIL"
        return f"{verdict}: {c['pass']} passed, {c['fail']} failed, {c['skip']} skipped"

    def root_causes(self) -> tuple[RootCause, ...]:
        """`root_causes` of this card's lines."""
        return root_causes(self.lines)

    # -- rendering ----------------------------------------------------------------------

    def pretty_str(
        self, *, width: int | None = None, verbose: bool = False, failures_only: bool = False
    ) -> str:
        """The terminal card: the summary block (verdict, root causes), the failures most
        important first with their diagnoses and figures, the passing checks collapsed to
        one line per function, remarks, notes and the environment.

        Parameters
        ----------
        width : int, optional
            Columns; defaults to the terminal's (100 when not a terminal).
        verbose : bool
            Every line in run order (the full table) instead of the collapsed passes.
        failures_only : bool
            Leave out the passing and skipped checks and their remarks.
        """
        width = max(40, width or shutil.get_terminal_size((100, 24)).columns)
        out = [f"slam-xcheck homework {self.folder}"]
        timing = f" in {self.seconds:.1f} s" if math.isfinite(self.seconds) else ""
        datasets = f" on {', '.join(self.datasets)}" if self.datasets else ""
        out.append(self.summary() + timing + datasets)
        causes = self.root_causes()
        if causes:
            out.append("root causes:")
            for r, cause in enumerate(causes, 1):
                text = f"{r}. {cause.function}: {cause.what} ({cause.summary()})"
                out.extend(
                    textwrap.wrap(text, width, initial_indent="  ", subsequent_indent="     ")
                )
        if verbose and not failures_only:
            out.extend(_table(self.lines, width))
        else:
            order = importance(self.lines)
            if order:
                out.append("failures, most important first:")
                out.extend(
                    _table(
                        [self.lines[k] for k in order], width, _repeats(causes, order, self.lines)
                    )
                )
            skipped = [ln for ln in self.lines if ln.verdict == "skip"]
            if skipped and not failures_only:
                out.append("skipped:")
                out.extend(_table(skipped, width))
        if not (verbose or failures_only):
            out.extend(self._collapsed(width))
        if self.notes and not failures_only:
            out.append("notes:")
            for n in self.notes:
                out.extend(textwrap.wrap(n, width, initial_indent="  - ", subsequent_indent="    "))
        if self.timing:
            out.extend(textwrap.wrap(timing_line(self.timing), width, subsequent_indent="  "))
        if self.environment:
            env = ", ".join(f"{k} {v}" for k, v in self.environment.items())
            out.extend(textwrap.wrap(f"environment: {env}", width, subsequent_indent="  "))
        return "\n".join(out)

    def _collapsed(self, width: int) -> list[str]:
        """One line per function of the passing checks, and their distinct remarks."""
        passed: dict[str, int] = {}
        for ln in self.lines:
            if ln.verdict == "pass":
                passed[ln.function] = passed.get(ln.function, 0) + 1
        if not passed:
            return []
        out = ["passed (--verbose lists every check):"]
        name_w = max(len(f) for f in passed)
        out += [
            f"  PASS  {f.ljust(name_w)}  {n} check{'s' if n != 1 else ''}"
            for f, n in passed.items()
        ]
        remarks = list(
            dict.fromkeys(
                f"{ln.function}: {d}"
                for ln in self.lines
                if ln.verdict == "pass"
                for d in ln.diagnosis
            )
        )
        if remarks:
            out.append("remarks on passing checks:")
            for text in remarks[:MAX_REMARKS]:
                out.extend(
                    textwrap.wrap(text, width, initial_indent="  - ", subsequent_indent="    ")
                )
            if len(remarks) > MAX_REMARKS:
                out.append(f"  ... and {len(remarks) - MAX_REMARKS} more (--verbose)")
        return out

    def to_markdown(self) -> str:
        """Markdown: a summary, the table, then each failure's diagnosis and every figure
        (paths relative to the report folder)."""
        out = [f"# Homework check: `{self.folder}`", "", f"**{self.summary()}**", ""]
        if self.timing:
            out += [timing_line(self.timing), ""]
        causes = self.root_causes()
        if causes:
            out += ["Root causes:", ""]
            out += [
                f"{r}. `{c.function}`: {_md_cell(c.what)} ({_md_cell(c.summary())})"
                for r, c in enumerate(causes, 1)
            ]
            out.append("")
        if self.datasets:
            out.append("Datasets: " + ", ".join(f"`{d}`" for d in self.datasets))
            out.append("")
        out.append("| verdict | function | check | dataset | detail |")
        out.append("| --- | --- | --- | --- | --- |")
        for ln in self.lines:
            cells = [VERDICT_MARK[ln.verdict], f"`{ln.function}`", ln.check, ln.dataset, ln.detail]
            out.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
        out.append("")
        failures = [self.lines[k] for k in importance(self.lines)]
        if failures:
            out += ["## Diagnosis", ""]
            for ln in failures:
                where = f" on `{ln.dataset}`" if ln.dataset else ""
                out.append(f"### `{ln.function}`: {ln.check}{where}")
                out.append("")
                out.append(ln.detail)
                out.append("")
                out.extend(f"- {d}" for d in ln.diagnosis)
                out.append("")
        remarks = [ln for ln in self.lines if not ln.failed and ln.diagnosis]
        if remarks:
            out += ["## Remarks", ""]
            for ln in remarks:
                out.extend(f"- `{ln.function}` ({ln.check}): {d}" for d in ln.diagnosis)
            out.append("")
        figures = [(ln, f) for ln in self.lines for f in ln.figures]
        if figures:
            out += ["## Figures", ""]
            for ln, f in figures:
                caption = f"{ln.function}: {ln.check}" + (f" ({ln.dataset})" if ln.dataset else "")
                out += [f"![{_md_cell(caption)}]({f})", ""]
        if self.notes:
            out += ["## Notes", ""]
            out.extend(f"- {n}" for n in self.notes)
            out.append("")
        return "\n".join(out)

    def to_json_dict(self) -> dict[str, Any]:
        """Plain-JSON form (the schema is in `compare.cli.homework`)."""
        return {
            "folder": self.folder,
            "passed": self.passed,
            "counts": self.counts,
            "datasets": list(self.datasets),
            "lines": [ln.to_json_dict() for ln in self.lines],
            "root_causes": [c.to_json_dict() for c in self.root_causes()],
            "notes": list(self.notes),
            "seconds": self.seconds if math.isfinite(self.seconds) else None,
            "timing": {
                "theirs": sum(p.theirs for p in self.timing),
                "ours": sum(p.ours for p in self.timing),
                "ours_cpu": sum(p.cpu for p in self.timing if math.isfinite(p.cpu)),
                "phases": [p.to_json_dict() for p in self.timing],
            },
            "environment": dict(self.environment),
        }


def _repeats(
    causes: Sequence[RootCause], order: Sequence[int], lines: Sequence[CheckLine]
) -> dict[int, str]:
    """Positions (in ``order``) of root-cause lines whose cause an earlier line of the same
    root cause already explained in full: their first diagnosis shrinks to a reference."""
    number: dict[int, int] = {}
    for r, cause in enumerate(causes, 1):
        for k in cause.lines:
            if not lines[k].caused_by:
                number.setdefault(k, r)
    seen: set[int] = set()
    out = {}
    for pos, k in enumerate(order):
        if k not in number:
            continue
        r = number[k]
        if r in seen:
            out[pos] = f"root cause {r} again (as above)"
        seen.add(r)
    return out


def _table(
    lines: Sequence[CheckLine], width: int, short: dict[int, str] | None = None
) -> list[str]:
    """Rows ``verdict function check dataset detail`` (the detail on its own line when it
    does not fit), diagnoses and a failed line's figures under each; for positions in
    ``short``, that remark in place of the first diagnosis."""
    headers = ("", "function", "check", "dataset")
    rows = [(VERDICT_MARK[ln.verdict], ln.function, ln.check, ln.dataset) for ln in lines]
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]
    lead = sum(widths) + 2 * len(widths)
    indent = " " * (widths[0] + 2)
    wrap = textwrap.TextWrapper(
        width=width,
        initial_indent=indent + "→ ",
        subsequent_indent=indent + "  ",
        break_on_hyphens=False,
    )
    detail_wrap = textwrap.TextWrapper(
        width=width,
        initial_indent=indent + "  ",
        subsequent_indent=indent + "  ",
        break_on_hyphens=False,
    )
    out = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)) + "  detail"]
    for pos, (line, row) in enumerate(zip(lines, rows, strict=True)):
        head = "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True))
        if lead + len(line.detail) <= width:
            out.append(f"{head}  {line.detail}".rstrip())
        else:
            out.append(head.rstrip())
            out.extend(detail_wrap.wrap(line.detail))
        shown = line.diagnosis
        if short and pos in short:  # the first diagnosis is the root cause's, shown above
            shown = (short[pos], *line.diagnosis[1:])
        for d in shown:
            out.extend(wrap.wrap(d))
        if line.failed:
            out.extend(f"{indent}  figure: {f}" for f in line.figures)
    return out


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def merge_lines(groups: Sequence[Sequence[CheckLine]]) -> tuple[CheckLine, ...]:
    """Concatenate line groups in order."""
    return tuple(line for group in groups for line in group)
