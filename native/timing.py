"""Wall-clock timing: repeated measurements and their statistics, one implementation for
every table of the project (``slam-xcheck solve``, ``bench``, the scaling ladder,
``python -m native.linear``).

Figures are medians (robust to a noisy neighbour on a shared machine) with min and max;
nothing here asserts a speed.
"""

from __future__ import annotations

import gc
import statistics
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class TimingStats:
    """Wall-clock samples of one measured thing."""

    samples: tuple[float, ...]
    """Each repeat's time [s], in the order measured."""

    @property
    def median(self) -> float:
        """Median of the samples [s] (the number to quote: robust to a noisy neighbour)."""
        return float(statistics.median(self.samples))

    @property
    def min(self) -> float:
        """Fastest sample [s]."""
        return float(min(self.samples))

    @property
    def max(self) -> float:
        """Slowest sample [s]."""
        return float(max(self.samples))

    @property
    def minimum(self) -> float:
        """`min` under the course's name [s]."""
        return self.min

    @property
    def maximum(self) -> float:
        """`max` under the course's name [s]."""
        return self.max

    @property
    def repeats(self) -> int:
        """Number of samples."""
        return len(self.samples)

    @property
    def mean(self) -> float:
        """Average [s]: the course's "average time"."""
        return float(statistics.fmean(self.samples))

    @classmethod
    def of(cls, samples: Iterable[float]) -> TimingStats:
        """Stats of the given samples (at least one)."""
        values = tuple(float(s) for s in samples)
        if not values:
            raise ValueError("TimingStats needs at least one sample")
        return cls(values)

    def to_json_dict(self) -> dict[str, Any]:
        """``{median, min, max, mean, repeats, samples}``."""
        return {
            "median": self.median,
            "min": self.min,
            "max": self.max,
            "mean": self.mean,
            "repeats": len(self.samples),
            "samples": list(self.samples),
        }


def time_call(fn: Callable[[], Any]) -> tuple[float, Any]:
    """Run ``fn`` once after a garbage collection; ``(seconds, its return value)``."""
    gc.collect()
    t0 = time.perf_counter()
    value = fn()
    return time.perf_counter() - t0, value


def measure(fn: Callable[[], Any], repeats: int, warmup: int = 0) -> tuple[TimingStats, Any]:
    """Time ``fn`` ``repeats`` times after ``warmup`` untimed calls.

    Returns
    -------
    stats : TimingStats
    value
        What the last call returned (its factor, nnz, ...).
    """
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    value = None
    for _ in range(warmup):
        value = fn()
    samples = []
    for _ in range(repeats):
        seconds, value = time_call(fn)
        samples.append(seconds)
    return TimingStats.of(samples), value


def phase_stats(timings: Sequence[Mapping[str, float]]) -> dict[str, TimingStats]:
    """Per-phase stats from the ``timings`` dicts of repeated runs (phases seen in all)."""
    if not timings:
        return {}
    names = [k for k in timings[0] if all(k in t for t in timings)]
    return {k: TimingStats.of(t[k] for t in timings) for k in names}
