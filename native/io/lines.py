"""Tokenizing a text pose-graph file: lines grouped by tag, converted to arrays in one go,
every problem a one-line `PoseGraphError` naming ``file:line``.

Blank lines and lines starting with ``#`` are skipped. Numbers are converted per tag with one
numpy call (the per-line Python work is the split), so a bad token costs nothing until it
is found; then its line is looked up for the message.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..pose_graph import PoseGraphError

MAX_ID = 2**31 - 1
"""Largest vertex id accepted. Files number vertices densely from 0 (the largest public
file, w10000, stops at 9,999); an id beyond this is a corrupt line, not a big graph."""


@dataclass(frozen=True)
class TagLines:
    """All lines of one tag: their 1-based numbers and tokens after the tag."""

    tag: str
    """The line's first token."""
    lines: np.ndarray
    """Line numbers, shape (k,), int64."""
    tokens: list[list[str]]
    """Tokens after the tag, one list per line."""


class Source:
    """A file's lines grouped by tag, and the error helper that names ``file:line``."""

    def __init__(self, path: str | Path, text: str | None = None) -> None:
        self.path = Path(path)
        if text is None:
            try:
                text = self.path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise PoseGraphError(f"{self.path}: cannot read: {exc}") from exc
        groups: dict[str, tuple[list[int], list[list[str]]]] = {}
        for number, line in enumerate(text.splitlines(), start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            numbers, tokens = groups.setdefault(parts[0], ([], []))
            numbers.append(number)
            tokens.append(parts[1:])
        self.groups = {
            tag: TagLines(tag, np.asarray(numbers, dtype=np.int64), tokens)
            for tag, (numbers, tokens) in groups.items()
        }

    def error(self, line: int, message: str) -> PoseGraphError:
        """``PoseGraphError('<path>:<line>: <message>')``."""
        return PoseGraphError(f"{self.path}:{line}: {message}")

    def file_error(self, message: str) -> PoseGraphError:
        """``PoseGraphError('<path>: <message>')``."""
        return PoseGraphError(f"{self.path}: {message}")

    def check_tags(self, known: Iterable[str], ignore: Iterable[str]) -> list[str]:
        """Raise naming the unknown tags (with their first line) unless ignored; returns the
        ignored tags that were present, for a note."""
        known, ignore = set(known), set(ignore)
        unknown = [t for t in self.groups if t not in known and t not in ignore]
        if unknown:
            listed = ", ".join(f"{t} (line {self.groups[t].lines[0]})" for t in unknown)
            raise self.file_error(
                f"unknown tag(s) {listed}; pass --ignore-tags {' '.join(unknown)} to skip them"
            )
        return sorted(t for t in ignore if t in self.groups)

    def table(
        self, tag: str, n_ids: int, n_values: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The lines of ``tag`` as ``(ids (k, n_ids) int64, values (k, n_values), lines (k,))``.

        Checks the token count, that ids are non-negative integers up to `MAX_ID`, and that
        values are finite numbers; raises naming the first bad line.
        """
        group = self.groups.get(tag)
        if group is None:
            return (
                np.zeros((0, n_ids), dtype=np.int64),
                np.zeros((0, n_values)),
                np.zeros(0, dtype=np.int64),
            )
        width = n_ids + n_values
        for number, tokens in zip(group.lines, group.tokens, strict=True):
            if len(tokens) != width:
                raise self.error(
                    int(number), f"{tag} has {len(tokens)} values after the tag, expected {width}"
                )
        cells = np.array(group.tokens, dtype=str).reshape(len(group.tokens), width)
        ids_text = cells[:, :n_ids]
        digits = np.char.isdigit(ids_text)
        if not digits.all():
            row, col = np.argwhere(~digits)[0]
            raise self.error(
                int(group.lines[row]),
                f"{tag} id {str(ids_text[row, col])!r} is not a non-negative integer",
            )
        too_long = np.char.str_len(ids_text) > len(str(MAX_ID))
        ids = np.where(too_long, "0", ids_text).astype(np.int64)
        ids[too_long] = MAX_ID + 1
        if (ids > MAX_ID).any():
            row = int(np.argwhere(ids > MAX_ID)[0, 0])
            raise self.error(int(group.lines[row]), f"{tag} id beyond {MAX_ID}: not a sane id")
        try:
            values = cells[:, n_ids:].astype(float)
        except ValueError:
            for row in range(len(cells)):
                for text in cells[row, n_ids:]:
                    try:
                        float(text)
                    except ValueError:
                        raise self.error(
                            int(group.lines[row]), f"{tag} value {str(text)!r} is not a number"
                        ) from None
            raise
        bad = ~np.isfinite(values)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise self.error(
                int(group.lines[row]), f"{tag} value {cells[row, n_ids + col]!s} is not finite"
            )
        return ids, values, group.lines.copy()

    def tables(
        self, tags: Iterable[str], n_ids: int, n_values: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`table` of several synonymous tags, concatenated in line order."""
        parts = [self.table(tag, n_ids, n_values) for tag in tags]
        ids = np.concatenate([p[0] for p in parts])
        values = np.concatenate([p[1] for p in parts])
        lines = np.concatenate([p[2] for p in parts])
        order = np.argsort(lines, kind="stable")
        return ids[order], values[order], lines[order]
