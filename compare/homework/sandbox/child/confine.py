"""The worker's command line and confinement: drop root, bound the process count, die with
the parent.

Imports only the standard library: the worker runs it before any student code.
"""

from __future__ import annotations

import os
import resource
from pathlib import Path
from typing import Any


def confine(uid: int | None, nproc: int | None) -> None:
    """Drop root to ``uid`` (the sandbox gives exactly the capabilities for it), bound the
    process count, and die with the parent (a change of user clears that, so it comes
    after)."""
    if uid is not None and os.getuid() == 0:
        os.setgroups([])
        os.setgid(uid)
        os.setuid(uid)
        if os.getuid() == 0 or os.geteuid() == 0:  # pragma: no cover - setuid never "fails"
            raise SystemExit("worker: could not drop root")
    if nproc is not None:
        resource.setrlimit(resource.RLIMIT_NPROC, (nproc, nproc))
    _die_with_parent()


def _die_with_parent() -> None:
    import ctypes
    import signal

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass


def arguments(argv: list[str]) -> Any:
    import argparse

    parser = argparse.ArgumentParser(prog="worker.py")
    parser.add_argument("student_dir", type=Path)
    parser.add_argument("work_dir", type=Path)
    parser.add_argument("memory_limit", type=int, nargs="?", default=0)
    parser.add_argument("--inbox", type=Path, help="folder of the grader's input files")
    parser.add_argument("--uid", type=int, help="drop to this user and group (when root)")
    parser.add_argument("--nproc", type=int, help="RLIMIT_NPROC")
    return parser.parse_args(argv)
