"""The options of the estimate files: ``--output``, ``--output-format``, ``--ground-truth``.

Only the parser's side (``solve`` and ``verify`` add them); what they do is
`compare.verify.output`. Names come from `compare.cli.choices`, so adding these options
imports nothing heavy (``slam-xcheck solve --help``: tests/test_cli_startup.py).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from . import choices


def add_output_arguments(parser: argparse.ArgumentParser) -> None:
    """``--output``, ``--output-format``, ``--ground-truth`` and ``--delta`` (``solve``)."""
    group = parser.add_argument_group("estimates out, ground truth")
    group.add_argument(
        "--output",
        type=Path,
        metavar="FILE",
        help="write the (first) optimized estimate here, atomically: pose graphs .g2o, .tum, "
        ".txt (id x y theta), .npz; course files .npz (x, traj, landmarks), .npy, .csv",
    )
    group.add_argument(
        "--output-format",
        choices=choices.ESTIMATE_FORMATS,
        help="pose-graph estimate format (default: from the --output suffix)",
    )
    add_ground_truth_arguments(group)


def add_ground_truth_arguments(group: argparse._ActionsContainer) -> None:
    """``--ground-truth [FILE]`` and ``--delta N`` (``solve`` and ``verify``)."""
    group.add_argument(
        "--ground-truth",
        nargs="?",
        const=choices.GROUND_TRUTH_BUILTIN,
        metavar="FILE",
        help="print ATE/RPE as evo computes them (evo_ape -a, evo_rpe --delta N --delta_unit f) "
        "against FILE: a TUM trajectory or a ground-truth graph (its edges chained); without "
        "FILE, a course dataset's own gt_traj",
    )
    group.add_argument(
        "--delta", type=int, default=1, metavar="N", help="RPE pose-index delta (default 1)"
    )
