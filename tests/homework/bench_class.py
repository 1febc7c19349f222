"""A class of the test solutions graded on the course files: each card's time split into
the student's code and ours, the class overview, and ``--jobs 2`` against ``--jobs 1``.

::

    PYTHONPATH=. python tests/homework/bench_class.py [--speedup 8]

The class: the correct course implementation (``correct/``), every broken variant
(``variants.VARIANTS``), the equivalent ones, the dense course-template style, and two
with a wrong callee (the range row of the Jacobian scaled by r; the same with a
``create_linear_system`` that also forgets to wrap the bearing). The course files from
``SLAM_XCHECK_COURSE_DATA`` are the datasets, every course method, every check.

1. The whole class with ``--jobs 2``: per solution, the wall seconds of its card and its
   split (theirs / ours, and ours per phase), then the largest and median of ours, and the
   class overview (``root_causes.csv``).
2. The first ``--speedup`` solutions (but `SLOW`) with ``--jobs 1`` and ``--jobs 2``, side
   by side in the order 1, 2, 2, 1 (fresh folders: nothing reused), and the mean speed-up.

Prints the figures; asserts nothing (they depend on the machine and its load, printed
with them). Not collected by pytest (its name does not start with ``test_``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from homework.variants import (  # noqa: E402
    DENSE_STYLE,
    EQUIVALENT,
    EQUIVALENTS,
    VARIANTS,
    Variant,
    make_variant,
)

from compare.batch.engine import EngineConfig  # noqa: E402
from compare.batch.grading import grade_class  # noqa: E402
from compare.homework import HomeworkConfig  # noqa: E402
from native.schema.dataset import load  # noqa: E402

RANGE_ROW = ("nonlinear.py", "[-dx / s, -dy / s, dx / s, dy / s],", "[-dx, -dy, dx, dy],")
NOT_WRAPPED = ("nonlinear.py", "        residual[0] = warp2pi(residual[0])\n", "")
WRONG_CALLEES = {
    "range_row_scaled_by_r": Variant((RANGE_ROW,), ()),
    "range_row_and_not_wrapped": Variant((RANGE_ROW, NOT_WRAPPED), ()),
}
"""Solutions whose create_linear_system calls a wrong Jacobian (and one that is wrong too)."""

SLOW = "dense_return"
"""Left out of the 1-vs-2 runs: its dense ``A`` runs into the memory limit for ~100 s, one
task longer than all the others together, which bounds any split of a small subset."""


def make_class(root: Path) -> Path:
    """The class folder: one sub-folder per test solution."""
    folder = root / "class"
    make_variant(Variant((), ()), folder / "s00_correct")
    named = {**VARIANTS, **EQUIVALENTS, **WRONG_CALLEES}
    named.update(equivalent=EQUIVALENT, dense_style=DENSE_STYLE)
    for k, (name, variant) in enumerate(sorted(named.items()), 1):
        make_variant(variant, folder / f"s{k:02d}_{name}")
    return folder


def grade(folder: Path, out: Path, jobs: int, datasets, files) -> tuple[float, list[dict]]:
    """One batch; its wall time and rows."""
    start = time.perf_counter()
    result = grade_class(
        folder, files, datasets, HomeworkConfig(), out, engine=EngineConfig(jobs=jobs), quiet=True
    )
    return time.perf_counter() - start, list(result.rows)


def split_table(out: Path, rows: list[dict]) -> None:
    """Per solution: seconds, theirs, ours, ours per phase; then the largest and median."""
    print(
        f"{'solution':34} {'verdict':8} {'card s':>7} {'theirs':>7} {'ours':>6} {'ours CPU':>8}"
        "  ours per phase (wall)"
    )
    ours, cpu = [], []
    for row in rows:
        card_file = out / "cards" / row["id"] / "card.json"
        if not card_file.is_file():
            print(f"{row['id']:34} {row['verdict']:8} (no card: {row.get('error')})")
            continue
        timing = json.loads(card_file.read_text())["timing"]
        ours.append(timing["ours"])
        cpu.append(timing["ours_cpu"])
        phases = " ".join(f"{p['phase']} {p['ours']:.1f}" for p in timing["phases"])
        print(
            f"{row['id']:34} {row['verdict']:8} {row['seconds']:7.1f} {timing['theirs']:7.1f} "
            f"{timing['ours']:6.1f} {timing['ours_cpu']:8.1f}  {phases}"
        )
    print(
        f"ours per solution (wall): largest {max(ours):.1f} s, median "
        f"{statistics.median(ours):.1f} s; (CPU of the grading process): largest "
        f"{max(cpu):.1f} s, median {statistics.median(cpu):.1f} s; over {len(ours)} cards"
    )


def overview(out: Path) -> None:
    """The class overview as the batch wrote it."""
    print("class overview (root_causes.csv):")
    with (out / "root_causes.csv").open(newline="") as f:
        for r in csv.DictReader(f):
            what = f"{r['function']}: {r['mistake']}"
            print(f"  {r['cause']:4} {r['students']:>2} student(s)  {what}")
            print(f"       who: {r['ids']}")


def main(argv: list[str] | None = None) -> None:
    """Grade the class, print the split and the overview, then the speed-up."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--speedup", type=int, default=8, help="solutions in the 1-vs-2 runs")
    parser.add_argument("--skip-speedup", action="store_true")
    parser.add_argument("--skip-class", action="store_true", help="only the 1-vs-2 runs")
    args = parser.parse_args(argv)
    course = Path(os.environ.get("SLAM_XCHECK_COURSE_DATA", "data/course"))
    files = sorted(course.glob("*.npz"))
    datasets = [load(p) for p in files]
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()}")
    print(f"datasets: {', '.join(d.name for d in datasets)}")
    with tempfile.TemporaryDirectory(prefix="slam-xcheck-class-") as tmp:
        root = Path(tmp)
        folder = make_class(root)
        if not args.skip_class:
            wall, rows = grade(folder, root / "grades", 2, datasets, files)
            print(f"class of {len(rows)} on --jobs 2: wall {wall:.1f} s")
            split_table(root / "grades", rows)
            overview(root / "grades")
        if args.skip_speedup:
            return
        subset = root / "subset"
        subset.mkdir()
        even = [p for p in sorted(folder.iterdir()) if not p.name.endswith(SLOW)]
        for path in even[: args.speedup]:
            path.rename(subset / path.name)
        walls = {1: 0.0, 2: 0.0}
        for k, jobs in enumerate((1, 2, 2, 1)):
            wall, _ = grade(subset, root / f"speed{k}", jobs, datasets, files)
            walls[jobs] += wall / 2
            print(f"{args.speedup} solutions, --jobs {jobs}: wall {wall:.1f} s")
        print(f"speed-up, mean wall --jobs 1 / --jobs 2: {walls[1] / walls[2]:.2f}x")
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
