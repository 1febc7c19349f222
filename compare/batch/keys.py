"""Content keys of batch items: a hash of everything that decides a result.

A result is reused exactly when its key is unchanged: the submission's (or dataset's)
bytes, the data files, the tool (its version and the digest of its own source, so that an
edited checker re-grades) and the options of the run::

    key = sha256(tool fingerprint, options as canonical JSON, item files, data files)
"""

from __future__ import annotations

import functools
import hashlib
import json
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

from .errors import BatchError

MAX_SUBMISSION_BYTES = 32 * 2**20
"""Largest submission folder shipped to a worker [bytes]; larger ones are a row error."""

_IGNORED_PARTS = ("__pycache__", ".git", ".ipynb_checkpoints")
"""Folder names never read from a submission."""

_SOURCE_PACKAGES = ("native", "slam_gtsam", "compare")
"""Packages whose source is part of the tool's fingerprint."""


def read_tree(folder: Path) -> dict[str, bytes]:
    """Every regular file under ``folder``: relative POSIX path -> bytes.

    Hidden files, ``__pycache__`` and ``.pyc`` files are left out; symbolic links are not
    followed.

    Raises
    ------
    BatchError
        The files add up to more than `MAX_SUBMISSION_BYTES`.
    """
    out: dict[str, bytes] = {}
    total = 0
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if any(p.startswith(".") or p in _IGNORED_PARTS for p in rel.parts):
            continue
        if path.is_symlink() or not path.is_file() or path.suffix == ".pyc":
            continue
        data = path.read_bytes()
        total += len(data)
        if total > MAX_SUBMISSION_BYTES:
            raise BatchError(
                f"{folder}: more than {MAX_SUBMISSION_BYTES // 2**20} MiB of files; "
                "a submission is a few source files"
            )
        out[rel.as_posix()] = data
    return out


@functools.cache
def tool_fingerprint() -> str:
    """``slam-xcheck VERSION+SOURCE_DIGEST``: the version and a digest of the source of
    `native`, `slam_gtsam` and `compare` (12 hex digits)."""
    try:
        version = metadata.version("slam-xcheck")
    except metadata.PackageNotFoundError:
        version = "unknown"
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in _SOURCE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return f"slam-xcheck {version}+{digest.hexdigest()[:12]}"


def content_key(
    files: Mapping[str, bytes],
    data: Sequence[bytes],
    options: Mapping[str, Any],
) -> str:
    """The key of one batch item (64 hex digits).

    Parameters
    ----------
    files : mapping of str to bytes
        The item's own files (a submission folder from `read_tree`, a dataset's bytes),
        by relative path.
    data : sequence of bytes
        Bytes of the shared data files, in the order the run uses them.
    options : mapping
        Everything else that decides the result; must be JSON-serialisable (keys sorted).
    """
    digest = hashlib.sha256()
    digest.update(tool_fingerprint().encode())
    digest.update(b"\0options\0")
    digest.update(json.dumps(options, sort_keys=True, default=str).encode())
    for name in sorted(files):
        digest.update(b"\0file\0" + name.encode() + b"\0")
        digest.update(hashlib.sha256(files[name]).digest())
    for blob in data:
        digest.update(b"\0data\0")
        digest.update(hashlib.sha256(blob).digest())
    return digest.hexdigest()
