"""The one writer of the CLI's files: strict JSON with a schema tag, written atomically.

Every JSON document the CLI writes carries ``"schema": "slam-xcheck.<kind>/<version>"``
as its first key (`SCHEMAS`); NaN and infinities become ``null``. Files are written to a
temporary sibling and renamed into place, so a reader never sees half a document and an
interrupted run leaves the previous file intact; a report folder likewise
(`report_folder`), which also refuses a second writer.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import UsageError

SCHEMAS: dict[str, str] = {
    "solve": "slam-xcheck.solve/1",
    "solve_pose_graph": "slam-xcheck.solve-pose-graph/1",
    "compare": "slam-xcheck.compare/1",
    "compare_pose_graph": "slam-xcheck.compare-pose-graph/1",
    "verify": "slam-xcheck.verify/1",
    "certify": "slam-xcheck.certify/1",
    "homework": "slam-xcheck.homework/1",
    "bench": "slam-xcheck.bench/1",
    "gradebook": "slam-xcheck.gradebook/1",
    "compare_batch": "slam-xcheck.compare-batch/1",
    "comparison": "slam-xcheck.comparison/1",
    "scaling": "slam-xcheck.scaling/1",
}
"""Schema name and version of each document kind; bump the version when a field changes
meaning or disappears (adding a field keeps it)."""


def finite(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None (strict JSON)."""
    import numpy as np  # here, not at the top: parsing arguments imports no numpy

    return _finite(value, np)


def _finite(value: Any, np: Any) -> Any:
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v, np) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v, np) for v in value]
    return value


def with_schema(kind: str, document: dict[str, Any]) -> dict[str, Any]:
    """``document`` with ``schema`` first (an existing tag must be the same)."""
    schema = SCHEMAS[kind]
    if document.get("schema", schema) != schema:
        raise ValueError(f"document tagged {document['schema']!r}, expected {schema!r}")
    return {"schema": schema, **{k: v for k, v in document.items() if k != "schema"}}


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary sibling and a rename.

    Raises
    ------
    UsageError
        The folder cannot be created or written, or ``path`` is a folder (one line).
    """
    path = Path(path)
    if path.is_dir():
        raise UsageError(f"cannot write {path}: it is a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as handle:
                handle.write(text)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        raise UsageError(f"cannot write {path}: {exc.strerror or exc}") from None


def write_json(path: Path, kind: str, document: dict[str, Any], *, indent: int = 2) -> None:
    """`with_schema`, `finite`, then `write_text_atomic` as indented strict JSON."""
    text = json.dumps(finite(with_schema(kind, document)), indent=indent, allow_nan=False)
    write_text_atomic(path, text + "\n")


@contextlib.contextmanager
def report_folder(path: Path) -> Iterator[Path]:
    """A report folder written whole or not at all.

    On entry (before any work is done): ``path`` must not be an existing file, and no
    other slam-xcheck may be writing it (an exclusive ``flock`` on ``.NAME.lock`` beside
    it, held until exit; a lock whose holder died is free again). Yields a fresh
    temporary folder beside ``path``: write everything there. On a normal exit the
    temporary folder replaces ``path`` (the previous report is moved aside, the new one
    renamed in, the old one removed); on an exception or Ctrl-C it is removed and the
    previous report stays as it was.

    Raises
    ------
    UsageError
        ``path`` is a file, its parent cannot be created, or another run holds the lock.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"--report {path}: it is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(path.parent / f".{path.name}.lock", "a")  # noqa: SIM115 (held for the block)
    except OSError as exc:
        raise UsageError(f"--report {path}: cannot write there ({exc.strerror or exc})") from None
    with lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UsageError(
                f"--report {path}: another slam-xcheck is writing this folder; wait for it or "
                "choose another"
            ) from None
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.new-", dir=path.parent))
        try:
            yield tmp
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        old = path.parent / f".{path.name}.old-{os.getpid()}"
        if path.exists():
            os.replace(path, old)
        os.replace(tmp, path)
        shutil.rmtree(old, ignore_errors=True)
