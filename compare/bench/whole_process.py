"""Whole-process figures: what a user waits for, from the shell prompt back to it.

Each command runs as ``python -m compare ...`` in a fresh interpreter (imports, reading,
solving, printing: everything), ``repeats`` times interleaved with the other commands of its
file, and the fastest wall time is kept::

    solve FILE --method cholmod           native Gauss-Newton (LM on `LM_FILES`)
    verify FILE ESTIMATE                  native's own estimate of FILE, written once by
                                          ``solve --output`` before the clock runs
    compare COURSE_FILES ...              the course files, when they are found

The ratio column is verify over solve of the same file: the issue-30 target is 1.3x (5x on
victoria_park, whose reference takes hundreds of LM iterations). Figures depend on the
machine and its load; the ratios are measured side by side.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

LM_ITERATIONS = 1000
"""``--max-iterations`` of an LM solve (victoria_park needs ~375 from its start)."""


@dataclass(frozen=True)
class Timed:
    """One command's best wall time."""

    label: str
    """What ran, as a user would type it (paths shortened to their names)."""
    seconds: float
    """Fastest wall time over the repeats [s]."""
    ratio: float | None = None
    """verify over solve of the same file; None for the other commands."""


def _command(argv: Sequence[str]) -> list[str]:
    return [sys.executable, "-m", "compare", *argv]


def wall_seconds(argv: Sequence[str]) -> float:
    """Wall time of ``python -m compare ARGV`` in a fresh interpreter [s]; `RuntimeError`
    with its stderr when it exits with 2 or more (0 and 1 are verdicts)."""
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]),
    }
    t0 = time.perf_counter()
    proc = subprocess.run(
        _command(argv), capture_output=True, text=True, env=env, check=False, timeout=3600
    )
    seconds = time.perf_counter() - t0
    if proc.returncode >= 2:
        raise RuntimeError(f"slam-xcheck {' '.join(argv)}: exit {proc.returncode}: {proc.stderr}")
    return seconds


def _file_args(name: str, path: Path) -> tuple[list[str], bool]:
    """``--format``/``--ignore-tags`` of a pose-graph file, and whether it is solved by LM."""
    from .pose_graph import LM_FILES, file_spec

    fmt, ignore = file_spec(name)
    args = [] if path.suffix == ".g2o" and fmt == "g2o" else ["--format", fmt]
    if ignore:
        args += ["--ignore-tags", *ignore]
    return args, Path(name).name in LM_FILES


def pose_graph_rows(name: str, path: Path, repeats: int, folder: Path) -> list[Timed]:
    """``solve`` and ``verify`` of one file, interleaved ``repeats`` times."""
    file_args, lm = _file_args(name, path)
    solve = ["solve", str(path), "--method", "cholmod", *file_args]
    if lm:
        solve += ["--lm", "--max-iterations", str(LM_ITERATIONS)]
    estimate = folder / f"{Path(name).stem}_estimate.npz"
    wall_seconds([*solve, "--output", str(estimate)])  # the estimate verify judges
    verify = ["verify", str(path), str(estimate), *file_args]
    solves, verifies = [], []
    for _ in range(repeats):
        solves.append(wall_seconds(solve))
        verifies.append(wall_seconds(verify))
    lm_text = f" --lm --max-iterations {LM_ITERATIONS}" if lm else ""
    short = " ".join(["solve", Path(name).name, "--method cholmod", *file_args]) + lm_text
    return [
        Timed(short, min(solves)),
        Timed(
            " ".join(["verify", Path(name).name, estimate.name, *file_args]),
            min(verifies),
            min(verifies) / min(solves),
        ),
    ]


def compare_row(course_files: Sequence[Path], repeats: int) -> Timed:
    """``compare`` on the course files."""
    argv = ["compare", *map(str, course_files)]
    best = min(wall_seconds(argv) for _ in range(repeats))
    return Timed("compare " + " ".join(p.name for p in course_files), best)


def render(rows: Sequence[Timed]) -> list[str]:
    """Markdown table of `Timed` rows."""
    out = ["| command (whole process) | best s | verify / solve |", "|---|---|---|"]
    for row in rows:
        ratio = "" if row.ratio is None else f"{row.ratio:.2f}x"
        out.append(f"| `{row.label}` | {row.seconds:.3f} | {ratio} |")
    return out


def run(names: Sequence[str], repeats: int, course_files: Sequence[Path] = ()) -> list[Timed]:
    """Every file's `pose_graph_rows`, then `compare_row` when course files are given."""
    from .pose_graph import locate

    rows: list[Timed] = []
    with tempfile.TemporaryDirectory(prefix="slam-xcheck-whole-") as tmp:
        for name in names:
            rows += pose_graph_rows(name, locate(name), repeats, Path(tmp))
    if course_files:
        rows.append(compare_row(course_files, repeats))
    return rows
