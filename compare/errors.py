"""The exception root of `compare` and the exit codes of ``slam-xcheck``.

::

    0    success; for compare/homework: everything agrees / every check passes
    1    compare/homework: something disagrees / a check fails
    2    bad input or an impossible request (one line on stderr naming the problem)
    3    internal error: a bug in slam-xcheck (traceback, then one line on stderr)
    4    valid input that double precision cannot solve reliably (one line: the dataset,
         the solver, the estimated condition number, which solver family still works)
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
EXIT_NUMERICS = 4
"""Valid input that double precision cannot solve reliably (`NumericalFailure`)."""
EXIT_INTERRUPTED = 130
"""Ctrl-C (128 + SIGINT)."""


class CompareError(Exception):
    """Root of the errors `compare` raises on purpose."""


class UsageError(CompareError, ValueError):
    """A request that cannot be carried out as asked (one line, exit code 2)."""

    @classmethod
    def about(cls, name: str, exc: BaseException) -> UsageError:
        """``exc`` as `about` ``name`` says it."""
        return cls(about(name, exc))


class NumericalFailure(CompareError):
    """A valid dataset whose system a solver could not factorize or solve reliably in double
    precision (exit code 4); the message names the dataset, the solver and the likely cause."""


def about(name: str, exc: BaseException) -> str:
    """``name: message`` on one line, not repeating ``name`` when the message (from
    `slam_gtsam` or `native`) already starts with it; the exception's type when it has no
    message."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if text.startswith(f"{name}: ") else f"{name}: {text}"
