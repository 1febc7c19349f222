"""The figure of ``certify --report``: the estimate and the certified point's refinement."""

from __future__ import annotations

from pathlib import Path

from .run import CertifyReport


def trajectories_figure(report: CertifyReport, path: Path) -> Path:
    """``path`` (PNG): both trajectories over each other (in the estimate's gauge), their
    landmarks, and the verdict with ``lambda_min`` against ``-eta`` in the title."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    est_poses, est_landmarks = report.values
    ref = report.refined
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(
        est_poses[:, 0], est_poses[:, 1], lw=0.8, label=f"estimate, chi2 {report.chi2_estimate:.6g}"
    )
    ax.plot(
        ref.poses[:, 0],
        ref.poses[:, 1],
        lw=0.8,
        ls="--",
        label=f"certified point refined, chi2 {report.chi2_refined:.6g}",
    )
    if len(est_landmarks):
        ax.scatter(
            est_landmarks[:, 0], est_landmarks[:, 1], s=6, marker="x", label="landmarks (estimate)"
        )
        ax.scatter(
            ref.landmarks[:, 0], ref.landmarks[:, 1], s=6, marker="+", label="landmarks (refined)"
        )
    c = report.final_certificate
    ax.set_title(
        f"{report.problem}: {report.verdict} (lambda_min {c.lambda_min:.3g}, -eta {-c.eta:.2g})",
        fontsize=9,
    )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
