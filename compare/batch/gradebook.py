"""The class gradebook: one row per student from the card's JSON, and its three files.

``gradebook.csv`` (imports into a spreadsheet as is), ``gradebook.json`` (the rows and the
run's figures) and ``report.md`` (worst first, each id linking to ``cards/ID/report.md``).
Rows read only the card fields every card has (``passed``, ``counts``, ``lines``,
``notes``, ``seconds``) and ``root_causes`` when a card carries it.
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from ..cli.output import with_schema
from .store import write_atomic

RowVerdict = Literal["error", "missing", "fail", "incomplete", "pass"]
"""``error``: the check could not run (no course file, a worker lost twice); ``missing``:
on the roster, no folder; ``fail``: some check failed; ``incomplete``: nothing failed but
course files are absent; ``pass``: every file there and every check passed."""

VERDICT_ORDER: dict[str, int] = {"error": 0, "missing": 1, "fail": 2, "incomplete": 3, "pass": 4}
"""Worst first."""

COLUMNS = (
    "id",
    "name",
    "verdict",
    "passed",
    "failed",
    "skipped",
    "score",
    "max_score",
    "missing_files",
    "failing_functions",
    "root_causes",
    "cause_ids",
    "first_failure",
    "seconds",
    "theirs_seconds",
    "ours_seconds",
    "error",
    "card",
)
"""Columns of ``gradebook.csv``, in order (lists joined with ``; ``). ``cause_ids`` are the
student's root causes as numbered in the class overview (`class_overview`,
``root_causes.csv``); ``theirs_seconds`` / ``ours_seconds`` split ``seconds`` into the
student's code and the checker's."""

CAUSE_COLUMNS = ("cause", "function", "mistake", "students", "ids")
"""Columns of ``root_causes.csv``: one row per root cause of the class, most common first."""

_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?([eE][-+]?\d+)?")


def card_row(
    student: str,
    name: str,
    card: Mapping[str, Any] | None,
    *,
    missing_files: Sequence[str] = (),
    error: str | None = None,
    score: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """The gradebook row of one submission.

    Parameters
    ----------
    student, name : str
        Id (the folder name) and name from the roster (empty when not on it).
    card : mapping or None
        The card's JSON (`ReportCard.to_json_dict`); None when the check did not run.
    missing_files : sequence of str
        Course files absent from the folder.
    error : str, optional
        Why the check did not run.
    score : (float, float), optional
        Points and maximum (`compare.homework.gradescope.card_score`) when weights are given.
    """
    counts = dict(card.get("counts", {})) if card is not None else {}
    lines = list(card.get("lines", [])) if card is not None else []
    failing = [ln for ln in lines if ln.get("verdict") == "fail"]
    if error is not None or card is None:
        verdict: RowVerdict = "error"
    elif not card.get("passed", False):
        verdict = "fail"
    elif missing_files:
        verdict = "incomplete"
    else:
        verdict = "pass"
    first = failing[0] if failing else None
    return {
        "id": student,
        "name": name,
        "verdict": verdict,
        "passed": int(counts.get("pass", 0)),
        "failed": int(counts.get("fail", 0)),
        "skipped": int(counts.get("skip", 0)),
        "score": None if score is None else score[0],
        "max_score": None if score is None else score[1],
        "missing_files": list(missing_files),
        "failing_functions": list(dict.fromkeys(str(ln.get("function")) for ln in failing)),
        "root_causes": _root_causes(card),
        "first_failure": None
        if first is None
        else f"{first.get('function')}: {first.get('detail')}",
        "cause_ids": [],
        "seconds": None if card is None else card.get("seconds"),
        **_split(card),
        "error": error,
        "card": f"cards/{student}/report.md" if card is not None or error is not None else None,
    }


def missing_row(student: str, name: str) -> dict[str, Any]:
    """The row of a roster id with no submission folder."""
    row = card_row(student, name, None, error="no submission folder")
    return {**row, "verdict": "missing", "card": None}


def _split(card: Mapping[str, Any] | None) -> dict[str, float | None]:
    """``theirs_seconds`` and ``ours_seconds`` of a card's ``timing`` (None without)."""
    timing = card.get("timing") if card is not None else None
    if not isinstance(timing, Mapping):
        return {"theirs_seconds": None, "ours_seconds": None}
    return {"theirs_seconds": timing.get("theirs"), "ours_seconds": timing.get("ours")}


def _root_causes(card: Mapping[str, Any] | None) -> list[str]:
    """The card's root causes when it has them (strings, ``{function, what}`` objects, or
    objects with a title)."""
    causes = card.get("root_causes") if card is not None else None
    if not isinstance(causes, list):
        return []
    out = []
    for cause in causes:
        if isinstance(cause, Mapping) and "function" in cause and "what" in cause:
            text = f"{cause['function']}: {cause['what']}"
        elif isinstance(cause, Mapping):
            text = next(
                (str(cause[k]) for k in ("title", "summary", "cause", "text") if k in cause),
                json.dumps(cause, sort_keys=True),
            )
        else:
            text = str(cause)
        out.append(text)
    return out


def cause_key(text: str) -> str:
    """A root cause with its figures (counts, ratios, line numbers) as ``#``: the same
    mistake of two students is one entry of the overview."""
    return _NUMBER.sub("#", text)


def class_overview(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per root cause of the class, how many students have it and who, most common first.

    Returns
    -------
    list of dict
        ``cause`` (``C1``, ...), ``function``, ``mistake`` (the first student's wording),
        ``students`` (count), ``ids`` (sorted).
    """
    found: dict[str, dict[str, Any]] = {}
    for row in sorted(rows, key=lambda r: r["id"]):
        for text in row.get("root_causes") or ():
            entry = found.setdefault(cause_key(text), {"text": text, "ids": []})
            if row["id"] not in entry["ids"]:
                entry["ids"].append(row["id"])
    ordered = sorted(found.values(), key=lambda e: (-len(e["ids"]), e["text"]))
    out = []
    for k, entry in enumerate(ordered, 1):
        function, _, mistake = entry["text"].partition(": ")
        out.append(
            {
                "cause": f"C{k}",
                "function": function,
                "mistake": mistake,
                "students": len(entry["ids"]),
                "ids": entry["ids"],
            }
        )
    return out


def with_cause_ids(
    rows: Sequence[Mapping[str, Any]], overview: Sequence[Mapping[str, Any]]
) -> list[dict[str, Any]]:
    """``rows`` with ``cause_ids`` filled from the overview's numbering."""
    number = {
        cause_key(f"{c['function']}: {c['mistake']}" if c["mistake"] else c["function"]): c["cause"]
        for c in overview
    }
    return [
        {**r, "cause_ids": [number[cause_key(t)] for t in r.get("root_causes") or ()]} for r in rows
    ]


def worst_first(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Rows ordered worst first: verdict, then more failures, then id."""
    return sorted(rows, key=lambda r: (VERDICT_ORDER[r["verdict"]], -r["failed"], r["id"]))


def to_csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] = COLUMNS) -> str:
    """The rows as CSV text (lists joined with ``; ``, None as empty)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row.get(c)) for c in columns])
    return buffer.getvalue()


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, (list, tuple)):
        return "; ".join(str(v) for v in value)
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


def write_gradebook(
    root: Path, rows: Sequence[Mapping[str, Any]], summary: Mapping[str, Any]
) -> list[Path]:
    """Write ``gradebook.csv``, ``gradebook.json``, ``report.md`` and ``root_causes.csv``
    (the class overview, `class_overview`) into ``root`` (each atomically); rows in id
    order in the CSVs and JSON, worst first in the report.

    Returns the paths written."""
    overview = class_overview(rows)
    rows = with_cause_ids(rows, overview)
    ordered = sorted(rows, key=lambda r: r["id"])
    paths = [root / n for n in ("gradebook.csv", "gradebook.json", "report.md", "root_causes.csv")]
    write_atomic(paths[0], to_csv(ordered))
    document = with_schema(
        "gradebook",
        {**summary, "columns": list(COLUMNS), "rows": ordered, "root_causes": overview},
    )
    write_atomic(paths[1], json.dumps(document, indent=2, allow_nan=False) + "\n")
    write_atomic(paths[2], gradebook_markdown(rows, summary, overview))
    write_atomic(paths[3], to_csv(overview, CAUSE_COLUMNS))
    return paths


def counts_line(rows: Sequence[Mapping[str, Any]]) -> str:
    """``12 submissions: 7 pass, 3 fail, 1 incomplete, 1 error``."""
    tally = {v: sum(r["verdict"] == v for r in rows) for v in VERDICT_ORDER}
    parts = [f"{n} {v}" for v, n in tally.items() if n]
    return f"{len(rows)} submission(s): " + ", ".join(parts)


def gradebook_markdown(
    rows: Sequence[Mapping[str, Any]],
    summary: Mapping[str, Any],
    overview: Sequence[Mapping[str, Any]] | None = None,
) -> str:
    """``report.md``: the counts, the class overview (per root cause, how many students
    and who), then a table worst first linking each card."""
    out = ["# Gradebook", "", f"**{counts_line(rows)}**", ""]
    for key in ("source", "datasets", "engine", "tool"):
        if summary.get(key):
            value = summary[key]
            text = ", ".join(f"`{v}`" for v in value) if isinstance(value, list) else f"`{value}`"
            out.append(f"- {key}: {text}")
    overview = class_overview(rows) if overview is None else overview
    if overview:
        out += ["", "## Common mistakes", "", "| cause | root cause | students | who |"]
        out.append("| --- | --- | --- | --- |")
        for c in overview:
            who = ", ".join(c["ids"])
            text = f"`{c['function']}`: {c['mistake']}" if c["mistake"] else f"`{c['function']}`"
            cells = [c["cause"], text, str(c["students"]), who]
            out.append("| " + " | ".join(_md(x) for x in cells) + " |")
        out += ["", "## Students"]
    headers: tuple[str, ...] = ("id", "name", "verdict", "passed", "failed", "skipped")
    headers += ("failing functions", "first failure", "error")
    out += ["", "| " + " | ".join(headers) + " |", "|" + " --- |" * len(headers)]
    for r in worst_first(rows):
        ident = f"[{r['id']}]({r['card']})" if r.get("card") else r["id"]
        cells = [
            ident,
            r.get("name") or "",
            r["verdict"].upper() if r["verdict"] != "pass" else "pass",
            str(r["passed"]),
            str(r["failed"]),
            str(r["skipped"]),
            ", ".join(f"`{f}`" for f in r["failing_functions"]),
            r.get("first_failure") or "",
            r.get("error") or "",
        ]
        out.append("| " + " | ".join(_md(c) for c in cells) + " |")
    out.append("")
    return "\n".join(out)


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")
