"""Batch grading and dataset sweeps on Dask distributed.

``slam-xcheck homework --batch DIR`` and ``slam-xcheck compare --batch SOURCE`` run one
item per task on a local cluster of single-threaded worker processes (``--jobs N``) or an
existing Dask cluster (``--scheduler tls://host:8786``, mutual TLS: `security`). Results
are keyed by content (`keys`), committed atomically and reused on the next run (`store`)::

    from compare.batch import EngineConfig, grade_class
    result = grade_class(Path("submissions"), files, datasets, HomeworkConfig(), Path("out"))
    print(result.summary())

Public names are imported on first use (`_LAZY`): ``slam-xcheck compare`` gives its
``--batch`` options without loading Dask, the sweep or the grading.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .commands import add_compare_batch_arguments as add_compare_batch_arguments
    from .commands import add_engine_arguments as add_engine_arguments
    from .commands import dataset_batch as dataset_batch
    from .commands import homework_batch as homework_batch
    from .engine import EngineConfig as EngineConfig
    from .engine import EngineStats as EngineStats
    from .engine import TaskOutcome as TaskOutcome
    from .engine import run_tasks as run_tasks
    from .errors import BatchError as BatchError
    from .grading import ClassResult as ClassResult
    from .grading import find_submissions as find_submissions
    from .grading import grade_class as grade_class
    from .grading import read_roster as read_roster
    from .keys import content_key as content_key
    from .security import TlsFiles as TlsFiles
    from .store import ResultStore as ResultStore
    from .sweep import CompareOptions as CompareOptions
    from .sweep import SweepResult as SweepResult
    from .sweep import compare_batch as compare_batch
    from .sweep import expand_source as expand_source

_LAZY: dict[str, str] = {
    "add_compare_batch_arguments": ".commands",
    "add_engine_arguments": ".commands",
    "dataset_batch": ".commands",
    "homework_batch": ".commands",
    "EngineConfig": ".engine",
    "EngineStats": ".engine",
    "TaskOutcome": ".engine",
    "run_tasks": ".engine",
    "BatchError": ".errors",
    "ClassResult": ".grading",
    "find_submissions": ".grading",
    "grade_class": ".grading",
    "read_roster": ".grading",
    "content_key": ".keys",
    "TlsFiles": ".security",
    "ResultStore": ".store",
    "CompareOptions": ".sweep",
    "SweepResult": ".sweep",
    "compare_batch": ".sweep",
    "expand_source": ".sweep",
}
"""Public name -> the module it lives in, imported on first use (PEP 562)."""


def __getattr__(name: str) -> object:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # later look-ups find it without coming here
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
