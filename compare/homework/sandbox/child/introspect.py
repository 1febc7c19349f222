"""What the worker says about a student function without calling it: where it is defined,
its signature, and the module-level names its code reads (`global_references`).

Imports only the standard library and numpy: the worker loads it before any student code.
"""

from __future__ import annotations

import dis
import inspect
import os
import types
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

SCRIPT_NAMES: frozenset[str] = frozenset(
    {
        "odoms",
        "odom",
        "observations",
        "sigma_odom",
        "sigma_landmark",
        "sigma_observation",
        "n_poses",
        "n_landmarks",
        "n_odom",
        "n_obs",
        "data",
        "gt_traj",
        "gt_landmarks",
        "traj",
        "landmarks",
        "x",
        "A",
        "b",
        "M",
        "N",
        "args",
        "method",
        "parser",
    }
)
"""Names the course scripts define under ``if __name__ == '__main__'``."""


def defined_in(fn: Any, student_dir: Path) -> str | None:
    try:
        filename = inspect.getsourcefile(fn) or ""
    except TypeError:
        return None
    prefix = str(student_dir) + os.sep
    return filename[len(prefix) :] if filename.startswith(prefix) else filename


def signature(fn: Any) -> str | None:
    try:
        return str(inspect.signature(fn))
    except (TypeError, ValueError):
        return None


def _global_names(code: types.CodeType) -> list[str]:
    names = []
    for ins in dis.get_instructions(code):
        if ins.opname in ("LOAD_GLOBAL", "LOAD_NAME"):
            names.append(str(ins.argval))
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names.extend(_global_names(const))
    return names


def global_references(fn: Any, type_name: Callable[[Any], str]) -> dict[str, Any]:
    """What a function reads from outside its arguments.

    Returns ``{"data": [{"name", "type", "summary", "script_name"}], "unbound": [...]}``:
    module-level values that are not modules, functions or classes, and names that exist
    neither in the module nor in builtins (a ``NameError`` once reached; typically variables
    that only the file's ``__main__`` block defines).
    """
    code = getattr(fn, "__code__", None)
    if code is None:
        return {"data": [], "unbound": []}
    module_globals = getattr(fn, "__globals__", {})
    builtins_ns = module_globals.get("__builtins__", {})
    if isinstance(builtins_ns, types.ModuleType):
        builtins_ns = vars(builtins_ns)
    data, unbound = [], []
    for name in dict.fromkeys(_global_names(code)):
        if name in module_globals:
            value = module_globals[name]
            if isinstance(value, (types.ModuleType, type)) or callable(value):
                continue
            data.append(
                {
                    "name": name,
                    "type": type_name(value),
                    "summary": _summary(value, type_name),
                    "script_name": name in SCRIPT_NAMES,
                }
            )
        elif name not in builtins_ns:
            unbound.append({"name": name, "script_name": name in SCRIPT_NAMES})
    return {"data": data, "unbound": unbound}


def _summary(value: Any, type_name: Callable[[Any], str]) -> str:
    if isinstance(value, np.ndarray):
        return f"array {value.shape}"
    if isinstance(value, (int, float, bool, str)):
        return repr(value)[:40]
    if isinstance(value, (list, tuple, dict, set)):
        return f"{type(value).__name__} of {len(value)}"
    return type_name(value)


def versions(packages: tuple[str, ...]) -> dict[str, str]:
    """Installed version of each distribution (``not installed`` when absent)."""
    from importlib import metadata

    out = {}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
