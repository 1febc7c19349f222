"""The batch progress bar (`tqdm`): done/total, failures so far, ETA.

Quiet with ``quiet=True`` or when standard output is not a terminal (a log file, CI);
the bar itself goes to stderr, so the printed summary stays clean.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping, Sequence
from types import TracebackType
from typing import Any

from .engine import EngineConfig, EngineStats, TaskOutcome, run_tasks


class Progress:
    """A context manager counting finished items and failures.

    Parameters
    ----------
    total : int
        Items to run (skipped ones excluded).
    label : str
        Shown before the bar (``grading``, ``comparing``).
    quiet : bool
        No bar at all.
    """

    def __init__(self, total: int, label: str, *, quiet: bool = False) -> None:
        from tqdm import tqdm

        self.failures = 0
        self.enabled = not quiet and sys.stdout.isatty()
        self._bar: Any = tqdm(
            total=total,
            desc=label,
            unit="item",
            disable=not self.enabled,
            file=sys.stderr,
            dynamic_ncols=True,
        )

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._bar.close()

    def advance(self, *, failed: bool, name: str = "") -> None:
        """One more item done; ``failed`` counts it among the failures."""
        self.failures += int(failed)
        self._bar.set_postfix_str(f"failures {self.failures}" + (f", last {name}" if name else ""))
        self._bar.update(1)


def run_with_progress(
    function: Callable[..., Any],
    items: Mapping[str, Sequence[Any]],
    engine: EngineConfig,
    *,
    shared: Sequence[Any],
    label: str,
    noun: str,
    quiet: bool,
    say: Callable[[str], None],
    handle: Callable[[TaskOutcome], bool],
) -> EngineStats:
    """`run_tasks` with the bar: ``handle`` stores each outcome and says whether it is a
    failure; ``say`` gets ``checking 7 submission(s) on a local cluster (2 workers)``."""

    def started(workers: int) -> None:
        say(f"{label} {len(items)} {noun} on {engine.describe()} ({workers} workers)")

    with Progress(len(items), label, quiet=quiet) as bar:

        def done(outcome: TaskOutcome) -> None:
            bar.advance(failed=handle(outcome), name=outcome.name)

        return run_tasks(function, items, engine, shared=shared, on_done=done, on_start=started)
