"""The sandbox the homework worker runs in: bubblewrap (``bwrap``) namespaces, limits, scratch.

What the student's code sees (the threat model is in the README, "Grading untrusted
submissions")::

    /usr, /bin, /lib*, ld.so config, /etc/alternatives   read-only (the system libraries)
    <python prefix>                                       read-only (the standard library)
    <python prefix>/lib/pythonX.Y/site-packages/<entry>   read-only: numpy, scipy, matplotlib,
                                                          sparseqr and what they require, on
                                                          an otherwise empty site-packages;
                                                          nothing of the virtualenv
    /sandbox/worker/{worker,protocol,shims,standins}.py   read-only: the worker, no package
    /sandbox/student                                      read-only: the student's folder
    /sandbox/inbox                                        read-only: the grader's requests
    /sandbox/scratch                                      the one writable place (and /tmp,
                                                          a private tmpfs)
    /proc, /dev                                           the sandbox's own

with no network (an empty network namespace), its own PID, IPC and UTS namespaces, an empty
environment but for `sandbox_env`, and ``--die-with-parent``: when the grader dies, bwrap
dies, the PID namespace's init dies, and the kernel kills every process in it, including
``setsid`` daemons. As root, bwrap runs without a user namespace and the worker drops to
its own id (`Scratch.uid`) before any student code runs (``RLIMIT_NPROC`` does not apply to root);
otherwise bwrap's user namespace maps the caller's own uid.

Memory: each process has ``RLIMIT_AS = memory_limit``, the number of processes is bounded by
``RLIMIT_NPROC = max_processes``, and the grader polls the resident memory of the whole
process tree (`tree_rss`) and kills the sandbox when the sum exceeds the limit; so the
submission as a whole stays within about the limit (between two polls a process can grow by
what it allocates in `POLL_SECONDS`, never past its own ``RLIMIT_AS``).
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import importlib.metadata
import os
import shutil
import stat
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from .child import worker

SANDBOX_UID_BASE = 200_000
"""First of the user/group ids the worker runs as when the grader is root: each run gets
its own (`Scratch.uid`), so ``RLIMIT_NPROC``, which the kernel counts per user, bounds each
submission separately: a fork bomb in one cannot starve the runs beside it (a batch's
workers, parallel tests). The ids have no passwd entry and own nothing outside the run's
``work`` folder."""

SANDBOX_UID_SPAN = 100_000
"""How many ids `SANDBOX_UID_BASE` starts (runs are told apart by their scratch folder)."""

MAX_PROCESSES = 64
"""``RLIMIT_NPROC`` of the submission: the worker, and what the student's code starts."""

POLL_SECONDS = 0.2
"""How often the grader sums the submission's resident memory while a call runs."""

COURSE_DISTRIBUTIONS: tuple[str, ...] = ("numpy", "scipy", "matplotlib", "sparseqr")
"""What the course's code may import (with everything these require); nothing else of the
grader's environment is visible."""

HIDDEN: frozenset[str] = frozenset({"native", "compare", "slam_gtsam", "gtsam", "gtsam_unstable"})
"""Top-level names that must never be importable in the sandbox (`site_entries` refuses them
even when a course distribution listed one)."""

CHILD_DIR = Path(worker.__file__).resolve().parent
"""The folder of the child side (`compare.homework.sandbox.child`): the worker and its siblings."""

WORKER_FILES: tuple[str, ...] = ("worker.py", *(f"{name}.py" for name in worker.SIBLINGS))
"""The worker and the siblings it loads by path (every module of `CHILD_DIR`); bound one by
one, never a package."""

ROOT = Path("/sandbox")
STUDENT = ROOT / "student"
SCRATCH = ROOT / "scratch"
INBOX = ROOT / "inbox"
WORKER = ROOT / "worker"

SCRATCH_PREFIX = "slam-xcheck-homework-"
"""Prefix of each run's scratch folder in the temporary directory."""

LOCK_NAME = "owner.lock"
"""Lock file of a scratch folder, held (``flock``) by the grader while it runs."""

STALE_UNLOCKED_SECONDS = 600.0
"""A scratch folder without a lock file older than this is a dead run's (or an older
version's) and is removed."""

BWRAP_ENV = "SLAM_XCHECK_BWRAP"
"""Environment variable naming the bwrap binary (default: ``bwrap`` on ``PATH``)."""


class SandboxError(RuntimeError):
    """The sandbox cannot be created here (one line)."""


def bwrap_path() -> str | None:
    """The bwrap binary, or None when it is not installed."""
    name = os.environ.get(BWRAP_ENV, "bwrap")
    return shutil.which(name)


@functools.cache
def probe() -> str:
    """``bubblewrap X.Y.Z`` when a sandbox can be created here; raises `SandboxError` with
    the reason otherwise (no bwrap, no namespaces)."""
    bwrap = bwrap_path()
    if bwrap is None:
        raise SandboxError(
            f"bubblewrap (bwrap) is not installed (apt-get install bubblewrap, or set {BWRAP_ENV})"
        )
    args = [bwrap, *_namespace_args(), "--ro-bind", "/", "/", "--proc", "/proc", "true"]
    try:
        run = subprocess.run(args, capture_output=True, timeout=30, check=False)
        version = subprocess.run([bwrap, "--version"], capture_output=True, timeout=30, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SandboxError(f"bwrap cannot run ({exc})") from None
    if run.returncode != 0:
        why = " ".join(run.stderr.decode(errors="replace").split())[:300]
        raise SandboxError(f"bwrap cannot create namespaces here ({why or run.returncode})")
    return version.stdout.decode(errors="replace").strip() or "bubblewrap"


def _privileged() -> bool:
    return os.geteuid() == 0


def _namespace_args() -> list[str]:
    common = ["--unshare-ipc", "--unshare-pid", "--unshare-net", "--unshare-uts"]
    common += ["--unshare-cgroup-try", "--die-with-parent", "--new-session"]
    if _privileged():
        # No user namespace: the worker drops to the run's own id itself (so that RLIMIT_NPROC
        # counts its processes); it needs these two capabilities for that, nothing else.
        return [*common, "--cap-add", "CAP_SETUID", "--cap-add", "CAP_SETGID"]
    return ["--unshare-user", *common]


# ------------------------------------------------------------------------------------------
# What the sandbox can import
# ------------------------------------------------------------------------------------------


def _requirement_names(dist: importlib.metadata.Distribution) -> list[str]:
    from packaging.requirements import InvalidRequirement, Requirement

    names = []
    for text in dist.requires or ():
        try:
            req = Requirement(text)
        except InvalidRequirement:
            continue
        if req.marker is None or req.marker.evaluate({"extra": ""}):
            names.append(req.name)
    return names


@functools.cache
def site_entries(distributions: tuple[str, ...] = COURSE_DISTRIBUTIONS) -> tuple[Path, ...]:
    """Files and folders of the grader's site-packages that the course's dependencies need:
    the distributions, their requirements (recursively), their ``.dist-info`` and ``.libs``.

    Never a name of `HIDDEN`, a ``.pth`` file or an editable-install finder.
    """
    seen: set[str] = set()
    entries: dict[Path, None] = {}
    todo = list(distributions)
    while todo:
        name = todo.pop()
        key = name.lower().replace("_", "-")
        if key in seen:
            continue
        seen.add(key)
        try:
            dist = importlib.metadata.distribution(name)
        except importlib.metadata.PackageNotFoundError:
            continue
        todo.extend(_requirement_names(dist))
        base = Path(str(dist.locate_file("")))
        for file in dist.files or ():
            parts = Path(str(file)).parts
            if not parts or parts[0] in ("..", "__pycache__") or parts[0].endswith(".pth"):
                continue
            top = parts[0].removesuffix(".py")
            if top.split(".")[0] in HIDDEN or top.startswith("__editable__"):
                continue
            entries[base / parts[0]] = None
    return tuple(p for p in entries if p.exists())


# ------------------------------------------------------------------------------------------
# The command line
# ------------------------------------------------------------------------------------------


def sandbox_env() -> dict[str, str]:
    """The worker's whole environment (bwrap's ``--clearenv`` removes the rest)."""
    env = {
        "PATH": "/usr/local/bin:/usr/bin:/bin",
        "HOME": str(SCRATCH),
        "TMPDIR": "/tmp",
        "LANG": "C.UTF-8",
        "MPLBACKEND": "Agg",
        "MPLCONFIGDIR": str(SCRATCH / ".matplotlib"),
        "PYTHONBREAKPOINT": "0",
        "PYTHONDONTWRITEBYTECODE": "1",
    }
    for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        if name in os.environ:  # the grader's BLAS thread choice, so timings compare
            env[name] = os.environ[name]
    return env


def _system_binds() -> list[str]:
    args = ["--ro-bind", "/usr", "/usr"]
    for name in ("bin", "sbin", "lib", "lib32", "lib64", "libx32"):
        path = Path("/") / name
        if path.is_symlink():
            args += ["--symlink", os.readlink(path), str(path)]
        elif path.is_dir():
            args += ["--ro-bind", str(path), str(path)]
    args += ["--perms", "0755", "--dir", "/etc"]  # bwrap makes missing parents 0700
    for name in ("ld.so.cache", "ld.so.conf", "ld.so.conf.d", "alternatives", "localtime", "fonts"):
        args += ["--ro-bind-try", f"/etc/{name}", f"/etc/{name}"]
    return args


def site_packages() -> list[Path]:
    """The base interpreter's own site-packages folder(s) (``python -I`` puts them on
    ``sys.path``); in the sandbox they are empty but for `site_entries`."""
    base = {"base": sys.base_prefix, "platbase": sys.base_prefix}
    paths = sysconfig.get_paths(vars=base)
    return list(dict.fromkeys(Path(paths[k]) for k in ("purelib", "platlib")))


def _python_binds() -> list[str]:
    """The interpreter's prefix, read-only, at its own path (its parents made traversable),
    with its site-packages replaced by the course's dependencies only."""
    prefix = Path(sys.base_prefix).resolve()
    args = []
    if prefix != Path("/usr") and Path("/usr") not in prefix.parents:
        for parent in reversed(prefix.parents[:-1]):
            args += ["--perms", "0755", "--dir", str(parent)]
        args += ["--ro-bind", str(prefix), str(prefix)]
    site = site_packages()
    for folder in site:
        args += ["--tmpfs", str(folder)]
    for entry in site_entries():
        args += ["--ro-bind", str(entry), str(site[0] / entry.name)]
    return args


def interpreter() -> str:
    """The base interpreter (a virtualenv's ``python`` is a symlink to it)."""
    return str(Path(sys.executable).resolve())


@dataclass(frozen=True)
class Scratch:
    """A run's private folder: ``inbox`` (the grader writes, the sandbox reads) and ``work``
    (the sandbox's only writable place), plus the grader's lock."""

    root: Path
    """The folder, ``$TMPDIR/slam-xcheck-homework-XXXX``."""

    @property
    def uid(self) -> int:
        """The run's own user and group id when the grader is root (from the folder's inode,
        which no other live scratch folder shares)."""
        return SANDBOX_UID_BASE + self.root.stat().st_ino % SANDBOX_UID_SPAN

    @property
    def inbox(self) -> Path:
        return self.root / "inbox"

    @property
    def work(self) -> Path:
        return self.root / "work"


def sandbox_command(
    worker_dir: Path,
    student: Path,
    scratch: Scratch,
    worker_args: Iterable[str],
) -> list[str]:
    """The ``bwrap ... python -I /sandbox/worker/worker.py ...`` command line."""
    bwrap = bwrap_path()
    if bwrap is None:
        raise SandboxError("bubblewrap (bwrap) is not installed")
    args = [bwrap, *_namespace_args(), "--clearenv"]
    for name, value in sandbox_env().items():
        args += ["--setenv", name, value]
    args += _system_binds() + _python_binds()
    args += ["--proc", "/proc", "--dev", "/dev", "--perms", "1777", "--tmpfs", "/tmp"]
    args += ["--perms", "0755", "--dir", str(ROOT), "--perms", "0755", "--dir", str(WORKER)]
    args += ["--ro-bind", str(student), str(STUDENT)]
    args += ["--ro-bind", str(scratch.inbox), str(INBOX)]
    args += ["--bind", str(scratch.work), str(SCRATCH)]
    for name in WORKER_FILES:
        args += ["--ro-bind", str(worker_dir / name), str(WORKER / name)]
    args += ["--chdir", str(SCRATCH), "--", interpreter(), "-I", str(WORKER / "worker.py")]
    return [*args, *worker_args]


# ------------------------------------------------------------------------------------------
# Scratch folders and their owners
# ------------------------------------------------------------------------------------------


def make_scratch(sandboxed: bool) -> tuple[Scratch, int]:
    """A new scratch folder and the descriptor holding its lock (close it to release).

    Stale folders of dead runs are removed first (`remove_stale`). When sandboxed as root,
    ``work`` belongs to the run's own id (`Scratch.uid`) and ``inbox`` stays the grader's.
    """
    remove_stale()
    root = Path(tempfile.mkdtemp(prefix=SCRATCH_PREFIX))
    lock = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    fcntl.flock(lock, fcntl.LOCK_EX)
    scratch = Scratch(root)
    scratch.inbox.mkdir(mode=0o755)
    scratch.work.mkdir(mode=0o700)
    root.chmod(0o711 if sandboxed else 0o700)
    if sandboxed and _privileged():
        os.chown(scratch.work, scratch.uid, scratch.uid)
    return scratch, lock


def remove_stale(tmp: Path | None = None) -> list[Path]:
    """Remove the scratch folders of runs that are no longer alive: their lock can be taken
    (the kernel released it when the run died), or they have none and are older than
    `STALE_UNLOCKED_SECONDS`. Returns what was removed."""
    tmp = Path(tempfile.gettempdir()) if tmp is None else tmp
    removed = []
    for folder in tmp.glob(f"{SCRATCH_PREFIX}*"):
        try:
            info = folder.lstat()
        except OSError:
            continue
        if not folder.is_dir() or folder.is_symlink() or info.st_uid != os.geteuid():
            continue
        if _is_dead(folder, info.st_mtime):
            shutil.rmtree(folder, ignore_errors=True)
            removed.append(folder)
    return removed


def _is_dead(folder: Path, mtime: float) -> bool:
    try:
        fd = os.open(folder / LOCK_NAME, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return time.time() - mtime > STALE_UNLOCKED_SECONDS
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    finally:
        os.close(fd)
    return True


# ------------------------------------------------------------------------------------------
# Reading what the sandbox left, safely
# ------------------------------------------------------------------------------------------


@contextlib.contextmanager
def open_plain_file(path: Path) -> Iterator[int]:
    """A read descriptor of a regular file the sandbox wrote, never following a symlink the
    student may have planted (the grader could be root) and never blocking on a FIFO."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path.name} is not a regular file")
        yield fd
    finally:
        os.close(fd)


def read_tail(path: Path, n: int) -> bytes:
    """The last ``n`` bytes of a file in the scratch folder (b"" when unreadable)."""
    try:
        with open_plain_file(path) as fd:
            size = os.fstat(fd).st_size
            return os.pread(fd, n, max(0, size - n))
    except OSError:
        return b""


# ------------------------------------------------------------------------------------------
# Memory of the whole submission
# ------------------------------------------------------------------------------------------

PAGE = os.sysconf("SC_PAGE_SIZE")


def process_tree(root: int) -> list[int]:
    """``root`` and every process descending from it (orphans of a PID namespace are
    re-parented to its init, so they stay in the tree)."""
    children: dict[int, list[int]] = {}
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as fh:
                line = fh.read()
        except OSError:
            continue
        fields = line[line.rfind(b")") + 2 :].split()
        children.setdefault(int(fields[1]), []).append(int(entry.name))
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo.extend(children.get(pid, ()))
    return tree


def tree_rss(root: int) -> int:
    """Resident memory of ``root``'s process tree [bytes] (shared pages counted in each)."""
    total = 0
    for pid in process_tree(root):
        try:
            with open(f"/proc/{pid}/statm", "rb") as fh:
                total += int(fh.read().split()[1]) * PAGE
        except (OSError, IndexError, ValueError):
            continue
    return total
