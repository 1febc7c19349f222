"""The names and defaults the ``slam-xcheck`` parsers offer, without importing their owners.

Building a parser must not import numpy, scipy's linear algebra or GTSAM: ``slam-xcheck
--version`` and ``slam-xcheck solve --help`` are answered before any of them would be used
(STYLE: start-up is a feature). The registries that own these names import all three, so
the names are restated here as plain tuples; ``tests/test_cli_startup.py`` checks every one
against its owner, so a solver, model, format or GTSAM option added there and not here
fails a test instead of going missing from ``--help``.
"""

from __future__ import annotations

METHODS: tuple[str, ...] = (
    "default",
    "pinv",
    "lu",
    "lu_colamd",
    "qr",
    "qr_colamd",
    "lu_colamd_manual",
    "lu_mmd",
    "cholmod",
)
"""`native.solvers.registry.METHODS`: the native linear least-squares methods."""

MODELS: tuple[str, ...] = ("linear", "bearing_range")
"""`native.schema.results.MODELS`: the course's measurement models."""

FORMATS: tuple[str, ...] = ("g2o", "toro", "isam", "gtsam")
"""`native.schema.pose_graph.FORMATS`: pose-graph file formats."""

GAUGES: tuple[str, ...] = ("prior", "fixed")
"""`native.schema.pose_graph.GAUGES`: how pose 0 is anchored."""

CONVENTIONS: tuple[str, ...] = ("gtsam", "g2o")
"""`native.pose_graph.factors.CONVENTIONS`: relative-pose residual conventions."""

ESTIMATE_FORMATS: tuple[str, ...] = ("g2o", "tum", "poses", "npz")
"""`native.io.estimates.ESTIMATE_FORMATS`: estimate files ``solve --output`` writes and
``verify`` reads."""

GROUND_TRUTH_BUILTIN = "dataset"
"""`compare.verify.ground_truth.BUILTIN`: ``--ground-truth`` without FILE (a course file's own
``gt_traj``)."""

INITIALS: tuple[str, ...] = ("file", "chordal")
"""`compare.verify.options.Initial`: a pose graph's start, its vertices or chordal
initialization (``solve``, ``verify``)."""

ALIGNS: tuple[str, ...] = ("pose0", "se2", "none")
"""`compare.verify.differences.ALIGNS`: ``verify --align``."""

GTSAM_OPTIMIZERS: tuple[str, ...] = ("direct", "gn", "lm", "dogleg")
"""`slam_gtsam.OPTIMIZERS`."""

GTSAM_ORDERINGS: tuple[str, ...] = ("colamd", "metis", "natural")
"""`slam_gtsam.ORDERINGS`."""

GTSAM_LINEAR_SOLVERS: tuple[str, ...] = (
    "multifrontal_cholesky",
    "multifrontal_qr",
    "sequential_cholesky",
    "sequential_qr",
)
"""`slam_gtsam.LINEAR_SOLVERS`."""

GAUSS_NEWTON_MAX_ITERATIONS = 100
"""`native.solvers.gauss_newton.GaussNewtonConfig.max_iterations`: its default."""

PINV_MAX_COLS = 1000
"""`compare.checks.matrix.PINV_MAX_COLS`: ``compare`` runs ``pinv`` only up to this many columns."""

MARGINAL_VARIABLES = 100
"""`compare.checks.matrix.MARGINAL_VARIABLES`: ``compare --marginals`` default."""

HOMEWORK_METHODS: tuple[str, ...] = ("default", "pinv", "lu", "lu_colamd", "qr", "qr_colamd")
"""`compare.homework.checks.solvers.METHODS`: the course's methods ``homework`` checks."""

HOMEWORK_CHECK_GROUPS: tuple[str, ...] = (
    "linear",
    "solvers",
    "nonlinear",
    "end_to_end",
    "isolation",
)
"""`compare.homework.check.CHECK_GROUPS`."""

HOMEWORK_GAUSS_NEWTON_ITERATIONS = 10
"""`compare.homework.check.GAUSS_NEWTON_ITERATIONS`."""

HOMEWORK_PINV_MAX_UNKNOWNS = 1000
"""`compare.homework.check.PINV_MAX_UNKNOWNS`."""

HOMEWORK_TIMEOUT = 120.0
"""`compare.homework.sandbox.runner.DEFAULT_TIMEOUT` [s]."""

HOMEWORK_MEMORY_LIMIT = 8 * 2**30
"""`compare.homework.sandbox.runner.DEFAULT_MEMORY_LIMIT` [bytes]."""
