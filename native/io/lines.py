"""Tokenizing a text pose-graph file: lines grouped by tag, converted to arrays in one go,
every problem a one-line `PoseGraphError` naming ``file:line``.

Blank lines and lines starting with ``#`` are skipped. Numbers are converted per tag by one
``numpy.fromstring`` of all its tokens (C speed; numpy's string-array ``astype`` is ~10x
slower); only when that stops short is the bad token looked up, for its line.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property
from itertools import chain
from pathlib import Path

import numpy as np

from ..schema.pose_graph import PoseGraphError
from .fast import group_lines, parse_numbers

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
    body: np.ndarray | None = None
    """The bytes after the tag of these lines, each ending in a newline (uint8), when the
    file took the fast path (`native.io.fast.group_lines`); else None."""
    split: list[list[str]] | None = None
    """Tokens after the tag, one list per line, when the file took the per-line path."""

    @cached_property
    def tokens(self) -> list[list[str]]:
        """Tokens after the tag, one list per line."""
        if self.split is not None:
            return self.split
        assert self.body is not None
        return [line.split() for line in self.body.tobytes().decode("ascii").split("\n")[:-1]]


class Source:
    """A file's lines grouped by tag, and the error helper that names ``file:line``."""

    def __init__(self, path: str | Path, text: str | None = None) -> None:
        self.path = Path(path)
        data: bytes | None = None  # ASCII, for the fast path
        if text is None:
            try:
                data = self.path.read_bytes()
            except OSError as exc:
                raise PoseGraphError(f"{self.path}: cannot read: {exc}") from exc
            if not data.isascii():
                text, data = self._decoded(data), None
        elif text.isascii():
            data = text.encode("ascii")
        if data is not None and b"\r" in data:  # line ends as text mode reads them
            data = data.replace(b"\r\n", b"\n").replace(b"\r", b"\n")
        fast = group_lines(data) if data is not None else None
        if fast is not None:
            self.groups = {
                tag: TagLines(tag, numbers, body=body) for tag, (numbers, body) in fast.items()
            }
            return
        if text is None:
            assert data is not None
            text = data.decode("ascii")
        groups: dict[str, tuple[list[int], list[list[str]]]] = {}
        for number, line in enumerate(text.splitlines(), start=1):
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            numbers, tokens = groups.setdefault(parts[0], ([], []))
            numbers.append(number)
            tokens.append(parts[1:])
        self.groups = {
            tag: TagLines(tag, np.asarray(numbers, dtype=np.int64), split=tokens)
            for tag, (numbers, tokens) in groups.items()
        }

    def _decoded(self, data: bytes) -> str:
        """``data`` as UTF-8 text; raises ``cannot read`` with the decoder's message (as
        ``Path.read_text`` would)."""
        try:
            return data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PoseGraphError(f"{self.path}: cannot read: {exc}") from exc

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
        table = parse_numbers(group.body, width, n_ids) if group.body is not None else None
        if table is None:
            table = self._checked_table(group, n_ids, width)
        too_big = table[:, :n_ids] > MAX_ID
        if too_big.any():
            row = int(np.argwhere(too_big)[0, 0])
            raise self.error(int(group.lines[row]), f"{tag} id beyond {MAX_ID}: not a sane id")
        ids = table[:, :n_ids].astype(np.int64)
        values = table[:, n_ids:].copy()  # contiguous, as the solvers have always had them
        if not np.isfinite(values).all():
            row, col = np.argwhere(~np.isfinite(values))[0]
            raise self.error(
                int(group.lines[row]),
                f"{tag} value {group.tokens[row][n_ids + col]} is not finite",
            )
        return ids, values, group.lines.copy()

    def _checked_table(self, group: TagLines, n_ids: int, width: int) -> np.ndarray:
        """Values (k, width) of ``group`` by the per-line path: raises naming the first line
        with a wrong token count, an id that is not a non-negative integer or a value that
        is not a number."""
        tag = group.tag
        for number, tokens in zip(group.lines, group.tokens, strict=True):
            if len(tokens) != width:
                raise self.error(
                    int(number), f"{tag} has {len(tokens)} values after the tag, expected {width}"
                )
        k = len(group.tokens)
        for col in range(n_ids):
            column = [t[col] for t in group.tokens]
            if not "".join(column).isdigit():
                row = next(r for r, text in enumerate(column) if not text.isdigit())
                raise self.error(
                    int(group.lines[row]),
                    f"{tag} id {column[row]!r} is not a non-negative integer",
                )
        try:
            with warnings.catch_warnings():  # older numpy warns and stops at a bad token
                warnings.simplefilter("ignore")
                flat = np.fromstring(" ".join(chain.from_iterable(group.tokens)), sep=" ")
        except ValueError:  # numpy 2 raises
            flat = np.zeros(0)
        if flat.size != k * width:
            self._raise_non_numeric(group, n_ids)
        return flat.reshape(k, width)

    def _raise_non_numeric(self, group: TagLines, n_ids: int) -> None:
        """Raise naming the first value of ``group`` that is not a number."""
        for row, tokens in enumerate(group.tokens):
            for text in tokens[n_ids:]:
                try:
                    if "_" in text:  # float reads 1_0 as 10, numpy does not
                        raise ValueError(text)
                    float(text)
                except ValueError:
                    raise self.error(
                        int(group.lines[row]), f"{group.tag} value {text!r} is not a number"
                    ) from None
        raise AssertionError("numpy refused a line that float() accepts")

    def tables(
        self, tags: Iterable[str], n_ids: int, n_values: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`table` of several synonymous tags, concatenated in line order."""
        parts = [self.table(tag, n_ids, n_values) for tag in tags]
        present = [p for p in parts if p[2].size]
        if len(present) == 1:  # one tag of the file: already in line order
            return present[0]
        ids = np.concatenate([p[0] for p in parts])
        values = np.concatenate([p[1] for p in parts])
        lines = np.concatenate([p[2] for p in parts])
        order = np.argsort(lines, kind="stable")
        return ids[order], values[order], lines[order]
