"""Keep checking past a ``NameError``: supply the script global a function reaches for.

A course file is a script whose ``__main__`` block defines ``odom``, ``sigma_landmark``,
``n_poses``, ... A function that reads one of those instead of its argument raises
``NameError`` when called on its own, and every check of it would be lost. `ScriptGlobals`
reports that once, as one failed line, and repeats the call with the global put into the
function's module (the value the script would have given it, from the dataset being
checked), so that the function's math is still judged; the checks that ran so are marked
"with `name` supplied".
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from native.schema.dataset import Dataset

from ..card import CheckLine
from ..sandbox.runner import CallOutcome, Worker

NAME_ERROR = re.compile(r"NameError: name '(\w+)' is not defined")

MAX_SUPPLIED = 4
"""Globals supplied to one call at most (each missing name costs one repeated call)."""


def script_values(d: Dataset) -> dict[str, Any]:
    """What the course's scripts' ``__main__`` blocks define, by name, for dataset ``d``."""
    return {
        "odom": np.array(d.odom),
        "odoms": np.array(d.odom),
        "observations": np.array(d.observations),
        "sigma_odom": np.array(d.sigma_odom),
        "sigma_landmark": np.array(d.sigma_landmark),
        "sigma_observation": np.array(d.sigma_landmark),
        "n_poses": d.n_poses,
        "n_landmarks": d.n_landmarks,
        "n_odom": d.n_odometry,
        "n_obs": d.n_observations,
        "gt_traj": np.array(d.gt_traj),
        "gt_landmarks": np.array(d.gt_landmarks),
    }


def missing_name(outcome: CallOutcome) -> str | None:
    """The undefined name of a failed call's ``NameError``, if that is how it failed."""
    if outcome.ok or not outcome.error:
        return None
    match = NAME_ERROR.search(outcome.error)
    return match.group(1) if match else None


def supplied_label(names: tuple[str, ...]) -> str:
    """`` (with `odom` supplied)``, for a check's name."""
    return f" (with {', '.join(f'`{n}`' for n in names)} supplied)" if names else ""


@dataclass
class ScriptGlobals:
    """Calls that supply missing script globals, and the one failure line per global."""

    reported: dict[tuple[str, str], CheckLine] = field(default_factory=dict)
    """(function, name) -> the failure line reporting it."""

    def call(
        self, worker: Worker, dataset: Dataset, module: str, function: str, *args: Any, **kw: Any
    ) -> tuple[CallOutcome, tuple[str, ...]]:
        """``worker.call(module, function, *args, **kw)``, repeated with each script global
        it reaches for supplied from ``dataset``; returns the outcome and the names
        supplied."""
        return self._retry(
            dataset,
            f"{module}.{function}",
            lambda supply: worker.call(module, function, *args, supply=supply, **kw),
        )

    def gauss_newton(
        self, worker: Worker, dataset: Dataset, *args: Any, **kw: Any
    ) -> tuple[CallOutcome, tuple[str, ...]]:
        """`runner.Worker.gauss_newton` likewise (globals go into ``nonlinear``)."""
        return self._retry(
            dataset,
            "nonlinear.py (script)",
            lambda supply: worker.gauss_newton(*args, supply=supply, **kw),
        )

    def _retry(self, dataset: Dataset, function: str, run) -> tuple[CallOutcome, tuple[str, ...]]:
        values = script_values(dataset)
        supply: dict[str, Any] = {}
        out = run(None)
        while (name := missing_name(out)) in values and name not in supply:
            if len(supply) >= MAX_SUPPLIED:
                break
            self._report(function, name, out, dataset.name)
            supply[name] = values[name]
            out = run(supply)
        return out, tuple(supply)

    def _report(self, function: str, name: str, out: CallOutcome, dataset: str) -> None:
        where = f" at {out.where}" if out.where else ""
        owner = out.where.rsplit(" in ", 1)[-1] if out.where else function
        module = function.split(".", 1)[0]
        key = (f"{module}.{owner}" if "." not in owner else owner, name)
        if key in self.reported:
            return
        self.reported[key] = CheckLine(
            key[0],
            "runs without the script's globals",
            "fail",
            dataset,
            f"{out.error}{where}",
            (
                f"reads the global '{name}' that only the script's __main__ block defines "
                "(NameError when the function is called on its own: use the argument); its "
                f"checks were repeated with `{name}` supplied",
            ),
            category="isolation",
        )

    def lines(self) -> list[CheckLine]:
        """The failure lines, one per (function, global)."""
        return list(self.reported.values())


def mark(lines: list[CheckLine] | tuple[CheckLine, ...], names: tuple[str, ...]) -> list[CheckLine]:
    """``lines`` with their check names marked as run with ``names`` supplied."""
    if not names:
        return list(lines)
    return [replace(ln, check=ln.check + supplied_label(names)) for ln in lines]
