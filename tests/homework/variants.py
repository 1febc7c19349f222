"""Broken (and equivalent-but-different) course implementations, made from ``correct/``.

Each variant is the correct implementation with a few textual edits — the mistake a
student makes — written into a fresh folder by `make_variant`. `VARIANTS` also records
what the report card must say about it: the line that fails and a phrase of its diagnosis.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

CORRECT = Path(__file__).resolve().parent / "correct"
"""The correct implementation (course API, written for these tests)."""


@dataclass(frozen=True)
class Variant:
    """A modified copy of ``correct/`` and what the card must report."""

    edits: tuple[tuple[str, str, str], ...]
    """(file, old text, new text); each old text must occur exactly once."""
    groups: tuple[str, ...]
    """Check groups that show the mistake (the tests run only these)."""
    expect: tuple[tuple[str, str, str], ...] = ()
    """(function, words of the check, words of the diagnosis) of lines that must fail."""
    methods: tuple[str, ...] = ("default",)
    """Solver methods to run."""


_LINEAR_ODOM_BLOCKS = "    add_blocks(odom_rows, 2 * t, 2 * (t + 1), sqrt_inv_odom)\n"
_LINEAR_ODOM_B = "(np.asarray(odoms) @ sqrt_inv_odom.T)"
_LU_SOLVE = """def solve_lu(A, b):
    lu = splu(csc_matrix(A.T @ A), permc_spec="NATURAL")
    x = lu.solve(A.T @ b)
    return x, lu.U
"""

VARIANTS: dict[str, Variant] = {
    "wrong_covariance": Variant(
        (
            ("linear.py", _LINEAR_ODOM_BLOCKS, _LINEAR_ODOM_BLOCKS.replace("_odom)", "_obs)")),
            ("linear.py", _LINEAR_ODOM_B, _LINEAR_ODOM_B.replace("_odom", "_obs")),
        ),
        ("linear",),
        (("linear.create_linear_system", "odometry blocks", "whitened with Σ_landmark"),),
    ),
    "sign_flip": Variant(
        (("linear.py", "H = np.hstack([-W, W])", "H = np.hstack([W, -W])"),),
        ("linear",),
        (
            ("linear.create_linear_system", "odometry blocks", "sign flip"),
            ("linear.create_linear_system", "observation blocks", "sign flip"),
        ),
    ),
    "row_offset": Variant(
        (
            (
                "linear.py",
                "obs_rows = 2 * (n_odom + 1) + 2 * np.arange(n_obs)",
                "obs_rows = 2 * n_odom + 2 * np.arange(n_obs)",
            ),
            (
                "linear.py",
                "b[2 * (n_odom + 1) :] = (observations",
                "b[2 * n_odom : 2 * n_odom + 2 * n_obs] = (observations",
            ),
        ),
        ("linear",),
        (
            ("linear.create_linear_system", "observation blocks", "row offset off by 1"),
            ("linear.create_linear_system", "observation blocks", "left zero"),
            ("linear.create_linear_system", "odometry blocks", "overwritten"),
        ),
    ),
    "wrong_column": Variant(
        (
            (
                "linear.py",
                "2 * n_poses + 2 * landmark, sqrt_inv_obs)",
                "2 * n_poses + 2 * landmark - 2, sqrt_inv_obs)",
            ),
        ),
        ("linear",),
        (
            (
                "linear.create_linear_system",
                "observation blocks",
                "landmark index off by one (columns of landmark j-1",
            ),
        ),
    ),
    "missing_whitening": Variant(
        (
            (
                "linear.py",
                "sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(sigma_odom))",
                "sqrt_inv_odom = np.eye(2)",
            ),
            (
                "linear.py",
                "sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))",
                "sqrt_inv_obs = np.eye(2)",
            ),
        ),
        ("linear",),
        (
            ("linear.create_linear_system", "odometry blocks", "missing whitening"),
            ("linear.create_linear_system", "observation blocks", "missing whitening"),
        ),
    ),
    "bearing_not_wrapped": Variant(
        (("nonlinear.py", "        residual[0] = warp2pi(residual[0])\n", ""),),
        ("nonlinear",),
        (("nonlinear.create_linear_system", "shifted by ±2π", "not wrapped"),),
    ),
    "jacobian_bearing_sign": Variant(
        (
            (
                "nonlinear.py",
                "[dy / q, -dx / q, -dy / q, dx / q],",
                "[-dy / q, dx / q, dy / q, -dx / q],",
            ),
        ),
        ("nonlinear",),
        (
            (
                "nonlinear.compute_meas_obs_jacobian",
                "vs GTSAM",
                "the bearing row (nonlinear.py:60): the whole row's sign flipped",
            ),
            (
                "nonlinear.create_linear_system",
                "observation blocks",
                "inherited from nonlinear.compute_meas_obs_jacobian, not a mistake of its own",
            ),
        ),
    ),
    "landmark_offset_missing": Variant(
        (
            (
                "nonlinear.py",
                "put(row, [2 * i, 2 * n_poses + 2 * j], sqrt_inv_obs @ H)",
                "put(row, [2 * i, 2 * j], sqrt_inv_obs @ H)",
            ),
        ),
        ("nonlinear",),
        (
            (
                "nonlinear.create_linear_system",
                "observation blocks",
                "the 2·n_poses landmark offset is missing",
            ),
        ),
    ),
    "arctan_quadrant": Variant(
        (("nonlinear.py", "np.arctan2(d[1], d[0])", "np.arctan(d[1] / d[0])"),),
        ("nonlinear",),
        (
            ("nonlinear.bearing_range_estimation", "vs GTSAM", "arctan(dy / dx)"),
            (
                "nonlinear.create_linear_system",
                "observation blocks",
                "inherited from nonlinear.bearing_range_estimation",
            ),
        ),
    ),
    "init_from_last_observation": Variant(
        (
            (
                "nonlinear.py",
                "_, first = np.unique(landmark, return_index=True)",
                "_, first = np.unique(landmark[::-1], return_index=True)\n"
                "    first = len(landmark) - 1 - first",
            ),
        ),
        ("nonlinear",),
        (("nonlinear.init_states", "course's rule", "last observation"),),
    ),
    "warp_to_0_2pi": Variant(
        (
            (
                "nonlinear.py",
                "return angle_rad - 2 * np.pi * np.floor((angle_rad + np.pi) / (2 * np.pi))",
                "return angle_rad % (2 * np.pi)",
            ),
        ),
        ("nonlinear",),
        (
            ("nonlinear.warp2pi", "range", "[0, 2π)"),
            (
                "nonlinear.create_linear_system",
                "observation blocks",
                "inherited from nonlinear.warp2pi",
            ),
        ),
    ),
    "lu_ignores_row_pivoting": Variant(
        (
            (
                "solvers.py",
                _LU_SOLVE,
                _LU_SOLVE.replace(
                    "    x = lu.solve(A.T @ b)\n",
                    "    y = spsolve_triangular(csr_matrix(lu.L), A.T @ b, lower=True)\n"
                    "    x = spsolve_triangular(csr_matrix(lu.U), y, lower=False)\n",
                ),
            ),
        ),
        ("solvers",),
        (
            ("solvers.solve_lu", "small general systems", "row permutation"),
            ("solvers.solve", "'lu'", "shape"),
        ),
        ("lu",),
    ),
    "qr_colamd_unpermuted": Variant(
        (("solvers.py", "    x = permutation_vector_to_matrix(E) @ y\n", "    x = y\n"),),
        ("solvers",),
        (
            ("solvers.solve_qr_colamd", "small general systems", "map them back"),
            ("solvers.solve", "'qr_colamd'", "shape"),
        ),
        ("qr_colamd",),
    ),
    "reads_script_global": Variant(
        (
            (
                "nonlinear.py",
                "sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))",
                "sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_landmark))",
            ),
        ),
        ("isolation",),
        (("nonlinear.py", "depends only on its arguments", "reaches for 'sigma_landmark'"),),
    ),
    "mixed_whitening": Variant(
        (("linear.py", _LINEAR_ODOM_BLOCKS, _LINEAR_ODOM_BLOCKS.replace("_odom)", "_obs)")),),
        ("linear",),
        (
            (
                "linear.create_linear_system",
                "odometry blocks",
                "of A whitened with Σ_landmark^(-1/2), b with Σ_odom^(-1/2)",
            ),
        ),
    ),
    "diagonal_only_whitening": Variant(
        (
            (
                "linear.py",
                "H = np.hstack([-W, W])",
                "H = np.hstack([-W * np.eye(2), W * np.eye(2)])",
            ),
        ),
        ("linear",),
        (
            (
                "linear.create_linear_system",
                "odometry blocks",
                "only the diagonal of Σ_odom^(-1/2)",
            ),
            (
                "linear.create_linear_system",
                "observation blocks",
                "only the diagonal of Σ_landmark^(-1/2)",
            ),
        ),
    ),
    "cholesky_untransposed": Variant(
        (
            (
                "linear.py",
                "sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(sigma_odom))",
                "sqrt_inv_odom = np.linalg.cholesky(np.linalg.inv(sigma_odom))",
            ),
        ),
        ("linear",),
        (("linear.create_linear_system", "odometry blocks", "cholesky(Σ_odom⁻¹) untransposed"),),
    ),
    "entry_sign_flip": Variant(
        (
            (
                "linear.py",
                "H = np.hstack([-W, W])  # (2, 4)\n",
                "H = np.hstack([-W, W])  # (2, 4)\n        H[0, 3] = -H[0, 3]\n",
            ),
        ),
        ("linear",),
        (
            ("linear.create_linear_system", "odometry blocks", "sign flip of one entry: A[0, 3]"),
            (
                "linear.create_linear_system",
                "observation blocks",
                "sign flip of one entry: A[0, 3]",
            ),
        ),
    ),
    "jacobian_entry_sign_flip": Variant(
        (
            (
                "nonlinear.py",
                "[-dx / s, -dy / s, dx / s, dy / s],",
                "[-dx / s, dy / s, dx / s, dy / s],",
            ),
        ),
        ("nonlinear",),
        (
            (
                "nonlinear.compute_meas_obs_jacobian",
                "vs GTSAM",
                "the range row (nonlinear.py:61): the sign of ∂/∂ry flipped",
            ),
            (
                "nonlinear.create_linear_system",
                "observation blocks",
                "inherited from nonlinear.compute_meas_obs_jacobian",
            ),
        ),
    ),
    "transposed_blocks": Variant(
        (
            (
                "nonlinear.py",
                "put(row, [2 * i, 2 * n_poses + 2 * j], sqrt_inv_obs @ H)",
                "J = sqrt_inv_obs @ H\n"
                "        J = np.hstack([J[:, :2].T, J[:, 2:].T])\n"
                "        put(row, [2 * i, 2 * n_poses + 2 * j], J)",
            ),
        ),
        ("nonlinear",),
        (("nonlinear.create_linear_system", "observation blocks", "transposed blocks"),),
    ),
    "qr_returns_column_vector": Variant(
        (
            (
                "solvers.py",
                "x = spsolve_triangular(csr_matrix(R), np.asarray(z).reshape(-1), lower=False)",
                "x = spsolve_triangular(csr_matrix(R), z, lower=False)",
            ),
        ),
        ("solvers", "end_to_end"),
        (("nonlinear.py (script)", "--method qr", "x = x + dx turns x of shape"),),
        ("qr",),
    ),
    "lu_colamd_natural": Variant(
        (
            (
                "solvers.py",
                'splu(csc_matrix(A.T @ A), permc_spec="COLAMD")',
                'splu(csc_matrix(A.T @ A), permc_spec="NATURAL")',
            ),
        ),
        ("solvers",),
        (("solvers.solve_lu_colamd", "returned factor", "factorizes with NATURAL, not COLAMD"),),
        ("lu_colamd",),
    ),
    "lu_orders": Variant(
        (
            (
                "solvers.py",
                'splu(csc_matrix(A.T @ A), permc_spec="NATURAL")',
                "splu(csc_matrix(A.T @ A))",
            ),
        ),
        ("solvers",),
        (("solvers.solve_lu", "returned factor", "factorizes with COLAMD, not NATURAL"),),
        ("lu",),
    ),
    "qr_colamd_natural": Variant(
        (("solvers.py", 'rz(A, b, permc_spec="COLAMD")', 'rz(A, b, permc_spec="NATURAL")'),),
        ("solvers",),
        (("solvers.solve_qr_colamd", "returned factor", "factorizes with NATURAL, not COLAMD"),),
        ("qr_colamd",),
    ),
    "range_wrapped": Variant(
        (("nonlinear.py", "residual[0] = warp2pi(residual[0])", "residual = warp2pi(residual)"),),
        ("nonlinear",),
        (
            (
                "nonlinear.create_linear_system",
                "range residuals beyond ±π",
                "range residual wrapped like an angle",
            ),
        ),
    ),
    "main_only_global": Variant(
        (
            (
                "linear.py",
                "sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))",
                "sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_landmark))",
            ),
        ),
        ("linear", "end_to_end", "isolation"),
        (
            (
                "linear.create_linear_system",
                "runs without the script's globals",
                "reads the global 'sigma_landmark' that only the script's __main__ block",
            ),
            ("linear.py", "depends only on its arguments", "reaches for 'sigma_landmark'"),
        ),
    ),
    "removed_sparse_A": Variant(
        (("solvers.py", "AtA = (A.T @ A).toarray()", "AtA = (A.T @ A).A"),),
        ("solvers",),
        (
            ("solvers.solve_pinv", "small general systems", "lost the .A shortcut"),
            ("solvers.solve", "'pinv'", "lost the .A shortcut"),
        ),
        ("pinv",),
    ),
}
"""Broken variants, one per diagnosis the checker knows, by name."""

_LINEAR_DENSE_STYLE = '''def create_linear_system(
    odoms, observations, sigma_odom, sigma_observation, n_poses, n_landmarks
):
    """Course-template style: a dense A filled row by row, converted to CSR at the end."""
    n_odom = len(odoms)
    n_obs = len(observations)
    M = (n_odom + 1) * 2 + n_obs * 2
    N = n_poses * 2 + n_landmarks * 2
    A = np.zeros((M, N))
    b = np.zeros((M,))
    sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(sigma_odom))
    sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))
    A[0:2, 0:2] = np.eye(2)
    for t in range(n_odom):
        r = 2 + 2 * t
        A[r : r + 2, 2 * t : 2 * t + 2] = -sqrt_inv_odom
        A[r : r + 2, 2 * t + 2 : 2 * t + 4] = sqrt_inv_odom
        b[r : r + 2] = sqrt_inv_odom @ odoms[t]
    for k in range(n_obs):
        i, j = int(observations[k, 0]), int(observations[k, 1])
        r = 2 * (n_odom + 1) + 2 * k
        A[r : r + 2, 2 * i : 2 * i + 2] = -sqrt_inv_obs
        A[r : r + 2, 2 * (n_poses + j) : 2 * (n_poses + j) + 2] = sqrt_inv_obs
        b[r : r + 2] = sqrt_inv_obs @ observations[k, 2:4]
    return csr_matrix(A), b
'''

EQUIVALENT = Variant(
    (
        # The course's nonlinear starter leaves the prior's b at 0.
        ("nonlinear.py", "b[0:2] = -x[0:2]", "b[0:2] = 0.0"),
        # Bearings in [0, 2π): the residual is wrapped anyway.
        ("nonlinear.py", "np.arctan2(d[1], d[0])", "np.arctan2(d[1], d[0]) % (2 * np.pi)"),
        # The course errata's prior weight Σ_odom^(-1/2).
        (
            "linear.py",
            "rows.append(np.array([0, 1]))\n    cols.append(np.array([0, 1]))\n"
            "    vals.append(np.ones(2))",
            "rows.append(np.array([0, 0, 1, 1]))\n    cols.append(np.array([0, 1, 0, 1]))\n"
            "    vals.append(sqrt_inv_odom.reshape(-1))",
        ),
    ),
    ("linear", "nonlinear", "isolation"),
)
"""Different from ``correct/`` but not wrong: nothing may be flagged."""

DENSE_STYLE = Variant(
    (
        (
            "linear.py",
            "from scipy.sparse import coo_matrix\n",
            "from scipy.sparse import coo_matrix, csr_matrix\n",
        ),
        ("linear.py", "<whole create_linear_system>", _LINEAR_DENSE_STYLE),
    ),
    ("linear", "end_to_end"),
)
"""``create_linear_system`` written like the course's template (dense ``A``, loops)."""


def make_variant(variant: Variant, folder: Path) -> Path:
    """Copy ``correct/`` into ``folder`` and apply the variant's edits; returns ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for source in CORRECT.glob("*.py"):
        shutil.copy(source, folder / source.name)
    for name, old, new in variant.edits:
        path = folder / name
        text = path.read_text()
        if old == "<course main>":  # the argparse head of the __main__ block
            start = text.index('if __name__ == "__main__":')
            end = text.index("    args = parser.parse_args()\n") + len(
                "    args = parser.parse_args()\n"
            )
            old = text[start:end]
            new = "from dataclasses import dataclass, field\nfrom typing import Literal\n\n\n" + new
        if old == "<whole create_linear_system>":
            start = text.index("def create_linear_system(")
            end = text.index("    return A.tocsr(), b\n", start) + len("    return A.tocsr(), b\n")
            old = text[start:end]
        count = text.count(old)
        if count != 1:
            raise AssertionError(f"{name}: edit text occurs {count} times: {old!r}")
        path.write_text(text.replace(old, new))
    return folder


_ALL_GROUPS = ("linear", "nonlinear", "end_to_end")

EQUIVALENTS: dict[str, Variant] = {
    "prior_weight_100": Variant(
        (
            ("linear.py", "vals.append(np.ones(2))", "vals.append(100.0 * np.ones(2))"),
            ("nonlinear.py", "put(0, [0], np.eye(2))", "put(0, [0], 100.0 * np.eye(2))"),
            ("nonlinear.py", "b[0:2] = -x[0:2]", "b[0:2] = -100.0 * x[0:2]"),
        ),
        _ALL_GROUPS,
        (
            ("linear.create_linear_system", "prior rows", "prior weight 100·I, not I"),
            ("nonlinear.create_linear_system", "prior rows", "only the marginal covariances"),
        ),
    ),
    "cholesky_square_roots": Variant(
        (
            (
                "linear.py",
                "sqrt_inv_odom = np.linalg.inv(scipy.linalg.sqrtm(sigma_odom))",
                "sqrt_inv_odom = np.linalg.cholesky(np.linalg.inv(sigma_odom)).T",
            ),
            (
                "nonlinear.py",
                "sqrt_inv_obs = np.linalg.inv(scipy.linalg.sqrtm(sigma_observation))",
                "sqrt_inv_obs = np.linalg.inv(np.linalg.cholesky(sigma_observation))",
            ),
        ),
        _ALL_GROUPS,
    ),
    "coo_and_csc_returns": Variant(
        (
            ("linear.py", "    return A.tocsr(), b\n", "    return A, b\n"),
            ("nonlinear.py", "    return A.tocsr(), b\n", "    return A.tocsc(), b\n"),
        ),
        _ALL_GROUPS,
    ),
    "dense_return": Variant(
        (("linear.py", "    return A.tocsr(), b\n", "    return A.toarray(), b[:, None]\n"),),
        ("linear",),
        (("linear.create_linear_system", "shape of (A, b)", "returned numpy.ndarray"),),
    ),
}
"""Different from ``correct/`` but equivalent (`compare.homework.diagnosis.equivalence`): every line
must pass; ``expect`` lists (function, check words, remark words) that must be said."""


@dataclass(frozen=True)
class RuleVariant:
    """A variant for one rule of docs/homework-rules.md: its verdict and what is said."""

    rule: str
    """The rule it exercises (``R1`` ... ``R5``)."""
    variant: Variant
    """The edits, groups and methods (``expect`` unused)."""
    passes: bool
    """The card's verdict."""
    said: tuple[tuple[str, str, str], ...]
    """(function, words of the check, words of the detail or a diagnosis) of lines that must
    exist, whatever their verdict; a failing variant's lines must be failures."""
    memory_limit: float | None = None
    """``--memory-limit`` in GiB (None: the default)."""
    timeout: float | None = None
    """``--timeout`` in seconds (None: the default)."""


_QR_Z = "x = spsolve_triangular(csr_matrix(R), np.asarray(z).reshape(-1), lower=False)"
_NONLINEAR_MAIN_PLOT = "        traj, landmarks = devectorize_state(x, n_poses)  # noqa: F405\n"

_TYRO_MAIN = """@dataclass
class Args:
    data: str = "../data/2d_nonlinear.npz"
    method: list[Literal["default", "pinv", "qr", "lu", "qr_colamd", "lu_colamd"]] = field(
        default_factory=lambda: ["default"]
    )


if __name__ == "__main__":
    args = tyro.cli(Args)
"""
"""The course's newer ``__main__`` head: ``tyro.cli`` of a config dataclass."""

RULE_VARIANTS: dict[str, RuleVariant] = {
    "column_solve_flattening_loop": RuleVariant(
        "R2",
        Variant(
            (
                ("solvers.py", _QR_Z, "x = spsolve_triangular(csr_matrix(R), z, lower=False)"),
                ("nonlinear.py", "x = x + dx\n", "x = x.flatten() + dx.flatten()\n"),
            ),
            ("solvers", "end_to_end"),
            methods=("qr",),
        ),
        True,
        (
            ("solvers.solve_qr", "returns x as N floats", "sparseqr.rz returns z as (N, 1)"),
            ("nonlinear.py (script)", "--method qr", "own loop copes with it"),
        ),
    ),
    "column_solve_starter_loop": RuleVariant(
        "R2",
        Variant(
            (("solvers.py", _QR_Z, "x = spsolve_triangular(csr_matrix(R), z, lower=False)"),),
            ("end_to_end",),
            methods=("qr",),
        ),
        False,
        (("nonlinear.py (script)", "--method qr", "does not flatten it: x = x + dx turns x"),),
    ),
    "lu_colamd_natural": RuleVariant(
        "R3",
        VARIANTS["lu_colamd_natural"],
        False,
        (("solvers.solve_lu_colamd", "returned factor", "U has"),),
    ),
    "extra_solver_raises": RuleVariant(
        "R4",
        Variant(
            (
                (
                    "solvers.py",
                    "def solve(A, b, method=",
                    "def solve_mine(A, b):\n    raise NotImplementedError('my own solver')\n\n\n"
                    "def solve(A, b, method=",
                ),
                (
                    "solvers.py",
                    '        "qr_colamd": solve_qr_colamd,\n',
                    '        "qr_colamd": solve_qr_colamd,\n        "mine": solve_mine,\n',
                ),
                (
                    "nonlinear.py",
                    'choices=["default", "pinv", "qr", "lu", "qr_colamd", "lu_colamd"]',
                    'choices=["default", "pinv", "qr", "lu", "qr_colamd", "lu_colamd", "mine"]',
                ),
            ),
            ("end_to_end", "isolation"),
        ),
        True,
        (
            ("solvers.py", "depends only on its arguments", "also defines solve_mine: not part"),
            ("nonlinear.py (script)", "--method default", "also offers 'mine': not part"),
        ),
    ),
    "input_in_main": RuleVariant(
        "R1",
        Variant(
            (
                (
                    "nonlinear.py",
                    _NONLINEAR_MAIN_PLOT,
                    "        input('press enter to plot')\n" + _NONLINEAR_MAIN_PLOT,
                ),
            ),
            ("end_to_end",),
        ),
        True,
        (("nonlinear.py (script)", "--method default", "input() was answered"),),
    ),
    "hard_coded_path": RuleVariant(
        "R1",
        Variant(
            (
                (
                    "nonlinear.py",
                    '    parser.add_argument("data", default="../data/2d_nonlinear.npz")\n',
                    "",
                ),
                ("nonlinear.py", "np.load(args.data)", 'np.load("../data/2d_nonlinear.npz")'),
            ),
            ("end_to_end",),
        ),
        True,
        (
            (
                "nonlinear.py (script)",
                "--method default",
                "the hard-coded data path '../data/2d_nonlinear.npz' was read",
            ),
        ),
    ),
    "tyro_args": RuleVariant(
        "R1",
        Variant(
            (
                ("nonlinear.py", "import argparse\n", "import argparse\nimport tyro\n"),
                ("nonlinear.py", "<course main>", _TYRO_MAIN),
            ),
            ("end_to_end",),
            methods=("default", "qr"),
        ),
        True,
        (
            ("nonlinear.py (script)", "--method qr", "tyro.cli(...) was answered"),
            ("nonlinear.py (script)", "--method default", "shape"),
        ),
    ),
    "data_option": RuleVariant(
        "R1",
        Variant(
            (
                (
                    "linear.py",
                    'parser.add_argument("data", default="../data/2d_linear.npz")',
                    'parser.add_argument("--path", default="../data/2d_linear.npz")',
                ),
                ("linear.py", "np.load(args.data)", "np.load(args.path)"),
            ),
            ("end_to_end",),
        ),
        True,
        (("linear.py (script)", "--method default", "shape"),),
    ),
    "densifying_qr_colamd": RuleVariant(
        "R5",
        Variant(
            (
                (
                    "solvers.py",
                    "def solve_qr_colamd(A, b):\n",
                    "def solve_qr_colamd(A, b):\n    np.linalg.cond((A @ A.T).toarray())\n",
                ),
            ),
            ("solvers",),
            methods=("qr_colamd",),
        ),
        False,
        (
            (
                "solvers.solve",
                "solve(A, b, 'qr_colamd')",
                "over the memory limit (--memory-limit) at solvers.py:42 in solve_qr_colamd: "
                "`np.linalg.cond((A @ A.T).toarray())` densifies a sparse matrix",
            ),
        ),
        memory_limit=0.6,
    ),
    "spinning_pinv": RuleVariant(
        "R5",
        Variant(
            (
                (
                    "solvers.py",
                    "def solve_pinv(A, b):\n",
                    "def solve_pinv(A, b):\n    while A is not None:\n        pass\n",
                ),
            ),
            ("solvers",),
            methods=("pinv", "default"),
        ),
        False,
        (
            (
                "solvers.solve_pinv",
                "small general systems",
                "over the time limit (--timeout) at solvers.py:18 in solve_pinv: "
                "`while A is not None:`",
            ),
        ),
        timeout=3.0,
    ),
}
"""One generated variant per rule of docs/homework-rules.md (the issue's list), by name."""
