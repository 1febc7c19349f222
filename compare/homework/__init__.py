"""slam-xcheck homework: check a course-API implementation against GTSAM, function by function.

The student's files run in a child process (`compare.homework.sandbox.child.worker`, started as a
file inside the bubblewrap sandbox of `compare.homework.sandbox.bubblewrap`, where this package is
not even visible); the public names are resolved lazily (PEP 562), so that importing a submodule
never imports GTSAM or the checks::

    from compare.homework import check_homework, HomeworkConfig
    card = check_homework("path/to/student", datasets, HomeworkConfig())
    print(card.pretty_str())
"""

from __future__ import annotations

import importlib
from typing import Any

_PUBLIC: dict[str, str] = {
    "check_homework": "check",
    "HomeworkConfig": "check",
    "HomeworkError": "check",
    "CHECK_GROUPS": "check",
    "ReportCard": "card",
    "CheckLine": "card",
    "RootCause": "card",
    "Worker": "sandbox.runner",
    "CallOutcome": "sandbox.runner",
    "compat_rz": "sandbox.child.shims",
    "SandboxError": "sandbox.bubblewrap",
}
"""Public name -> the submodule that defines it."""

__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'compare.homework' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
