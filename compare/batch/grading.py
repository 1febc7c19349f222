"""Grade a class: every sub-folder of a submissions folder through `check_homework`.

Each submission is read here (its bytes are its key and are shipped to the worker, so
workers need no shared file system), checked on a Dask worker exactly as
``slam-xcheck homework DIR`` checks one folder (the same child process, timeout, memory
limit and card), and committed with its card under ``cards/ID/`` as it completes.
"""

from __future__ import annotations

import contextlib
import csv
import json
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from native.schema.dataset import Dataset

from .engine import EngineConfig, TaskOutcome
from .errors import BatchError
from .gradebook import card_row, counts_line, missing_row, write_gradebook
from .keys import content_key, read_tree, tool_fingerprint
from .progress import run_with_progress
from .result import BatchResult
from .store import ResultStore

COURSE_FILES = ("linear.py", "solvers.py", "nonlinear.py", "utils.py")
"""The course-API files a submission holds (any subset is checked)."""


class ClassResult(BatchResult):
    """What `grade_class` did (rows from `compare.batch.gradebook.card_row`)."""

    def summary(self) -> str:
        """One line: the verdict counts and how many were skipped."""
        return f"{counts_line(self.rows)} {self.reuse_line('checked')}"


def find_submissions(folder: Path, *, exclude: Path | None = None) -> dict[str, Path]:
    """Sub-folders of ``folder`` by id (their names), hidden ones and ``exclude`` left out.

    Raises
    ------
    BatchError
        ``folder`` is not a folder, holds course files itself, or has no sub-folder.
    """
    if not folder.is_dir():
        raise BatchError(f"--batch {folder}: not a folder")
    if any((folder / f).is_file() for f in COURSE_FILES):
        raise BatchError(
            f"--batch {folder}: holds course files itself; --batch expects one sub-folder "
            f"per student (check one folder with: slam-xcheck homework {folder})"
        )
    skip = exclude.resolve() if exclude is not None else None
    found = {
        p.name: p
        for p in sorted(folder.iterdir())
        if p.is_dir() and not p.name.startswith((".", "_")) and p.resolve() != skip
    }
    if not found:
        raise BatchError(f"--batch {folder}: no sub-folders (one per student expected)")
    return found


def read_roster(path: Path) -> dict[str, str]:
    """``id -> name`` from a CSV roster with a header holding ``id`` (and ``name``).

    Raises
    ------
    BatchError
        Unreadable file, no ``id`` column, an empty or duplicate id.
    """
    try:
        with path.open(newline="", encoding="utf-8-sig") as f:
            reader = csv.DictReader(f)
            fields = [c.strip().lower() for c in reader.fieldnames or []]
            if "id" not in fields:
                raise BatchError(f"--roster {path}: no 'id' column in the header")
            rows = [
                {k.strip().lower(): (v or "").strip() for k, v in r.items() if k} for r in reader
            ]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise BatchError(f"--roster {path}: cannot read it ({exc})") from None
    roster: dict[str, str] = {}
    first_line: dict[str, int] = {}
    for k, row in enumerate(rows, 2):
        ident = row.get("id", "")
        if not ident:
            raise BatchError(f"--roster {path}: line {k} has an empty id")
        if ident in roster:
            raise BatchError(
                f"--roster {path}: duplicate id {ident!r} (lines {first_line[ident]} and {k})"
            )
        roster[ident] = row.get("name", "")
        first_line[ident] = k
    return roster


def grade_submission(
    datasets: Sequence[Dataset],
    config: Any,
    references: Sequence[Any],
    student: str,
    files: Mapping[str, bytes],
) -> dict[str, Any]:
    """Check one submission (runs on a worker): its card JSON and card files.

    ``references``: each dataset's `compare.homework.reference.Reference`, computed once
    for the batch (`warm_references`) and adopted here, so that no student pays for it.
    Returns ``{"card": card JSON or None, "error": str or None, "files": {name: bytes}}``;
    the files are ``report.md``, ``card.json`` and the figures.
    """
    from compare.homework import HomeworkError, check_homework
    from compare.homework.reference import Reference

    Reference.adopt(references)
    # Their own datasets: Dask may ship the shared tuple's items one by one, and a
    # reference is found by its dataset object (`Reference.of`).
    datasets = [ref.dataset for ref in references] if references else datasets

    with tempfile.TemporaryDirectory(prefix="slam-xcheck-batch-") as tmp:
        folder = Path(tmp) / student
        for rel, blob in files.items():
            (folder / rel).parent.mkdir(parents=True, exist_ok=True)
            (folder / rel).write_bytes(blob)
        folder.mkdir(exist_ok=True)
        report = Path(tmp) / "card"
        try:
            card = check_homework(folder, datasets, replace(config, report_dir=report))
        except HomeworkError as exc:
            message = str(exc).replace(str(folder), student)
            return {
                "card": None,
                "error": message,
                "files": {"report.md": _error_md(student, message)},
            }
        card = replace(card, folder=student)
        document = card.to_json_dict()
        out = {"report.md": card.to_markdown().encode(), "card.json": _json_bytes(document)}
        if report.is_dir():
            for path in sorted(report.rglob("*")):
                if path.is_file():
                    out[path.relative_to(report).as_posix()] = path.read_bytes()
        return {"card": document, "error": None, "files": out}


def _rescore(
    card_file: Path, score: Callable[[Mapping[str, Any]], tuple[float, float]]
) -> dict[str, Any]:
    """Score columns of a committed card under the current weights."""
    try:
        points, maximum = score(json.loads(card_file.read_text()))
    except (OSError, ValueError):
        return {"score": None, "max_score": None}
    return {"score": points, "max_score": maximum}


def _json_bytes(document: Any) -> bytes:
    return (json.dumps(document, indent=2) + "\n").encode()


def _error_md(student: str, message: str) -> bytes:
    return f"# Homework check: `{student}`\n\n**not checked**: {message}\n".encode()


def grade_class(
    submissions: Path,
    data_files: Sequence[Path],
    datasets: Sequence[Dataset],
    config: Any,
    out: Path,
    *,
    engine: EngineConfig | None = None,
    roster: Mapping[str, str] | None = None,
    force: bool = False,
    quiet: bool = False,
    score: Callable[[Mapping[str, Any]], tuple[float, float]] | None = None,
    say: Callable[[str], None] | None = None,
) -> ClassResult:
    """Check every submission of ``submissions`` and write the gradebook into ``out``.

    Parameters
    ----------
    submissions : Path
        One sub-folder per student; the folder name is the id.
    data_files : sequence of Path
        The files ``datasets`` were loaded from (their bytes are part of every key).
    datasets : sequence of Dataset
        As for `check_homework`.
    config : HomeworkConfig
        As for `check_homework` (``report_dir`` is set per submission).
    out : Path
        Output folder: ``gradebook.csv``, ``gradebook.json``, ``report.md``, ``cards/ID/``.
    engine : EngineConfig, optional
        Local cluster (default) or ``--scheduler``.
    roster : mapping of str to str, optional
        Id -> name; roster ids without a folder get a ``missing`` row.
    force : bool
        Re-run everything (and take over an unrelated output folder).
    quiet : bool
        No progress bar.
    score : callable, optional
        Card JSON -> (points, maximum) for the score columns.
    say : callable, optional
        Receives one-line messages (what is skipped, where the engine runs).

    Raises
    ------
    BatchError
        Bad input: see `find_submissions`, `ResultStore`, `run_tasks`.
    """
    engine = EngineConfig() if engine is None else engine
    say = say or (lambda message: None)
    roster = dict(roster or {})
    found = find_submissions(submissions, exclude=out)
    store = ResultStore(out, "homework", str(submissions.resolve()), force=force)
    data = [p.read_bytes() for p in data_files]
    plan = _plan(found, roster, store, data, asdict(_portable(config)), score)
    if plan.skipped:
        say(f"{plan.skipped} submission(s) unchanged since their committed result: skipped")
    rows, todo = plan.rows, plan.todo

    def handle(outcome: TaskOutcome) -> bool:
        student = outcome.name
        rows[student] = _graded_row(outcome, roster.get(student, ""), plan, store, score)
        return rows[student]["verdict"] != "pass"

    stats = None
    if todo:
        with _large_graph_expected():
            stats = run_with_progress(
                grade_submission,
                todo,
                engine,
                shared=(tuple(datasets), _portable(config), warm_references(datasets)),
                label="checking",
                noun="submission(s)",
                quiet=quiet,
                say=say,
                handle=handle,
            )
    ordered = tuple(rows[s] for s in sorted(rows))
    paths = write_gradebook(out, ordered, _summary(submissions, datasets, engine, plan))
    return ClassResult(ordered, plan.skipped, len(todo), tuple(paths), stats)


@contextlib.contextmanager
def _large_graph_expected() -> Iterator[None]:
    """Dask's "Sending large graph" warning silenced: the shared arguments carry the warmed
    references (~25 MB for the course files) on purpose, once per batch."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Sending large graph", category=UserWarning)
        yield


def warm_references(datasets: Sequence[Dataset]) -> tuple[Any, ...]:
    """Every dataset's GTSAM reference (`compare.homework.reference.Reference.warm`),
    computed here once per batch and shipped with the shared arguments."""
    from compare.homework.reference import Reference

    return tuple(Reference.of(d).warm() for d in datasets)


def _summary(
    submissions: Path, datasets: Sequence[Dataset], engine: EngineConfig, plan: _Plan
) -> dict[str, Any]:
    """The gradebook's summary fields."""
    return {
        "kind": "homework",
        "source": str(submissions),
        "datasets": [d.name for d in datasets],
        "engine": engine.describe(),
        "tool": tool_fingerprint(),
        "skipped_unchanged": plan.skipped,
        "checked": len(plan.todo),
    }


def _portable(config: Any) -> Any:
    """``config`` as shipped to the workers (no progress callback, no report folder)."""
    return replace(config, progress=None, report_dir=None)


@dataclass
class _Plan:
    """What `grade_class` finds before running: rows known already, work to do."""

    rows: dict[str, dict[str, Any]]
    """Rows of unreadable, unchanged and missing submissions, by id (graded ones join)."""
    todo: dict[str, tuple[str, dict[str, bytes]]]
    """Submissions to check: id -> (id, files)."""
    keys: dict[str, str]
    """Content key of every readable submission."""
    missing: dict[str, list[str]]
    """Course files each readable submission lacks."""
    skipped: int
    """Submissions unchanged since their committed result."""


def _plan(
    found: Mapping[str, Path],
    roster: Mapping[str, str],
    store: ResultStore,
    data: Sequence[bytes],
    options: Mapping[str, Any],
    score: Callable[[Mapping[str, Any]], tuple[float, float]] | None,
) -> _Plan:
    """Read every submission, reuse committed results of unchanged ones."""
    plan = _Plan({}, {}, {}, {}, 0)
    for student, folder in found.items():
        name = roster.get(student, "")
        try:
            files = read_tree(folder)
        except BatchError as exc:
            plan.rows[student] = {**card_row(student, name, None, error=str(exc)), "card": None}
            continue
        plan.missing[student] = [f for f in COURSE_FILES if f not in files]
        plan.keys[student] = content_key(files, data, options)
        committed = store.lookup(student, plan.keys[student])
        if committed is not None:
            plan.skipped += 1
            plan.rows[student] = {**committed, "name": name}
            if score is not None:
                plan.rows[student] |= _rescore(store.card_dir(student) / "card.json", score)
        else:
            plan.todo[student] = (student, files)
    for student in roster:
        if student not in found:
            plan.rows[student] = missing_row(student, roster[student])
    return plan


def _graded_row(
    outcome: TaskOutcome,
    name: str,
    plan: _Plan,
    store: ResultStore,
    score: Callable[[Mapping[str, Any]], tuple[float, float]] | None,
) -> dict[str, Any]:
    """The row of one checked submission, committed with its card when it has one."""
    student, value = outcome.name, outcome.value
    if outcome.error is not None or not isinstance(value, dict):
        return {**card_row(student, name, None, error=outcome.error), "card": None}
    card = value["card"]
    row = card_row(
        student,
        name,
        card,
        missing_files=plan.missing[student],
        error=value["error"],
        score=None if card is None or score is None else score(card),
    )
    store.commit(student, plan.keys[student], row, value["files"])
    return row
