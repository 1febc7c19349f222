"""What ``verify`` is doing, on stderr, for every phase that takes more than a second.

A phase (`Progress.phase`) says nothing if it ends within `Progress.after` seconds; past
that it prints its name once (from a timer thread, so a phase with no iterations of its own
is announced too), then the iterations its solver reports (`Progress.iteration`) at most
every `Progress.every` seconds, and its time when it ends::

    verify: reference: native lm/cholmod from the file's start ...
    verify: reference: native lm/cholmod from the file's start: iteration 120, chi2 2.31e+05, 4.0 s
    verify: reference: native lm/cholmod from the file's start: done in 11.9 s

`SILENT` prints nothing (the library default; the CLI passes a `Progress` on stderr).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO


class Progress:
    """Progress lines of one run.

    Parameters
    ----------
    stream : text stream, optional
        Where the lines go (default ``sys.stderr`` at the time of each line).
    after : float
        Seconds a phase runs before it is announced [s] (0: every phase, at once).
    every : float
        Least seconds between two iteration lines of one phase [s].
    """

    def __init__(
        self, stream: TextIO | None = None, *, after: float = 1.0, every: float = 2.0
    ) -> None:
        self.stream, self.after, self.every = stream, after, every
        self._name: str | None = None
        self._start = self._last = 0.0
        self._announced = False
        self._lock = threading.Lock()

    def _say(self, text: str) -> None:
        stream = self.stream if self.stream is not None else sys.stderr
        print(f"verify: {text}", file=stream, flush=True)

    def _announce(self) -> None:
        with self._lock:
            if self._name is not None and not self._announced:
                self._announced = True
                self._last = time.perf_counter()
                self._say(f"{self._name} ...")

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Run one phase called ``name`` (phases do not nest)."""
        with self._lock:
            self._name, self._announced = name, False
            self._start = time.perf_counter()
        timer = None
        if self.after <= 0.0:
            self._announce()
        else:
            timer = threading.Timer(self.after, self._announce)
            timer.daemon = True
            timer.start()
        try:
            yield
        finally:
            if timer is not None:
                timer.cancel()
            with self._lock:
                seconds = time.perf_counter() - self._start
                if self._announced:
                    self._say(f"{name}: done in {seconds:.1f} s")
                self._name = None

    def iteration(self, k: int, chi2: float | None) -> None:
        """Iteration ``k`` of the current phase's solver ended at ``chi2`` (None: not known)."""
        with self._lock:
            now = time.perf_counter()
            if self._name is None or now - self._start < self.after:
                return
            if self._announced and now - self._last < self.every:
                return
            self._announced, self._last = True, now
            cost = "" if chi2 is None else f", chi2 {chi2:.6g}"
            self._say(f"{self._name}: iteration {k}{cost}, {now - self._start:.1f} s")


class _Silent(Progress):
    """No lines at all."""

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        yield

    def iteration(self, k: int, chi2: float | None) -> None:
        return None


SILENT: Progress = _Silent()
"""A `Progress` that prints nothing."""
