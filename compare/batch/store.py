"""Atomic per-item results of a batch, and resuming from them.

Layout of a batch's output folder::

    batch.json           what this folder is: kind (homework | compare) and source
    results/ID.json      one committed item: {"id", "key", "row"}
    cards/ID/            that item's card or report (report.md, card.json, figures)

An item is committed by writing its ``cards/ID/`` into a temporary sibling and renaming
it into place, then ``results/ID.json`` the same way: the result file is the commit mark,
so an interrupted batch leaves complete items or none, and `ResultStore.lookup` trusts an
item only when its key matches and its card folder is there.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .errors import BatchError

MANIFEST = "batch.json"
"""The file naming what a batch output folder holds."""

RESULTS = "results"
CARDS = "cards"

GRADEBOOK_FILES = ("gradebook.csv", "gradebook.json", "summary.csv", "summary.json")
"""Files that make a folder look like a batch output (refused when unrelated)."""


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``path`` through a temporary sibling and a rename: old or new, never half."""
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ResultStore:
    """The committed items of one batch output folder.

    Parameters
    ----------
    root : Path
        The output folder (created if missing).
    kind : {'homework', 'compare'}
        What the batch grades; a folder of the other kind is unrelated.
    source : str
        What the batch reads (the submissions folder, the glob or the sweep spec); a folder
        written for another source is unrelated.
    force : bool
        Take over an unrelated folder, and ignore committed items (re-run all).
    items : str
        Name of the folder of per-item files (``cards`` for homework, ``reports`` for
        dataset comparisons).

    Raises
    ------
    BatchError
        ``root`` holds a gradebook of another batch, or one without a manifest, and
        ``force`` is false.
    """

    def __init__(
        self, root: Path, kind: str, source: str, *, force: bool = False, items: str = CARDS
    ) -> None:
        self.root = Path(root)
        self.items = items
        self.kind = kind
        self.source = source
        self.force = force
        if self.root.exists() and not self.root.is_dir():
            raise BatchError(f"output {self.root} exists and is not a folder")
        manifest = self.root / MANIFEST
        if not force:
            if manifest.is_file():
                try:
                    found = json.loads(manifest.read_text())
                except (OSError, ValueError):
                    found = {}
                if not isinstance(found, dict):
                    found = {}
                if (found.get("kind"), found.get("source")) != (kind, source):
                    raise BatchError(
                        f"output {self.root} holds the {found.get('kind', 'unknown')} batch "
                        f"of {found.get('source', 'an unknown source')}, not of {source}; "
                        "choose another --report folder or pass --force"
                    )
            elif any((self.root / f).exists() for f in GRADEBOOK_FILES):
                raise BatchError(
                    f"output {self.root} holds a gradebook this batch did not write; "
                    "choose another --report folder or pass --force"
                )
        self.root.mkdir(parents=True, exist_ok=True)
        write_atomic(
            manifest, json.dumps({"tool": "slam-xcheck", "kind": kind, "source": source}) + "\n"
        )
        self._clean_temporaries()

    def _clean_temporaries(self) -> None:
        """Remove what an interrupted commit left (temporary card folders and files)."""
        for folder in (self.root / self.items, self.root / RESULTS):
            if folder.is_dir():
                for stale in folder.glob(".*"):
                    if stale.is_dir():
                        shutil.rmtree(stale, ignore_errors=True)
                    else:
                        stale.unlink(missing_ok=True)

    def card_dir(self, item: str) -> Path:
        """``cards/ITEM`` (or ``reports/ITEM``; whether or not it exists)."""
        return self.root / self.items / item

    def lookup(self, item: str, key: str) -> dict[str, Any] | None:
        """The committed row of ``item`` if its key is ``key`` and its card is complete;
        None otherwise (and always with ``force``)."""
        if self.force:
            return None
        path = self.root / RESULTS / f"{item}.json"
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(record, dict) or record.get("key") != key:
            return None
        if not self.card_dir(item).is_dir():
            return None
        row = record.get("row")
        return row if isinstance(row, dict) else None

    def commit(
        self, item: str, key: str, row: Mapping[str, Any], files: Mapping[str, bytes]
    ) -> None:
        """Store ``item``: its card files into ``cards/ITEM/`` (replaced whole), then its
        row and key into ``results/ITEM.json``; each step a rename."""
        cards = self.root / self.items
        cards.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{item}.", dir=cards))
        try:
            for rel, blob in files.items():
                target = (tmp / rel).resolve()
                if tmp.resolve() not in target.parents:
                    raise ValueError(f"card file {rel!r} escapes its folder")
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(blob)
            final = self.card_dir(item)
            if final.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{item}.old.", dir=cards))
                os.replace(final, old / item)
                os.replace(tmp, final)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        record = {"id": item, "key": key, "row": dict(row)}
        write_atomic(self.root / RESULTS / f"{item}.json", json.dumps(record, indent=1) + "\n")
