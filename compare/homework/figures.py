"""Figures of the homework report: the student's estimate against GTSAM's, and the spy of
the student's factor. Written only when a report folder is given (`Figures(None)` draws
nothing)."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from native.figures.plots import estimate_figure, factor_spy_figure
from native.schema.dataset import Dataset, Result

DPI = 100
"""Resolution of the report's PNGs: drawn once, without a tight bounding box (which draws
every figure twice): a class's worth of figures is the checker's largest cost after the
student's code."""


class Figures:
    """Writes PNGs into ``directory`` and returns their names relative to the report."""

    def __init__(self, directory: Path | None, subdir: str = "figures") -> None:
        self.directory = None if directory is None else Path(directory)
        self.subdir = subdir

    def _path(self, key: str) -> tuple[Path, str]:
        assert self.directory is not None
        name = re.sub(r"[^A-Za-z0-9_.-]+", "_", key) + ".png"
        return self.directory / self.subdir / name, f"{self.subdir}/{name}"

    def estimate(self, dataset: Dataset, results: Sequence[Result], key: str) -> tuple[str, ...]:
        """The estimates over the ground truth; () when no report is written."""
        if self.directory is None:
            return ()
        path, rel = self._path(key)
        _save(estimate_figure(dataset, results), path)
        return (rel,)

    def spy(self, factor: Any, key: str, title: str) -> str:
        """The sparsity of a factor (call only when a report is written)."""
        path, rel = self._path(key)
        _save(factor_spy_figure(factor, title), path)
        return rel

    @property
    def enabled(self) -> bool:
        """True when figures are written."""
        return self.directory is not None


def _save(fig: Any, path: Path) -> None:
    """``fig`` as a PNG at ``path`` (its folder made), laid out once."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.1, top=0.9)
    fig.savefig(path, dpi=DPI)
