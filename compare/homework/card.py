"""The report card: one line per (function, check, dataset), with verdict, figures and diagnosis.

Rendered three ways: a terminal table (`ReportCard.pretty_str`), Markdown with the figures
linked (`ReportCard.to_markdown`), and plain JSON (`ReportCard.to_json_dict`).
"""

from __future__ import annotations

import math
import shutil
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

Verdict = Literal["pass", "fail", "skip"]
"""``skip``: the check could not run (a file absent from the folder, a prerequisite failed);
the line says why. Skips do not fail the card."""

VERDICT_MARK: dict[str, str] = {"pass": "PASS", "fail": "FAIL", "skip": "skip"}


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
        }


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
    """Versions the student's code ran with (python, numpy)."""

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

    # -- rendering ----------------------------------------------------------------------

    def pretty_str(self, *, width: int | None = None) -> str:
        """The terminal table: verdict, function, check, dataset and the measured detail
        (on its own line when it does not fit); diagnoses and figures under their line.

        ``width`` defaults to the terminal's (100 when not a terminal)."""
        width = width or shutil.get_terminal_size((100, 24)).columns
        headers = ("", "function", "check", "dataset")
        rows = [(VERDICT_MARK[ln.verdict], ln.function, ln.check, ln.dataset) for ln in self.lines]
        widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(headers)]
        lead = sum(widths) + 2 * len(widths)
        indent = " " * (widths[0] + 2)
        wrap = textwrap.TextWrapper(
            width=max(40, width),
            initial_indent=indent + "→ ",
            subsequent_indent=indent + "  ",
            break_on_hyphens=False,
        )
        detail_wrap = textwrap.TextWrapper(
            width=max(40, width),
            initial_indent=indent + "  ",
            subsequent_indent=indent + "  ",
            break_on_hyphens=False,
        )
        out = [f"slam-xcheck homework {self.folder}"]
        out.append("  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)) + "  detail")
        for line, row in zip(self.lines, rows, strict=True):
            head = "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True))
            if lead + len(line.detail) <= width:
                out.append(f"{head}  {line.detail}".rstrip())
            else:
                out.append(head.rstrip())
                out.extend(detail_wrap.wrap(line.detail))
            for d in line.diagnosis:
                out.extend(wrap.wrap(d))
            if line.failed:
                out.extend(f"{indent}  figure: {f}" for f in line.figures)
        if self.notes:
            out.append("notes:")
            for n in self.notes:
                out.extend(
                    textwrap.wrap(
                        n, width=max(40, width), initial_indent="  - ", subsequent_indent="    "
                    )
                )
        out.append(
            self.summary() + (f" in {self.seconds:.1f} s" if math.isfinite(self.seconds) else "")
        )
        return "\n".join(out)

    def to_markdown(self) -> str:
        """Markdown: a summary, the table, then each failure's diagnosis and every figure
        (paths relative to the report folder)."""
        out = [f"# Homework check: `{self.folder}`", "", f"**{self.summary()}**", ""]
        if self.datasets:
            out.append("Datasets: " + ", ".join(f"`{d}`" for d in self.datasets))
            out.append("")
        out.append("| verdict | function | check | dataset | detail |")
        out.append("| --- | --- | --- | --- | --- |")
        for ln in self.lines:
            cells = [VERDICT_MARK[ln.verdict], f"`{ln.function}`", ln.check, ln.dataset, ln.detail]
            out.append("| " + " | ".join(_md_cell(c) for c in cells) + " |")
        out.append("")
        failures = self.failures()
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
            "notes": list(self.notes),
            "seconds": self.seconds if math.isfinite(self.seconds) else None,
            "environment": dict(self.environment),
        }


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def merge_lines(groups: Sequence[Sequence[CheckLine]]) -> tuple[CheckLine, ...]:
    """Concatenate line groups in order."""
    return tuple(line for group in groups for line in group)
