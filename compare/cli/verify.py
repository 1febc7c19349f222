"""``slam-xcheck verify``: judge someone else's estimate against GTSAM's optimum.

::

    slam-xcheck verify PROBLEM ESTIMATE [--format g2o|toro|isam|gtsam] [--ignore-tags T ...]
                       [--estimate-format g2o|tum|poses|npz] [--match id|order]
                       [--convention gtsam|g2o] [--align pose0|se2|none] [--initial file|chordal]
                       [--model linear|bearing_range] [--prior unit|odom]
                       [--ground-truth [FILE]] [--delta N] [--json FILE] [--report DIR]
                       [--certify]

PROBLEM is anything ``solve`` reads; ESTIMATE a pose-graph estimate (g2o vertices, TUM,
``id x y theta``, npz: `native.io.estimates`) or a course state (``x`` in .npz/.npy/.csv,
or ``traj`` and ``landmarks`` in .npz: `native.io.course_state`). Prints the report
(`compare.verify.report.VerifyReport.pretty_str`) and exits 0 when the verdict is optimal,
1 when it is stationary elsewhere or not converged, 2 for bad input (one line naming the
first offending id or line; nothing is written).

``--certify`` adds the certificate of the estimate (`compare.certify`: is it the global
optimum?) and exits 0 only when the estimate is optimal and certified globally optimal.

``--json FILE`` writes ``{"schema": "slam-xcheck.verify/1", ...VerifyReport.to_json_dict()}``;
``--report DIR`` a folder with ``verify.txt`` (the printed report) and ``verify.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from native.schema.dataset import Dataset
    from native.schema.pose_graph import PoseGraph

    from ..certify.run import CertifyReport
    from ..verify import VerifyOptions

from . import EXIT_DISAGREE, EXIT_OK, UsageError, choices, estimate_options

EXIT_HELP = (
    "exit codes: 0 optimal (with --certify: and globally optimal), 1 stationary elsewhere, "
    "not converged (or not certified), 2 bad input"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``slam-xcheck verify``."""
    parser.epilog = f"{EXIT_HELP}; 3 internal error, 130 interrupted"
    parser.add_argument("problem", type=Path, help="the problem: course .npz or a pose-graph file")
    parser.add_argument("estimate", type=Path, help="the estimate to judge")
    parser.add_argument("--format", choices=choices.FORMATS, help="problem format (as for solve)")
    parser.add_argument("--ignore-tags", nargs="+", default=(), metavar="T", help="tags to skip")
    parser.add_argument(
        "--estimate-format",
        choices=choices.ESTIMATE_FORMATS,
        help="estimate format (default: from the suffix or its lines)",
    )
    parser.add_argument(
        "--match",
        choices=("id", "order"),
        default="id",
        help="pair estimate poses with the problem's by id (TUM: timestamp) or by order",
    )
    parser.add_argument(
        "--convention",
        choices=choices.CONVENTIONS,
        default="gtsam",
        help="relative-pose residual to judge in: GTSAM's Logmap or g2o's (x, y, theta)",
    )
    parser.add_argument(
        "--align",
        choices=choices.ALIGNS,
        default="pose0",
        help="gauge of the differences: pose 0 on the optimum's, SE(2) Umeyama, or none",
    )
    parser.add_argument(
        "--initial",
        choices=choices.INITIALS,
        default="file",
        help="start of the optimum: the problem's vertices, or chordal initialization",
    )
    parser.add_argument(
        "--model", choices=choices.MODELS, help="course model (default: from the file)"
    )
    parser.add_argument(
        "--prior", choices=("unit", "odom"), default="unit", help="course prior weight on pose 0"
    )
    estimate_options.add_ground_truth_arguments(parser)
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the report as JSON")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write a report folder")
    parser.add_argument(
        "--certify",
        action="store_true",
        help="also certify the estimate: is it the global optimum? (docs/certificate.md)",
    )


def run(args: argparse.Namespace) -> int:
    """Read, verify, print; exit 0 for optimal, 1 otherwise."""
    from ..verify import VerifyOptions, verify_files
    from ..verify.output import check_output_path
    from ..verify.progress import Progress
    from .output import finite, report_folder, with_schema, write_json

    check_output_path(args.json, "--json")
    if args.report is not None and args.report.exists() and not args.report.is_dir():
        raise UsageError(f"--report {args.report}: it is a file, not a folder")
    options = VerifyOptions(
        format=args.format,
        ignore_tags=tuple(args.ignore_tags),
        convention=args.convention,
        estimate_format=args.estimate_format,
        match=args.match,
        align=args.align,
        initial=args.initial,
        model=args.model,
        prior=args.prior,
        ground_truth=args.ground_truth,
        delta=args.delta,
    )
    from ..verify.options import load_problem

    progress = Progress()
    with progress.phase(f"reading {args.problem}"):
        problem = load_problem(args.problem, options)
    report = verify_files(problem, args.estimate, options, progress=progress)
    text = report.pretty_str()
    document = report.to_json_dict()
    certified, certificate = True, None
    if args.certify:
        text, certified, certificate = _with_certificate(problem, args, options, text, document)
    print(text)
    if args.json is not None:
        write_json(args.json, "verify", document)
        print(f"wrote {args.json}")
    if args.report is not None:
        with report_folder(args.report) as folder:
            (folder / "verify.txt").write_text(text + "\n", encoding="utf-8")
            if certificate is not None:
                from ..certify.figures import trajectories_figure

                trajectories_figure(certificate, folder / "certify.png")
            body = json.dumps(finite(with_schema("verify", document)), indent=2, allow_nan=False)
            (folder / "verify.json").write_text(body + "\n", encoding="utf-8")
        print(f"wrote {args.report}")
    return EXIT_OK if report.optimal and certified else EXIT_DISAGREE


def _with_certificate(
    problem: PoseGraph | Dataset,
    args: argparse.Namespace,
    options: VerifyOptions,
    text: str,
    document: dict[str, Any],
) -> tuple[str, bool, CertifyReport | None]:
    """``--certify``: the certificate's report after verify's, and in the JSON."""
    from ..certify.files import certify_for_verify
    from ..certify.report import pretty_str, to_json_dict

    cert = certify_for_verify(problem, args.estimate, options)
    if isinstance(cert, str):
        document["certificate"] = {"verdict": "globally optimal", "reason": cert}
        return f"{text}\ncertificate: {cert}", True, None
    document["certificate"] = to_json_dict(cert)
    return f"{text}\ncertificate:\n{pretty_str(cert)}", cert.exit_code == 0, cert
