"""``certify``'s report as text (what the command prints) and as JSON (``--json``)."""

from __future__ import annotations

from typing import Any

from .certificate import Certificate
from .run import CertifyReport

SCHEMA = "slam-xcheck.certify/1"
"""``schema`` of the JSON document."""


def _certificate_line(c: Certificate, *, rank: bool = True) -> str:
    parts = ", ".join(f"{k} {v:.2g}" for k, v in c.eta_parts.items())
    verdict = "certified" if c.certified else "NOT certified"
    return (f"rank {c.rank}: " if rank else "") + (
        f"lambda_min(S) = {c.lambda_min:.6g} against -eta = {-c.eta:.3g} "
        f"({parts}; eigensolver residual {c.residual:.2g}) -> {verdict}; relaxed cost "
        f"{c.cost:.10g}"
        + (
            f", no point of its size below it by more than {c.eta * c.scale:.2g}"
            if c.certified
            else ""
        )
    )


def verdict_line(report: CertifyReport) -> str:
    """The last line: the verdict and what it means for the estimate's chi2."""
    est, ref = report.chi2_estimate, report.chi2_refined
    if report.verdict == "globally optimal":
        return (
            f"globally optimal: certified, and the estimate (chi2 {est:.10g}) is the certified "
            f"point refined in chi2 ({ref:.10g}) by the agreement rule"
        )
    if report.verdict == "certified":
        return (
            f"certified: the relaxed point of the estimate's basin is the relaxation's global "
            f"optimum; refined in chi2 it gives {ref:.10g}, not below the estimate's {est:.10g}"
        )
    found = (
        f"a lower chi2 was found: {ref:.10g} against the estimate's {est:.10g}"
        if report.lower_found
        else f"no lower chi2 found (refined {ref:.10g}, estimate {est:.10g})"
    )
    if report.verdict == "not optimal":
        return f"not optimal: the certified optimum is elsewhere; {found}"
    return f"not certified: {found}"


def pretty_str(report: CertifyReport, *, verbose: bool = False) -> str:
    """The report as text."""
    st = report.stationary
    lines = [
        f"{report.problem}: {report.n_poses} poses, {report.n_landmarks} landmarks; estimate "
        f"{report.estimate}; chi2 convention {report.convention}",
        f"  relaxed cost at the estimate's stationary point: {st.cost:.10g} "
        f"({st.steps} Newton steps, ||S U|| = {st.gradient:.2g})",
        "  " + _certificate_line(report.certificate),
    ]
    if report.escape is not None:
        for rung in report.escape.rungs:
            lines.append(
                f"  escape to rank {rung.rank}: relaxed cost {rung.start_cost:.10g} -> "
                f"{rung.stationary.cost:.10g} ({rung.stationary.steps} steps); "
                + _certificate_line(rung.certificate, rank=False)
            )
        lines.append("  rounded to rank 1: " + _certificate_line(report.escape.certificate))
    lines.append(
        f"  refined in chi2 (native LM, {report.refined.iterations} iterations): "
        f"{report.chi2_refined:.10g}; estimate {report.chi2_estimate:.10g}"
    )
    lines.append(f"  the estimate against the refined certified point ({report.rule.verdict}):")
    lines += ["  " + row for row in report.rule.table()]
    lines += [f"  note: {n}" for n in report.notes]
    if verbose:
        lines.append("  " + timing_line(report))
    lines.append(verdict_line(report))
    return "\n".join(lines)


def timing_line(report: CertifyReport) -> str:
    """Seconds per phase, and against one native Gauss-Newton solve when measured."""
    t = report.timings
    cert = t.get("descent", 0.0) + t.get("certificate", 0.0)
    text = (
        f"seconds: certification {cert:.3f} (descent {t.get('descent', 0.0):.3f}, test and "
        f"eigenvalue {t.get('certificate', 0.0):.3f}), escape {t.get('escape', 0.0):.3f}, "
        f"refinement {t.get('refinement', 0.0):.3f}, total {t.get('total', 0.0):.3f}"
    )
    gn = t.get("gauss_newton")
    if gn:
        text += (
            f"; one native Gauss-Newton solve {gn:.3f}: certification {cert / gn:.2f}x, "
            f"escape {t.get('escape', 0.0) / gn:.2f}x"
        )
    return text


def to_json_dict(report: CertifyReport) -> dict[str, Any]:
    """The ``--json`` document (without ``schema``)."""
    esc = report.escape
    return {
        "problem": report.problem,
        "estimate": report.estimate,
        "convention": report.convention,
        "n_poses": report.n_poses,
        "n_landmarks": report.n_landmarks,
        "verdict": report.verdict,
        "lambda_min": report.certificate.lambda_min,
        "eta": report.certificate.eta,
        "chi2_estimate": report.chi2_estimate,
        "chi2_certified": report.chi2_refined,
        "lower_found": report.lower_found,
        "certificate": report.certificate.to_json_dict(),
        "relaxed_stationary": {
            "cost": report.stationary.cost,
            "steps": report.stationary.steps,
            "gradient": report.stationary.gradient,
            "converged": report.stationary.converged,
        },
        "escape": None
        if esc is None
        else {
            "rungs": [
                {
                    "rank": r.rank,
                    "start_cost": r.start_cost,
                    "cost": r.stationary.cost,
                    "steps": r.stationary.steps,
                    "certificate": r.certificate.to_json_dict(),
                }
                for r in esc.rungs
            ],
            "rounded_cost": esc.rounded.cost,
            "certificate": esc.certificate.to_json_dict(),
            "budget_hit": esc.budget_hit,
        },
        "refinement": {
            "iterations": report.refined.iterations,
            "converged": report.refined.converged,
        },
        "rule": report.rule.to_json_dict(),
        "seconds": dict(report.timings),
        "notes": list(report.notes),
    }
