"""Simulated 2D SLAM datasets in the course schema, and the project's own datasets.

A simulation draws, in this order and all from one ``np.random.default_rng(seed)``:

1. the ground-truth trajectory (``random_walk``: heading changes, then steps; ``loop``: no
   draws, an ellipse walked at constant speed);
2. the landmarks, uniform in the observable part of the area (see below);
3. odometry noise, then measurement noise, each ``L @ n`` with ``n ~ N(0, I)`` and
   ``L`` the lower Cholesky factor of the covariance (full, correlated covariances work),
   computed element-wise so that the result does not depend on the BLAS.

Measurements follow the project's models (see `native.schema.dataset`)::

    odom_t  = r_{t+1} - r_t + e_o,                      e_o ~ N(0, sigma_odom)
    linear:         z = l - r + e_l,                    e_l ~ N(0, sigma_landmark)
    bearing_range:  z = (atan2(ly - ry, lx - rx), ||l - r||) + e_l

The true bearing lies in (-pi, pi]; the *measured* bearing is not wrapped after adding
noise, exactly like the course file (some fall below -pi), so a solver that forgets to wrap
its bearing residual is visibly wrong. A measured range that noise makes negative is
reflected (``|range|``): a range sensor reports a distance. This only happens for a
landmark within a few sigma of the robot.

Pose ``i`` observes landmark ``j`` when ``min_range <= ||l_j - r_i|| <= sensor_radius``;
with ``max_observations_per_pose`` only the nearest ones are kept. Every landmark is
observed, so the dataset always validates (an unobserved landmark makes the system
rank-deficient):

- landmarks are drawn uniformly from the part of the area that some pose can see (uniform
  candidates in the area, those no pose could see rejected; batches of candidates come
  from the same generator, so the result is still a function of the seed);
- a landmark that the cap removes from every pose that sees it is observed once, from its
  nearest pose that can see it (which then exceeds the cap by one).

Observations are sorted by pose, then landmark, like the course files.

Finally all positions are shifted so that the first pose is at the origin: the prior of the
least-squares problem anchors ``r_0`` at 0, and ground truth must agree with it.

Determinism: the same `SimulationConfig` gives the same dataset, to this guarantee —

- integers and structure exactly: shapes, which pose observes which landmark, in which
  order (the index columns of ``observations`` are exact integers stored as floats);
- floats to within `REGENERATION_MAX_ULP` units in the last place, on any machine. numpy
  picks SIMD loops for ``arctan2``, ``hypot``, ``sin``/``cos`` at run time (AVX-512, AVX2,
  baseline), and they round differently by an ULP or so: a file written on an AVX-512
  machine and regenerated on an AVX2-only one differs in ~2 % of its bearings by 1-2 ULP
  (≤ 8.9e-16 rad);
- bit for bit only on the same numpy build and CPU kind. ``python -m native.simulate
  --verify data/`` checks that stronger property for maintenance (it says by how many
  ULP each key differs); the tests check the guarantee above.

Regenerate the committed datasets with ``python -m native.simulate --regenerate data/``.

Modules: `native.simulate.simulation` (the configuration and the draws above),
`native.simulate.project` (the committed datasets, their regeneration check and the command
line); every public name is importable from ``native.simulate``.
"""

from .project import PROJECT_DATASETS as PROJECT_DATASETS
from .project import REGENERATION_MAX_ULP as REGENERATION_MAX_ULP
from .project import dataset_differences as dataset_differences
from .project import main as main
from .project import regenerate as regenerate
from .project import ulp_difference as ulp_difference
from .project import verify as verify
from .simulation import LOOP_FILL as LOOP_FILL
from .simulation import MAX_CANDIDATES_PER_LANDMARK as MAX_CANDIDATES_PER_LANDMARK
from .simulation import RADIUS_MARGIN as RADIUS_MARGIN
from .simulation import TRAJECTORIES as TRAJECTORIES
from .simulation import Covariance as Covariance
from .simulation import SimulationConfig as SimulationConfig
from .simulation import Trajectory as Trajectory
from .simulation import loop as loop
from .simulation import nearest_in_range as nearest_in_range
from .simulation import observed_pairs as observed_pairs
from .simulation import place_landmarks as place_landmarks
from .simulation import random_walk as random_walk
from .simulation import simulate as simulate
from .simulation import true_measurements as true_measurements
