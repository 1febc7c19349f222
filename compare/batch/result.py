"""`BatchResult`: what a batch run did, whatever it graded."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .engine import EngineStats


@dataclass(frozen=True)
class BatchResult:
    """Rows, what was skipped and run, the files written, the engine's figures."""

    rows: tuple[dict[str, Any], ...]
    """One row per item, in item order (gradebook or summary rows)."""
    skipped: int
    """Items unchanged since a committed result (not re-run)."""
    ran: int
    """Items run this time."""
    files: tuple[Path, ...]
    """Gradebook or summary files written."""
    engine: EngineStats | None
    """Figures of the engine run; None when everything was skipped."""
    good: str = "pass"
    """The row verdict that counts as passing (``pass``, ``agree``)."""

    @property
    def passed(self) -> bool:
        """Every row has the passing verdict."""
        return all(r["verdict"] == self.good for r in self.rows)

    def reuse_line(self, verb: str) -> str:
        """``(3 checked, 4 unchanged and skipped; --force re-runs them)``."""
        return f"({self.ran} {verb}, {self.skipped} unchanged and skipped; --force re-runs them)"
