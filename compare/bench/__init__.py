"""Timing native against GTSAM: machine facts (`machine`), the side-by-side tables
(`runner`, ``slam-xcheck bench``) and the scaling ladder (`scaling`, ``bench --scaling``).

Timing statistics themselves are `native.timing` (one implementation for every table).
"""

from typing import TYPE_CHECKING

from native.lazy_exports import lazy_exports

_LAZY: dict[str, tuple[str, str]] = {
    "TimingStats": ("native.timing", "TimingStats"),
    "measure": ("native.timing", "measure"),
    "MachineInfo": (".machine", "MachineInfo"),
    "machine_info": (".machine", "machine_info"),
    "pinned_blas_threads": (".machine", "pinned_blas_threads"),
    "BenchConfig": (".runner", "BenchConfig"),
    "BenchReport": (".runner", "BenchReport"),
    "run_bench": (".runner", "run_bench"),
    "stderr_progress": (".runner", "stderr_progress"),
    "ScalingConfig": (".scaling", "ScalingConfig"),
    "ScalingReport": (".scaling", "ScalingReport"),
    "run_scaling": (".scaling", "run_scaling"),
}
"""Public name -> (module, attribute): imported on first use (PEP 562), so that importing
this package costs nothing until a name is used."""

__all__ = sorted(_LAZY)
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

if TYPE_CHECKING:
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
