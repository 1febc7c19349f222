"""Gradescope autograder output: ``results.json`` from a report card, points from weights.

One Gradescope test per card line::

    {"name": "linear.create_linear_system: odometry blocks [sim_linear]",
     "score": 7.5, "max_score": 7.5, "output": "detail, then the diagnosis",
     "visibility": "visible"}

A weights file (TOML or JSON) maps check groups to points, ``linear = 30``; each group's
points are shared equally by its lines, a failed or skipped line scoring 0. Without one
every line is worth 1 point. A line's group is its ``group`` field when the card has one,
else read from its function (`line_group`).

Reference: Gradescope's autograder specification, "Output format" (``results.json`` with
``score``, ``output``, ``tests[].name/score/max_score/output/visibility``).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import CompareError
from .check import CHECK_GROUPS

VISIBILITY = "visible"
"""Visibility of every test and of the whole result (students see what failed)."""


class WeightsError(CompareError, ValueError):
    """A weights file that cannot be used (one line)."""


def load_weights(path: str | Path) -> dict[str, float]:
    """Points per check group from a ``.toml`` or ``.json`` file: ``{group: points}``.

    Raises
    ------
    WeightsError
        Unreadable file, unknown group, a negative or non-numeric value.
    """
    path = Path(path)
    try:
        text = path.read_text()
        raw = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except OSError as exc:
        raise WeightsError(f"{path}: {exc.strerror or exc}") from None
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise WeightsError(
            f"{path}: not valid {path.suffix.lstrip('.') or 'JSON'}: {exc}"
        ) from None
    if not isinstance(raw, dict):
        raise WeightsError(f"{path}: expected a table of group = points")
    weights: dict[str, float] = {}
    for group, points in raw.items():
        if group not in CHECK_GROUPS:
            raise WeightsError(
                f"{path}: unknown check group {group!r}; known: {', '.join(CHECK_GROUPS)}"
            )
        if isinstance(points, bool) or not isinstance(points, (int, float)):
            raise WeightsError(f"{path}: {group} = {points!r} is not a number of points")
        if not math.isfinite(points) or points < 0:
            raise WeightsError(f"{path}: {group} = {points!r}: points must be >= 0")
        weights[group] = float(points)
    return weights


def line_group(line: Mapping[str, Any]) -> str:
    """The check group of a card line (JSON form): its ``group`` field, else by function:
    ``X.py (script)`` end_to_end; ``X.py`` and ``utils.*`` isolation; ``linear.*``,
    ``solvers.*``, ``nonlinear.*`` their module's group."""
    group = line.get("group")
    if isinstance(group, str) and group:
        return group
    function = str(line.get("function", ""))
    if function.endswith("(script)"):
        return "end_to_end"
    if function.endswith(".py") or function.startswith("utils."):
        return "isolation"
    module = function.split(".", 1)[0]
    return module if module in ("linear", "solvers", "nonlinear") else "isolation"


def _line_points(card: Mapping[str, Any], weights: Mapping[str, float] | None) -> list[float]:
    lines = list(card.get("lines", []))
    if weights is None:
        return [1.0] * len(lines)
    groups = [line_group(ln) for ln in lines]
    sizes = {g: groups.count(g) for g in set(groups)}
    return [weights.get(g, 0.0) / sizes[g] for g in groups]


def card_score(
    card: Mapping[str, Any], weights: Mapping[str, float] | None = None
) -> tuple[float, float]:
    """(points, maximum) of a card (JSON form) under ``weights``."""
    points = _line_points(card, weights)
    score = sum(
        p for p, ln in zip(points, card.get("lines", []), strict=True) if ln["verdict"] == "pass"
    )
    return score, sum(points)


def results_json(
    card: Mapping[str, Any], weights: Mapping[str, float] | None = None
) -> dict[str, Any]:
    """Gradescope's ``results.json`` document for a card (JSON form)."""
    tests = []
    for ln, points in zip(card.get("lines", []), _line_points(card, weights), strict=True):
        name = f"{ln['function']}: {ln['check']}" + (f" [{ln['dataset']}]" if ln["dataset"] else "")
        output = "\n".join([f"{ln['verdict'].upper()}: {ln['detail']}", *ln["diagnosis"]])
        tests.append(
            {
                "name": name,
                "score": points if ln["verdict"] == "pass" else 0.0,
                "max_score": points,
                "output": output,
                "visibility": VISIBILITY,
            }
        )
    score, maximum = card_score(card, weights)
    counts = card.get("counts", {})
    summary = (
        f"{counts.get('pass', 0)} passed, {counts.get('fail', 0)} failed, "
        f"{counts.get('skip', 0)} skipped; {score:g} / {maximum:g} points"
    )
    notes = [str(n) for n in card.get("notes", [])]
    document: dict[str, Any] = {
        "score": score,
        "output": "\n".join([summary, *notes]),
        "visibility": VISIBILITY,
        "tests": tests,
    }
    seconds = card.get("seconds")
    if isinstance(seconds, (int, float)) and math.isfinite(seconds):
        document["execution_time"] = round(float(seconds), 3)
    return document


def error_results(message: str) -> dict[str, Any]:
    """``results.json`` for a submission that could not be checked: score 0 and why."""
    return {"score": 0.0, "output": message, "visibility": VISIBILITY, "tests": []}
