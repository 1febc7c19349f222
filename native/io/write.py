"""Formatting helpers of the writers: every float written with ``repr`` (shortest text that
reads back to the same double), so that a written file reads back to the same arrays; and
the atomic file write every writer of `native.io` uses."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np


def fmt_row(tag: str, ids: Iterable[int | np.integer], *values: Iterable[float]) -> str:
    """``tag id... v...`` with ids as integers and values by ``repr``."""
    parts = [tag, *(str(int(i)) for i in ids)]
    for group in values:
        parts += [repr(float(v)) for v in np.asarray(group, dtype=float).ravel()]
    return " ".join(parts)


def upper(matrix: np.ndarray, order: tuple[tuple[int, int], ...]) -> np.ndarray:
    """Entries ``order`` of ``matrix``, the inverse of `native.io.build.symmetric`."""
    return np.array([matrix[r, s] for r, s in order])


def require_diagonal(matrix: np.ndarray, what: str) -> np.ndarray:
    """The diagonal of ``matrix``; ValueError naming ``what`` if it is not diagonal."""
    off = matrix - np.diag(np.diag(matrix))
    if np.any(off != 0.0):
        raise ValueError(f"{what} stores only a diagonal; this matrix has off-diagonal entries")
    return np.diag(matrix).copy()


def vertex_lines(tag: str, ids: np.ndarray, values: np.ndarray | None) -> list[str]:
    """One ``tag id v...`` line per vertex; none when ``values`` is None."""
    if values is None:
        return []
    return [fmt_row(tag, [i], v) for i, v in zip(ids, values, strict=True)]


def atomic_write(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary sibling and a rename, so that a reader
    sees the old file or the new one, never half of it; returns ``path``.

    Raises
    ------
    OSError
        The folder is missing or not writable, or ``path`` is a folder; no file is left.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data.encode("utf-8") if isinstance(data, str) else data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
