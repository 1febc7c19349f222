"""Which of the student's functions a call actually ran (in the worker process).

`CallTrace` sets a ``sys.settrace`` hook that records the first call of every code object
defined in the student's folder and returns None (no line events), so the cost is one
Python call per function call while it is on. The worker turns it on for end-to-end calls
(the linear script's ``solve``; the first iteration of the Gauss-Newton loop, whose calls
every later iteration repeats) and reports the names; the card then names as likely causes
only the failing functions the check really called.

Imports only the standard library: the worker loads it before any student code.
"""

from __future__ import annotations

import os
import sys
from types import FrameType
from typing import Any


class CallTrace:
    """Record ``module.function`` of every student function called while it is on.

    Parameters
    ----------
    student_dir : str
        The student's folder; code objects from files under it are recorded, named by the
        file's stem and the function's name (nested functions are left out).
    """

    def __init__(self, student_dir: str) -> None:
        self.prefix = str(student_dir).rstrip(os.sep) + os.sep
        self.calls: dict[str, None] = {}
        """Recorded names, in first-call order."""
        self._seen: set[Any] = set()
        self._previous: Any = None
        self._on = False

    def _hook(self, frame: FrameType, event: str, arg: Any) -> None:
        code = frame.f_code
        if event != "call" or code in self._seen:
            return None
        self._seen.add(code)
        filename = code.co_filename
        if filename.startswith(self.prefix) and "<" not in code.co_name:
            stem = os.path.splitext(filename[len(self.prefix) :])[0].replace(os.sep, ".")
            qualname = getattr(code, "co_qualname", code.co_name)
            if "<locals>" not in qualname:
                self.calls.setdefault(f"{stem}.{qualname}", None)
        return None

    def start(self) -> None:
        """Turn recording on (idempotent)."""
        if not self._on:
            self._previous = sys.gettrace()
            sys.settrace(self._hook)
            self._on = True

    def stop(self) -> None:
        """Turn recording off, restoring any previous trace function (idempotent)."""
        if self._on:
            sys.settrace(self._previous)
            self._on = False

    def __enter__(self) -> CallTrace:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def names(self) -> list[str]:
        """The recorded ``module.function`` names, in first-call order."""
        return list(self.calls)
