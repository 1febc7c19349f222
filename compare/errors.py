"""The exception root of `compare` and the exit codes of ``slam-xcheck``.

::

    0    success; for compare/homework: everything agrees / every check passes
    1    compare/homework: something disagrees / a check fails
    2    bad input or an impossible request (one line on stderr naming the problem)
    3    internal error: a bug in slam-xcheck (traceback, then one line on stderr)
    130  interrupted (Ctrl-C)

Only the tool's own input errors map to 2: `CompareError` and its subclasses, and the
input errors of the pipelines (`native.DatasetError`, `slam_gtsam.ConfigError`). Anything
else that escapes a subcommand is a bug and exits 3.
"""

from __future__ import annotations

EXIT_OK = 0
"""Success (and, for ``compare``/``homework``, agreement)."""
EXIT_DISAGREE = 1
"""``compare``: a check failed; ``homework``: a check of the student's code failed."""
EXIT_BAD_INPUT = 2
"""Bad input or an impossible request."""
EXIT_INTERNAL = 3
"""An unexpected exception: a bug of slam-xcheck."""
EXIT_INTERRUPTED = 130
"""Ctrl-C (128 + SIGINT)."""


class CompareError(Exception):
    """Root of the errors `compare` raises on purpose."""


class UsageError(CompareError):
    """A request that cannot be carried out as asked (one line, exit code 2)."""
