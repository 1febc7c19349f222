"""Scaling study: how each phase of each pipeline grows with the number of measurements.

A ladder of simulated problems (`native.simulate`, random walk, about ten measurements per
pose: one odometry and up to `ScalingConfig.observations_per_pose` landmark observations),
from ~10⁴ to ~10⁶ measurements, for the linear and the bearing-range model. The landmark
density and the sensor radius stay fixed while the area grows with the trajectory, so
every rung is the same kind of problem, only bigger.

Each (size, pipeline, method) runs in its own child process (``python -c`` with the task on
stdin and one JSON line back) so that peak memory is that run's alone (``VmHWM`` of the
child) and a run that blows up cannot take the ladder down: the child has an address-space
limit (`ScalingConfig.memory_budget_bytes` plus slack) and a timeout. Inside a child the
pipeline is repeated until `ScalingConfig.min_sample_seconds` have passed (at most
`ScalingConfig.max_repeats` runs) and the medians are kept.

Measured per rung:

- native (linear): load, build (`build_linear_system`), solve (`native.solve`: normal
  equations, factorize, triangular solves), end to end; for bearing-range build is one
  `linearize` at the initial state and solve is `gauss_newton` to convergence;
- GTSAM: load, then `slam_gtsam.solve` with its own split (graph build, linearize,
  ordering, eliminate), end to end;
- peak resident memory of the child and its baseline after imports.

Methods that cannot scale are skipped above a size with the reason: dense ``pinv`` above
`ScalingConfig.pinv_max_cols` columns, NATURAL orderings above
`ScalingConfig.natural_max_measurements`, and any method whose time or memory,
extrapolated from its last two rungs, would exceed the budget (how splu's COLAMD drops
out: it orders for (AᵀA)ᵀ(AᵀA) and its fill grows much faster than the problem).

The log-log slope of each phase is the least-squares fit of ``log t = a + s log n`` over
the rungs it ran on (``slope``), and over its three largest (``slope_top``, less
polluted by fixed overheads at the small end).

JSON document (`ScalingReport.to_json_dict`; seconds, bytes, counts)::

    schema          "slam-xcheck.scaling/1"
    machine         compare.bench.machine.MachineInfo.to_json_dict()
    config          the ScalingConfig fields
    problems[]      {model, target, n_poses, n_landmarks, n_observations, n_measurements,
                     n_rows, n_cols, simulate_seconds}
    runs[]          {model, target, n_measurements, backend, method, status ("ok",
                     "skipped", "failed", "timeout"), reason, phases {name: median s},
                     repeats, peak_rss_bytes, baseline_rss_bytes, factor_nnz, iterations,
                     cost}
    slopes[]        {model, backend, method, phase, slope, slope_top, points}
    targets[]       {name, value, limit, passed, detail}

Modules: `model` (the config, the measured records, the report), `ladder` (simulating the
rungs and deciding what runs), `child` (one measurement in a fresh process), `targets`
(the issue's limits), `render` (text and plot).
"""

from .child import child_main as child_main
from .child import run_child as run_child
from .ladder import run_scaling as run_scaling
from .ladder import skip_reason as skip_reason
from .model import DEFAULT_GTSAM_ORDERINGS as DEFAULT_GTSAM_ORDERINGS
from .model import DEFAULT_NATIVE_METHODS as DEFAULT_NATIVE_METHODS
from .model import DEFAULT_SIZES as DEFAULT_SIZES
from .model import NATURAL_METHODS as NATURAL_METHODS
from .model import SCHEMA as SCHEMA
from .model import Problem as Problem
from .model import Run as Run
from .model import ScalingConfig as ScalingConfig
from .model import ScalingReport as ScalingReport
from .model import Slope as Slope
from .model import fit_slope as fit_slope
from .model import simulation_config as simulation_config
from .targets import TARGET_MEASUREMENTS as TARGET_MEASUREMENTS
from .targets import TARGET_MEMORY_RATIO as TARGET_MEMORY_RATIO
from .targets import TARGET_PEAK_BYTES as TARGET_PEAK_BYTES
from .targets import TARGET_SECONDS as TARGET_SECONDS
from .targets import TARGET_SLOPE as TARGET_SLOPE
from .targets import TARGET_SPEEDUP as TARGET_SPEEDUP
