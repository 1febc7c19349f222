"""The one exception of `compare.batch`: a batch that cannot start as asked."""

from __future__ import annotations

from ..errors import CompareError


class BatchError(CompareError):
    """Bad input to a batch (one line naming the problem; the CLI's exit code 2): an empty
    folder, duplicate roster ids, an unreachable scheduler, an unrelated gradebook."""
