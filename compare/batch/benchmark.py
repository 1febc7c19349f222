"""Batch benchmark: ``--jobs 2`` against ``--jobs 1``, side by side in one run.

::

    python -m compare.batch.benchmark [--submissions 8] [--datasets 20] [--trivial 200]

1. ``homework --batch`` on N copies of one submission (each copy made distinct by a comment,
   so no result is reused), with 1 worker and with 2, fresh output folders, in the order
   1, 2, 2, 1 (a drifting machine load then biases neither);
2. ``compare --batch`` on a sweep of M small simulated datasets, likewise;
3. the engine's own cost: cluster start-up, and per-task overhead from T trivial tasks.

Prints the wall times and the ratios; nothing is asserted (figures depend on the machine
and its load, printed with them).
"""

from __future__ import annotations

import argparse
import operator
import os
import resource
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from native.schema.dataset import load

from .engine import EngineConfig, run_tasks
from .grading import grade_class
from .sweep import CompareOptions, compare_batch

REPO = Path(__file__).resolve().parents[2]
DEFAULT_SUBMISSION = REPO / "tests" / "homework" / "correct"
"""The test suite's correct course implementation, copied N times."""

ORDER = (1, 2, 2, 1)
"""Worker counts of the runs, in order (ABBA)."""

SWEEP_SPEC = """\
seeds = [{seeds}]
[base]
model = "linear"
n_poses = 40
n_landmarks = 10
area = [5.0, 5.0]
step_length = 0.3
sensor_radius = 3.0
"""


def _submissions(source: Path, n: int, root: Path) -> Path:
    folder = root / "submissions"
    for k in range(n):
        target = folder / f"student{k:03d}"
        shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
        with (target / "utils.py").open("a") as f:
            f.write(f"\n# copy {k}\n")
    return folder


def cpu_seconds() -> float:
    """CPU time of this process and its finished children (cluster workers and the
    students' processes they ran, once the cluster is closed) [s]."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _side_by_side(label: str, out: Path, run: Callable[[int, Path], tuple[Any, str]]) -> float:
    """``run(jobs, folder)`` with 1 and 2 workers in the order `ORDER` (fresh folders):
    prints each run's wall, the engine's start-up and task time, the cores it kept busy,
    and the mean speed-up, which it returns. ``run`` returns the batch result (its
    ``engine`` stats and ``summary()``) and a remark for the line."""
    walls: dict[int, float] = {1: 0.0, 2: 0.0}
    for k, jobs in enumerate(ORDER):
        start, cpu = time.perf_counter(), cpu_seconds()
        result, remark = run(jobs, out.with_name(f"{out.name}{k}"))
        wall = time.perf_counter() - start
        cpu = cpu_seconds() - cpu
        walls[jobs] += wall / 2
        stats = result.engine
        assert stats is not None
        tasks = f"tasks {stats.run_seconds:.1f} s" + (f"; {remark}" if remark else "")
        print(
            f"{label}, --jobs {jobs}: wall {wall:.1f} s (cluster start "
            f"{stats.startup_seconds:.1f} s, {tasks}); CPU {cpu:.1f} s = "
            f"{cpu / wall:.2f} cores busy; {result.summary()}"
        )
    speed_up = walls[1] / walls[2]
    print(f"{label.split(',')[0]} speed-up, mean wall --jobs 1 / --jobs 2: {speed_up:.2f}x")
    return speed_up


def main(argv: list[str] | None = None) -> None:
    """Run the three measurements and print them."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--submissions", type=int, default=8)
    parser.add_argument("--datasets", type=int, default=20)
    parser.add_argument("--trivial", type=int, default=200)
    parser.add_argument("--submission", type=Path, default=DEFAULT_SUBMISSION)
    parser.add_argument(
        "--checks", nargs="+", default=["linear", "solvers", "nonlinear", "end_to_end"]
    )
    args = parser.parse_args(argv)
    from compare.homework import HomeworkConfig

    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()}")
    print("'cores busy' = CPU time of the batch / wall: what the machine's load left it")
    datasets = [load(p) for p in sorted((REPO / "data").glob("*.npz"))]
    config = HomeworkConfig(methods=("default",), groups=tuple(args.checks))
    with tempfile.TemporaryDirectory(prefix="slam-xcheck-bench-") as tmp:
        root = Path(tmp)
        subs = _submissions(args.submission, args.submissions, root)
        files = [Path(d.path) for d in datasets if d.path is not None]

        def homework(jobs: int, out: Path) -> tuple[Any, str]:
            result = grade_class(
                subs, files, datasets, config, out, engine=EngineConfig(jobs=jobs), quiet=True
            )
            per_item = sum(r["seconds"] or 0 for r in result.rows) / len(result.rows)
            return result, f"card time per submission {per_item:.1f} s"

        _side_by_side(
            f"homework --batch, {args.submissions} submissions", root / "grades", homework
        )

        spec = root / "sweep.toml"
        spec.write_text(SWEEP_SPEC.format(seeds=", ".join(map(str, range(args.datasets)))))
        options = CompareOptions(methods=("default", "qr"), marginal_variables=None)

        def sweep(jobs: int, out: Path) -> tuple[Any, str]:
            engine = EngineConfig(jobs=jobs)
            return compare_batch(str(spec), options, out, engine=engine, quiet=True), ""

        _side_by_side(f"compare --batch, {args.datasets} datasets", root / "sweep", sweep)

    items = {f"t{k}": (abs, -k) for k in range(args.trivial)}
    for jobs in (1, 2):
        stats = run_tasks(operator.call, items, EngineConfig(jobs=jobs))
        print(
            f"engine, {args.trivial} trivial tasks, --jobs {jobs}: cluster start "
            f"{stats.startup_seconds:.2f} s, {1e3 * stats.run_seconds / args.trivial:.1f} ms "
            "per task"
        )
    print(f"load average at end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
