"""Readers and writers of planar pose-graph files: g2o, TORO, iSAM and GTSAM's ``load2D``
reading (`FORMATS`, one `FormatSpec` per format in `SPECS`).

The format is explicit: the same tag means different noise conventions in different formats
(``EDGE2`` is information in TORO, square-root information in iSAM, covariance for GTSAM's
``load2D``), so it is inferred only where that is unambiguous (`infer_format`: ``.g2o``).
Unknown tags are an error naming them unless listed in ``ignore_tags`` (GTSAM's loaders skip
them silently). Every problem is one `native.schema.pose_graph.PoseGraphError` (a
`native.schema.dataset.DatasetError`, exit code 2 in the CLI) naming ``file:line``.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

from ..schema.pose_graph import FORMATS, Format, Gauge, PoseGraph, PoseGraphError
from . import g2o, gtsam, isam, toro
from .build import Records, build
from .lines import Source


@dataclass(frozen=True)
class FormatSpec:
    """One file format: its tags, parser and writer."""

    name: Format
    """``--format`` value."""
    tags: tuple[str, ...]
    """Tags the format defines."""
    parse: Callable[[Source], Records]
    """Lines to records."""
    write_lines: Callable[[PoseGraph], list[str]]
    """Graph to lines (ValueError for what the format cannot store)."""
    suffixes: tuple[str, ...] = ()
    """File suffixes that identify the format unambiguously."""


SPECS: dict[str, FormatSpec] = {
    "g2o": FormatSpec("g2o", g2o.TAGS, g2o.parse, g2o.write_lines, (".g2o",)),
    "toro": FormatSpec("toro", toro.TAGS, toro.parse, toro.write_lines),
    "isam": FormatSpec("isam", isam.TAGS, isam.parse, isam.write_lines),
    "gtsam": FormatSpec("gtsam", gtsam.TAGS, gtsam.parse, gtsam.write_lines),
}
assert tuple(SPECS) == FORMATS


def infer_format(path: str | Path) -> Format:
    """The format of ``path`` from its suffix, where that is unambiguous; else an error."""
    suffix = Path(path).suffix.lower()
    for spec in SPECS.values():
        if suffix in spec.suffixes:
            return spec.name
    raise PoseGraphError(
        f"{path}: cannot tell the format from the name; pass --format "
        f"{'|'.join(FORMATS)} (EDGE2 is information in toro, square-root information in "
        "isam and covariance in gtsam)"
    )


def read(
    path: str | Path,
    fmt: Format | str | None = None,
    *,
    ignore_tags: Iterable[str] = (),
    gauge: Gauge = "prior",
    text: str | None = None,
) -> PoseGraph:
    """Read a pose-graph file.

    Parameters
    ----------
    path : path
        The file (also used in messages when ``text`` is given).
    fmt : {'g2o', 'toro', 'isam', 'gtsam'}, optional
        Format; default `infer_format`.
    ignore_tags : iterable of str
        Tags to skip (noted in `PoseGraph.notes`); any other unknown tag is an error.
    gauge : {'prior', 'fixed'}
        How pose 0 anchors the map.
    text : str, optional
        The file's content, when already in memory.

    Raises
    ------
    PoseGraphError
        One line naming ``file:line`` and the problem.
    """
    name = fmt if fmt is not None else infer_format(path)
    spec = SPECS.get(name)
    if spec is None:
        raise PoseGraphError(f"unknown format {name!r}; choose one of {', '.join(FORMATS)}")
    source = Source(path, text)
    ignored = source.check_tags(spec.tags, ignore_tags)
    graph = build(source, spec.parse(source), spec.name, gauge)
    if ignored:
        graph = replace(graph, notes=(*graph.notes, f"ignored tags: {', '.join(ignored)}"))
    return graph


def to_text(graph: PoseGraph, fmt: Format | str) -> str:
    """``graph`` as the text of a ``fmt`` file (ValueError for what ``fmt`` cannot store)."""
    spec = SPECS.get(fmt)
    if spec is None:
        raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    return "\n".join(spec.write_lines(graph)) + "\n"


def write(graph: PoseGraph, path: str | Path, fmt: Format | str | None = None) -> Path:
    """Write ``graph`` to ``path`` atomically (a temporary sibling, then a rename)."""
    path = Path(path)
    text = to_text(graph, fmt if fmt is not None else infer_format(path))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


__all__ = [
    "FORMATS",
    "SPECS",
    "FormatSpec",
    "PoseGraphError",
    "infer_format",
    "read",
    "to_text",
    "write",
]
