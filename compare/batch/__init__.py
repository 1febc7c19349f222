"""Batch grading and dataset sweeps on Dask distributed.

``slam-xcheck homework --batch DIR`` and ``slam-xcheck compare --batch SOURCE`` run one
item per task on a local cluster of single-threaded worker processes (``--jobs N``) or an
existing Dask cluster (``--scheduler tcp://host:8786``). Results are keyed by content
(`keys`), committed atomically and reused on the next run (`store`)::

    from compare.batch import EngineConfig, grade_class
    result = grade_class(Path("submissions"), files, datasets, HomeworkConfig(), Path("out"))
    print(result.summary())
"""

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
from .store import ResultStore as ResultStore
from .sweep import CompareOptions as CompareOptions
from .sweep import SweepResult as SweepResult
from .sweep import compare_batch as compare_batch
from .sweep import expand_source as expand_source
