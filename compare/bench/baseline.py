"""``slam-xcheck bench --baseline FILE``: a bench run against an earlier bench JSON document.

Rows are matched by dataset name and ``(backend, method)``: every solve row (``native[]``,
``gtsam[]`` — for bearing-range data the native rows are Gauss-Newton to convergence) and
every end-to-end row (``end_to_end[]``, load → build → solve) that has a median in both
documents. The ratio is ``current median / baseline median``: below 1 the change made it
faster. Medians from different machines or machine states are not comparable; the
document's ``machine`` block says what each was measured on.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .report import SCHEMA

ROW_KINDS: tuple[str, ...] = ("native", "gtsam", "end_to_end")
"""The row lists of a dataset entry that carry a ``time`` with a ``median``."""


class BaselineError(ValueError):
    """An unreadable or foreign baseline document; the message names the file."""


@dataclass(frozen=True)
class BaselineRatio:
    """One row present in both documents."""

    dataset: str
    """Dataset name."""
    kind: str
    """``native``, ``gtsam`` (solve rows) or ``end_to_end``."""
    backend: str
    """``native`` or ``gtsam``."""
    method: str
    """Method or GTSAM configuration label."""
    current: float
    """Median of this run [s]."""
    baseline: float
    """Median of the baseline [s]."""

    @property
    def ratio(self) -> float:
        """``current / baseline`` (< 1: faster than the baseline)."""
        return self.current / self.baseline if self.baseline > 0 else float("inf")


def load_baseline(path: Path) -> dict[str, Any]:
    """Read a bench JSON document, checking its schema tag.

    Raises
    ------
    BaselineError
        Missing or unreadable file, invalid JSON, or not a ``slam-xcheck bench`` document.
    """
    try:
        document = json.loads(Path(path).read_text())
    except OSError as exc:
        raise BaselineError(f"{path}: cannot read the baseline ({exc.strerror})") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise BaselineError(f"{path}: the baseline is not JSON ({exc})") from None
    schema = document.get("schema") if isinstance(document, dict) else None
    if schema != SCHEMA:
        raise BaselineError(
            f"{path}: not a bench document (schema {schema!r}, expected {SCHEMA!r})"
        )
    return document


def baseline_ratios(current: Mapping[str, Any], baseline: Mapping[str, Any]) -> list[BaselineRatio]:
    """Ratios of every row of ``current`` that ``baseline`` has too, in ``current``'s order."""
    before = {key: median for key, median in _medians(baseline)}
    return [
        BaselineRatio(*key, current=median, baseline=before[key])
        for key, median in _medians(current)
        if key in before
    ]


def baseline_text(ratios: list[BaselineRatio], path: Path) -> str:
    """The ratio table, one row per matched row (a line saying so when none matched)."""
    if not ratios:
        return f"baseline {path}: no row in common (dataset names and methods differ)\n"
    width = max(len(r.method) for r in ratios)
    lines = [
        f"against the baseline {path} (ratio = median now / median then; < 1 is faster)",
        f"{'dataset':<16}{'row':<12}{'method':<{width + 2}}{'now':>11}{'then':>11}{'ratio':>8}",
    ]
    for r in ratios:
        row = f"{r.backend}" if r.kind != "end_to_end" else f"e2e {r.backend}"
        lines.append(
            f"{r.dataset:<16}{row:<12}{r.method:<{width + 2}}{r.current * 1e3:>9.2f}ms"
            f"{r.baseline * 1e3:>9.2f}ms{r.ratio:>8.2f}"
        )
    return "\n".join(lines) + "\n"


def _medians(document: Mapping[str, Any]) -> Iterator[tuple[tuple[str, str, str, str], float]]:
    for dataset in document.get("datasets") or ():
        for kind in ROW_KINDS:
            for row in dataset.get(kind) or ():
                time = row.get("time") or {}
                median = time.get("median")
                if isinstance(median, int | float) and not isinstance(median, bool):
                    key = (
                        str(dataset.get("name")),
                        kind,
                        str(row.get("backend")),
                        str(row.get("method")),
                    )
                    yield key, float(median)
