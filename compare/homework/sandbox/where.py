"""Where a stopped call was: the student's line when the grader ran out of patience or memory.

A call that exceeds the time limit, or whose processes together exceed the memory limit, is
killed by the runner (`compare.homework.sandbox.runner`). Just before, `stopped_at` asks the
child for its Python stack: the worker registered `faulthandler` on ``SIGUSR1``, which
writes the stack into its scratch folder even while the child is inside a long C call
(a dense ``pinv``, an allocation). The innermost frame in the student's folder is the line
the card names, and `source_line` reads that line from the student's file.
"""

from __future__ import annotations

import ast
import contextlib
import os
import re
import signal
import subprocess
import time
from pathlib import Path

from . import bubblewrap as sandbox

STACK_FILE = "stack.log"
"""The child's stack dump (`compare.homework.sandbox.child.worker.STACK_FILE`)."""

STACK_WAIT = 1.0
"""Seconds the child may take to dump its stack before it is killed."""

STACK_FRAME = re.compile(r'File "([^"]+)", line (\d+) in (\S+)')
"""One frame of a `faulthandler` dump."""

WHERE = re.compile(r"([^:\s]+\.py):(\d+)")
"""``file.py:line`` at the start of a `runner.CallOutcome.where`."""


def worker_pid(proc: subprocess.Popen[bytes], sandboxed: bool) -> int | None:
    """The host pid of the Python worker (in the sandbox a descendant of bwrap); None
    when it is gone."""
    if proc.poll() is not None:
        return None
    if not sandboxed:
        return proc.pid
    for pid in sandbox.process_tree(proc.pid):
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        argv = command.split(b"\0")
        if os.path.basename(argv[0]) != b"bwrap" and any(a.endswith(b"worker.py") for a in argv):
            return pid
    return None


def stopped_at(pid: int, work: Path, folder: Path) -> str | None:
    """``file.py:line in function`` of the innermost frame in the student's ``folder`` (or
    its sandbox mount point) in the stack the worker ``pid`` dumps into ``work``/
    `STACK_FILE` on ``SIGUSR1``; None when it cannot be told."""
    student_dirs = (str(sandbox.STUDENT), str(folder))
    stack = work / STACK_FILE
    before = stack.stat().st_size if stack.exists() else 0
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.kill(pid, signal.SIGUSR1)
    deadline = time.monotonic() + STACK_WAIT
    while time.monotonic() < deadline:
        time.sleep(0.02)
        if stack.exists() and stack.stat().st_size > before:
            time.sleep(0.05)  # the rest of the dump
            break
    text = sandbox.read_tail(stack, 16 * 1024).decode(errors="replace")
    block = text.rsplit("most recent call first", 1)[-1]
    prefixes = [d.rstrip(os.sep) + os.sep for d in student_dirs]
    for match in STACK_FRAME.finditer(block):
        path, line, name = match.groups()
        for prefix in prefixes:
            if path.startswith(prefix):
                return f"{path[len(prefix) :]}:{line} in {name}"
    return None


def source_line(folder: Path, where: str | None) -> str | None:
    """The stripped source line ``where`` (``solvers.py:64 in f``) names in ``folder``;
    None when it names no line of a file there."""
    match = WHERE.match(where or "")
    if match is None:
        return None
    path = (folder / match.group(1)).resolve()
    if not path.is_relative_to(folder) or not path.is_file():
        return None
    lines = path.read_text(errors="replace").splitlines()
    number = int(match.group(2))
    return lines[number - 1].strip() if 1 <= number <= len(lines) else None


def loop_header(folder: Path, where: str | None) -> str | None:
    """``where`` moved to the header of the innermost ``for``/``while`` loop around its line
    (a sample of a spinning loop lands on any of its lines; its header is the same in every
    run, so a gradebook stays reproducible); ``where`` itself outside any loop."""
    match = WHERE.match(where or "")
    if match is None:
        return where
    path = (folder / match.group(1)).resolve()
    try:
        tree = ast.parse(path.read_text(errors="replace"))
    except (OSError, SyntaxError, ValueError):
        return where
    line = int(match.group(2))
    loops = [
        node
        for node in ast.walk(tree)
        if isinstance(node, (ast.For, ast.While, ast.AsyncFor))
        and node.lineno <= line <= (node.end_lineno or node.lineno)
    ]
    if not loops:
        return where
    header = max(loops, key=lambda node: node.lineno).lineno
    return f"{match.group(1)}:{header}{where[match.end() :]}"  # type: ignore[index]
