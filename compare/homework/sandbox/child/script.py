"""Run a student's course file as the script it is (``python nonlinear.py ...``), headless.

`run_script` executes ``linear.py`` or ``nonlinear.py`` as ``__main__`` (`runpy.run_path`)
the way a student runs it, and captures the final state their own pipeline produced:

* **arguments**: their ``argparse`` parser is asked what it wants (`argv_for`): the data
  file goes to the first positional argument or to an option named like ``--data``,
  ``--path``, ``--file``; the method to an option or positional named like ``--method``
  (its ``choices`` are reported, so the grader can tell which course methods the script
  offers and which are the student's own);
* **hard-coded data paths**: ``np.load`` of any other ``.npz`` (``../data/2d_linear.npz``)
  reads the dataset being checked instead, and says so;
* **interaction**: ``input()`` returns an empty line, ``plt.show`` is a no-op (the worker's
  `_prepare`);
* **the final state**: every call of a function of the student's ``utils.py`` or
  ``solvers.py`` whose name contains ``plot`` (the course's
  ``plot_traj_and_landmarks(traj, landmarks, gt_traj, gt_landmarks)``) keeps its first two
  arguments (`_Capture` wraps them before the script imports them); the last such call
  whose arguments have the dataset's shapes is the state. Without one, the script's
  module-level ``x`` (or ``traj``, ``landmarks``) is;
* **what ``solve`` returned**: the shapes of the first value of each ``solve`` call, so
  that a state that went wrong can be traced to an (N, 1) step.

Imports only the standard library and numpy: the worker loads it before any student code.
"""

from __future__ import annotations

import argparse
import builtins
import dataclasses
import functools
import importlib
import inspect
import os
import runpy
import sys
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, ModuleType
from typing import Any

import numpy as np

DATA_WORDS: tuple[str, ...] = ("data", "path", "file", "npz", "dataset", "input")
"""Words of an argument's name that make it the data file."""

METHOD_WORDS: tuple[str, ...] = ("method", "solver")
"""Words of an argument's name that make it the solver method."""

PLOT_WORD = "plot"
"""A student function whose name contains this is the course's plotting helper."""

HELPER_MODULES: tuple[str, ...] = ("utils", "solvers")
"""The student's modules a script imports its plotting helper and ``solve`` from."""

MAX_SHAPES = 20
"""``solve`` return shapes kept per run."""


@dataclass
class ScriptRun:
    """What one run of a student's script did."""

    argv: list[str] = field(default_factory=list)
    """The arguments the script's parser was given (after the script's name)."""
    method_choices: list[str] | None = None
    """``choices`` of the script's method argument; None when it has none or no method
    argument at all."""
    has_method: bool = False
    """The script's parser has a method argument."""
    many_methods: bool = False
    """Its method argument takes several methods at once (``nargs='+'``, a list field)."""
    notes: list[str] = field(default_factory=list)
    """What was done for the script (a hard-coded path redirected, ``input()`` answered)."""
    captures: list[tuple[str, np.ndarray, np.ndarray]] = field(default_factory=list)
    """``(where, traj, landmarks)`` of each plotting call, in call order."""
    solve_shapes: list[list[int]] = field(default_factory=list)
    """Shape of the first returned value of each ``solve`` call (at most 20 kept)."""
    calls: dict[str, None] = field(default_factory=dict)
    """``module.function`` of every student function the script called, in first-call
    order (as `trace.CallTrace` names them)."""


Methods = str | list[str] | None
"""One method, several (for a method argument that takes several), or None (the
script's own default)."""


def argv_for(parser: argparse.ArgumentParser, data: str, method: Methods) -> list[str]:
    """The command line that gives ``parser`` the data file and the method(s)."""
    argv: list[str] = []
    data_given = False
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
            continue
        name = (action.dest or "").lower()
        if any(w in name for w in METHOD_WORDS):
            if isinstance(method, list):
                many = action.nargs in ("+", "*")
                argv += [*action.option_strings[-1:], *(method if many else method[:1])]
                continue
            value = method
        elif any(w in name for w in DATA_WORDS) or (not action.option_strings and not data_given):
            value = data
        elif action.required or (not action.option_strings and action.nargs not in ("?", "*")):
            value = str(action.choices[0]) if action.choices else None  # type: ignore[index]
        else:
            continue
        if value is None or action.nargs == 0:
            continue
        data_given = data_given or value == data
        argv += [action.option_strings[-1], value] if action.option_strings else [value]
    return argv


def _method_action(parser: argparse.ArgumentParser) -> argparse.Action | None:
    for action in parser._actions:
        if any(w in (action.dest or "").lower() for w in METHOD_WORDS):
            return action
    return None


def _literal_choices(annotation: Any) -> list[str] | None:
    """The values of a ``Literal[...]`` (or ``list[Literal[...]]``) annotation, else None."""
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) is typing.Literal:
        return [str(a) for a in args]
    for arg in args:
        found = _literal_choices(arg)
        if found is not None:
            return found
    return None


def tyro_module(run: ScriptRun, data: str, method: Methods) -> ModuleType:
    """A ``tyro`` whose ``cli(Args)`` builds the script's config dataclass with the data
    file and the method (for a machine without tyro: the course's newer scripts parse
    their arguments with ``tyro.cli`` of a dataclass ``Args(data, method)``)."""

    def cli(cls: Any, *args: Any, **kwargs: Any) -> Any:
        run.notes.append(
            "tyro is not installed: tyro.cli(...) was answered with the data file and the method"
        )
        values: dict[str, Any] = {}
        hints = typing.get_type_hints(cls) if dataclasses.is_dataclass(cls) else {}
        for f in dataclasses.fields(cls) if dataclasses.is_dataclass(cls) else ():
            name = f.name.lower()
            if any(w in name for w in METHOD_WORDS):
                run.has_method = True
                run.method_choices = _literal_choices(hints.get(f.name))
                listed = typing.get_origin(hints.get(f.name)) in (list, tuple)
                run.many_methods = listed
                if method is not None:
                    chosen = method if isinstance(method, list) else [method]
                    values[f.name] = chosen if listed else chosen[0]
                    run.argv += [f"--{f.name}", *chosen]
            elif any(w in name for w in DATA_WORDS):
                values[f.name] = data
                run.argv += [f"--{f.name}", data]
        return cls(**values)

    module = ModuleType("tyro")
    module.cli = cli  # type: ignore[attr-defined]
    return module


def _stood_in(name: str) -> bool:
    """Whether module ``name`` is not installed (absent, or only the worker's stand-in,
    `standins.StandInFinder`, would supply it)."""
    module = sys.modules.get(name)
    if module is not None:
        return "StandIn" in type(module).__name__
    for finder in sys.meta_path:  # not importlib.util.find_spec: the stand-in records use
        if "StandIn" in type(finder).__name__ or not hasattr(finder, "find_spec"):
            continue
        try:
            if finder.find_spec(name, None) is not None:
                return False
        except (ImportError, ValueError):
            continue
    return True


class _Patches:
    """``argparse``, ``input`` and ``np.load`` as a headless run of the script needs them."""

    def __init__(self, run: ScriptRun, data: str, method: Methods) -> None:
        self.run, self.data, self.method = run, data, method
        self.saved: dict[str, Any] = {}

    def __enter__(self) -> _Patches:
        patches = self
        original_parse = argparse.ArgumentParser.parse_known_args
        original_load = np.load

        def parse_known_args(parser, args=None, namespace=None):
            if args is None:
                args = argv_for(parser, patches.data, patches.method)
                action = _method_action(parser)
                patches.run.argv = list(args)
                patches.run.has_method = action is not None
                patches.run.many_methods = action is not None and action.nargs in ("+", "*")
                if action is not None and action.choices is not None:
                    patches.run.method_choices = [str(c) for c in action.choices]
            return original_parse(parser, args, namespace)

        def answer_input(prompt: object = "") -> str:
            if "input() was answered with an empty line" not in patches.run.notes:
                patches.run.notes.append("input() was answered with an empty line")
            return ""

        def load(file: Any, *args: Any, **kwargs: Any) -> Any:
            path = str(file) if isinstance(file, (str, os.PathLike)) else ""
            if path.endswith(".npz") and os.path.abspath(path) != os.path.abspath(patches.data):
                note = f"the hard-coded data path {path!r} was read as the dataset"
                if note not in patches.run.notes:
                    patches.run.notes.append(note)
                file = patches.data
            return original_load(file, *args, **kwargs)

        self.saved = {"parse": original_parse, "input": builtins.input, "load": original_load}
        self.saved["tyro"] = sys.modules.get("tyro")
        if _stood_in("tyro"):
            sys.modules["tyro"] = tyro_module(self.run, self.data, self.method)
        argparse.ArgumentParser.parse_known_args = parse_known_args  # type: ignore[method-assign]
        builtins.input = answer_input
        np.load = load
        return self

    def __exit__(self, *exc: Any) -> None:
        argparse.ArgumentParser.parse_known_args = self.saved["parse"]  # type: ignore[method-assign]
        builtins.input = self.saved["input"]
        np.load = self.saved["load"]
        if self.saved["tyro"] is None:
            sys.modules.pop("tyro", None)
        else:
            sys.modules["tyro"] = self.saved["tyro"]


class _Capture:
    """Wrappers put into the student's already imported modules (so that the script's
    ``from utils import *`` binds them): every function whose name contains ``plot``
    keeps its first two arguments, ``solve`` the shape of its first returned value. A
    ``sys.settrace`` hook (call events only) records the student functions called until
    the first ``solve`` returns (the first iteration's calls; every later one repeats
    them), so that the rest of the run goes at full speed."""

    def __init__(self, run: ScriptRun, student_dir: str, modules: list[ModuleType]) -> None:
        self.run = run
        self.prefix = student_dir.rstrip(os.sep) + os.sep
        self.modules = modules
        self.previous: Any = None
        self.seen: set[Any] = set()
        self.tracing = False

    def _hook(self, frame: FrameType, event: str, arg: Any) -> None:
        code = frame.f_code
        if event != "call" or code in self.seen:
            return None
        self.seen.add(code)
        if code.co_filename.startswith(self.prefix):
            qualname = getattr(code, "co_qualname", code.co_name)
            if "<" not in qualname:
                stem = os.path.splitext(code.co_filename[len(self.prefix) :])[0]
                self.run.calls.setdefault(f"{stem.replace(os.sep, '.')}.{qualname}", None)
        return None

    def _plot(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def plot(*args: Any, **kwargs: Any) -> Any:
            if len(args) >= 2:
                try:
                    traj, landmarks = (np.array(a, dtype=float) for a in args[:2])
                except (TypeError, ValueError):
                    pass
                else:
                    caller = sys._getframe(1)
                    where = f"{fn.__name__}(...) at {self._where(caller)}"
                    self.run.captures.append((where, traj, landmarks))
            return fn(*args, **kwargs)

        return plot

    def _solve(self, fn: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(fn)
        def solve(*args: Any, **kwargs: Any) -> Any:
            value = fn(*args, **kwargs)
            self.stop_tracing()
            if len(self.run.solve_shapes) < MAX_SHAPES and isinstance(value, tuple) and value:
                self.run.solve_shapes.append(list(np.shape(value[0])))
            return value

        return solve

    def _where(self, frame: FrameType | None) -> str:
        if frame is None:
            return "?"
        filename = frame.f_code.co_filename
        name = filename[len(self.prefix) :] if filename.startswith(self.prefix) else filename
        return f"{name}:{frame.f_lineno}"

    def stop_tracing(self) -> None:
        """Stop recording calls (idempotent)."""
        if self.tracing:
            sys.settrace(self.previous)
            self.tracing = False

    def __enter__(self) -> _Capture:
        for module in self.modules:
            for name, value in list(vars(module).items()):
                if not inspect.isfunction(value) or value.__module__ != module.__name__:
                    continue
                if PLOT_WORD in name.lower():
                    setattr(module, name, self._plot(value))
                elif name == "solve":
                    setattr(module, name, self._solve(value))
        self.previous = sys.gettrace()
        sys.settrace(self._hook)
        self.tracing = True
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop_tracing()


def _import(name: str) -> ModuleType | None:
    """The student's module ``name`` (imported now, so that its functions can be wrapped
    before the script imports them), or None when it cannot be imported."""
    try:
        return importlib.import_module(name)
    except Exception:  # the script's own import will fail and say why
        return None


def run_script(
    run: ScriptRun, student_dir: Path, module: str, data: str, method: Methods
) -> dict[str, Any]:
    """Run ``module``.py of ``student_dir`` as ``__main__`` on the data file ``data`` with
    ``method`` (None: the script's own default), recording into ``run``; returns the
    script's module globals. An exception of the script propagates (``SystemExit(0)`` and
    ``SystemExit(None)`` are a normal end); ``run`` then holds what happened before it."""
    path = student_dir / f"{module}.py"
    saved_argv = sys.argv
    sys.argv = [str(path), data]
    namespace: dict[str, Any] = {}
    helpers = [_import(name) for name in HELPER_MODULES if name != module]
    capture = _Capture(run, str(student_dir), [m for m in helpers if m is not None])
    try:
        with _Patches(run, data, method), capture:
            namespace = runpy.run_path(str(path), run_name="__main__")
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise
    finally:
        sys.argv = saved_argv
    return namespace


def final_state(
    run: ScriptRun, namespace: dict[str, Any], n_poses: int, n_landmarks: int
) -> tuple[np.ndarray | None, str]:
    """The state the script ended with, shape (2·n_poses + 2·n_landmarks,), and how it was
    found; ``(None, why)`` when it cannot be told."""
    want = ((n_poses, 2), (n_landmarks, 2))
    for where, traj, landmarks in reversed(run.captures):
        if (traj.shape, landmarks.shape) == want:
            return np.concatenate([traj.reshape(-1), landmarks.reshape(-1)]), where
    if run.captures:
        where, traj, landmarks = run.captures[-1]
        return None, (
            f"{where} was given traj {traj.shape} and landmarks {landmarks.shape}; "
            f"the dataset has {want[0]} and {want[1]}"
        )
    n = 2 * (n_poses + n_landmarks)
    x = namespace.get("x")
    try:
        arr = np.array(x, dtype=float)
    except (TypeError, ValueError):
        arr = np.zeros(0)
    if arr.size == n:
        return arr.reshape(-1), "the script's final x"
    try:
        traj = np.array(namespace.get("traj"), dtype=float)
        landmarks = np.array(namespace.get("landmarks"), dtype=float)
    except (TypeError, ValueError):
        return None, "the script plotted nothing and left no x, traj, landmarks"
    if (traj.shape, landmarks.shape) == want:
        return np.concatenate([traj.reshape(-1), landmarks.reshape(-1)]), "the script's traj"
    what = f"x of shape {arr.shape}" if x is not None else "no x"
    return None, f"the script plotted nothing and left {what}"


def plotted_states(run: ScriptRun, n_poses: int, n_landmarks: int) -> list[np.ndarray]:
    """Every state the script plotted with the dataset's shapes, in call order (one per
    method of a run given several), each shape (2·n_poses + 2·n_landmarks,)."""
    want = ((n_poses, 2), (n_landmarks, 2))
    return [
        np.concatenate([traj.reshape(-1), landmarks.reshape(-1)])
        for _, traj, landmarks in run.captures
        if (traj.shape, landmarks.shape) == want
    ]
