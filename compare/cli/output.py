"""The one writer of the CLI's files: strict JSON with a schema tag, written atomically.

Every JSON document the CLI writes carries ``"schema": "slam-xcheck.<kind>/<version>"``
as its first key (`SCHEMAS`); NaN and infinities become ``null``. Files are written to a
temporary sibling and renamed into place, so a reader never sees half a document and an
interrupted run leaves the previous file intact.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UsageError

SCHEMAS: dict[str, str] = {
    "solve": "slam-xcheck.solve/1",
    "solve_pose_graph": "slam-xcheck.solve-pose-graph/1",
    "compare": "slam-xcheck.compare/1",
    "compare_pose_graph": "slam-xcheck.compare-pose-graph/1",
    "homework": "slam-xcheck.homework/1",
    "bench": "slam-xcheck.bench/1",
    "scaling": "slam-xcheck.scaling/1",
}
"""Schema name and version of each document kind; bump the version when a field changes
meaning or disappears (adding a field keeps it)."""


def finite(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by None (strict JSON)."""
    if isinstance(value, float | np.floating):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite(v) for v in value]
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
