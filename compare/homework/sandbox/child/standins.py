"""Stand-ins for modules a student's file imports only for its own script or debugging.

A course file may start with ``import tyro`` or ``import ipdb`` although the functions under
test never touch them. When such a module is *not installed*, `StandInFinder` (appended to
``sys.meta_path``, so a real installation always wins) supplies a harmless stand-in and
records it, and the report card says so. Only the names in `SCRIPT_ONLY_MODULES` are stood
in: any other missing import is a real failure of the student's folder.

Behaviour of the stand-ins:

* ``tqdm.tqdm(iterable, ...)`` / ``tqdm.trange(n)`` return the iterable / ``range(n)``;
* ``ipdb.set_trace()``, ``pudb.set_trace()``, ``icecream.ic(...)`` do nothing (``ic``
  returns its argument);
* any other attribute is a `StandIn`: callable, attribute-able, usable as a decorator, and
  every use is recorded, so a check that depended on one can say so.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types
from collections.abc import Iterable
from typing import Any

SCRIPT_ONLY_MODULES: dict[str, str] = {
    "tyro": "command-line parser",
    "ipdb": "debugger",
    "pudb": "debugger",
    "IPython": "interactive shell",
    "icecream": "debug printing",
    "tqdm": "progress bar",
    "wandb": "experiment logging",
    "tensorboard": "experiment logging",
    "rich": "terminal formatting",
    "click": "command-line parser",
    "fire": "command-line parser",
    "typer": "command-line parser",
    "seaborn": "plot styling",
    "cv2": "image display",
}
"""Top-level module name -> what it is for (shown on the report card)."""

supplied: dict[str, str] = {}
"""Stand-in modules supplied so far: name -> the student file that imported it."""

used: list[str] = []
"""Stand-in attributes used (called) so far, ``"tyro.cli"``; cleared by the worker per call."""


class StandIn:
    """A do-nothing object that records its use."""

    def __init__(self, path: str) -> None:
        self._path = path

    def __getattr__(self, name: str) -> StandIn:
        if name.startswith("__"):
            raise AttributeError(name)
        return StandIn(f"{self._path}.{name}")

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        used.append(self._path)
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]  # used as a decorator
        return StandIn(f"{self._path}()")

    def __iter__(self) -> Any:
        return iter(())

    def __enter__(self) -> StandIn:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def __bool__(self) -> bool:
        return False

    def __repr__(self) -> str:
        return f"<stand-in {self._path}>"


def _tqdm(iterable: Iterable[Any] | None = None, *args: Any, **kwargs: Any) -> Any:
    return iterable if iterable is not None else StandIn("tqdm.tqdm()")


def _trange(*args: Any, **kwargs: Any) -> range:
    return range(*args)


def _ic(*args: Any) -> Any:
    if not args:
        return None
    return args[0] if len(args) == 1 else args


def _noop(*args: Any, **kwargs: Any) -> None:
    return None


_SPECIAL: dict[str, dict[str, Any]] = {
    "tqdm": {"tqdm": _tqdm, "trange": _trange},
    "tqdm.auto": {"tqdm": _tqdm, "trange": _trange},
    "ipdb": {"set_trace": _noop, "post_mortem": _noop, "pm": _noop},
    "pudb": {"set_trace": _noop},
    "icecream": {"ic": _ic},
}


class _StandInModule(types.ModuleType):
    def __getattr__(self, name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        return StandIn(f"{self.__name__}.{name}")


class StandInFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Supplies stand-ins for `SCRIPT_ONLY_MODULES` that are not installed."""

    def __init__(self, student_dir: str) -> None:
        self.student_dir = student_dir

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        top = fullname.split(".", 1)[0]
        if top not in SCRIPT_ONLY_MODULES:
            return None
        if top != fullname and top not in supplied:
            return None  # a submodule of a real package that lacks it: not ours
        supplied.setdefault(top, _importer(self.student_dir))
        return importlib.machinery.ModuleSpec(fullname, self, is_package=True)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        module = _StandInModule(spec.name)
        module.__path__ = []
        for name, value in _SPECIAL.get(spec.name, {}).items():
            setattr(module, name, value)
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        return None


def _importer(student_dir: str) -> str:
    """Name of the innermost student file on the import stack, or ``?``."""
    frame = sys._getframe(1)
    while frame is not None:
        filename = frame.f_code.co_filename
        if filename.startswith(student_dir):
            return filename[len(student_dir) :].lstrip("/")
        frame = frame.f_back
    return "?"


def install(student_dir: str) -> StandInFinder:
    """Append a `StandInFinder` for ``student_dir`` to ``sys.meta_path`` (idempotent)."""
    for finder in sys.meta_path:
        if isinstance(finder, StandInFinder):
            return finder
    finder = StandInFinder(student_dir)
    sys.meta_path.append(finder)
    return finder
