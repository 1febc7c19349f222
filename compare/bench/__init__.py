"""Timing native against GTSAM: machine facts (`machine`), the side-by-side tables
(`runner`, ``slam-xcheck bench``) and the scaling ladder (`scaling`, ``bench --scaling``).

Timing statistics themselves are `native.timing` (one implementation for every table).
"""

from native.timing import TimingStats as TimingStats
from native.timing import measure as measure

from .machine import MachineInfo as MachineInfo
from .machine import machine_info as machine_info
from .machine import pinned_blas_threads as pinned_blas_threads
from .runner import BenchConfig as BenchConfig
from .runner import BenchReport as BenchReport
from .runner import run_bench as run_bench
from .runner import stderr_progress as stderr_progress
from .scaling import ScalingConfig as ScalingConfig
from .scaling import ScalingReport as ScalingReport
from .scaling import run_scaling as run_scaling
