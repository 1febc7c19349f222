"""Lazy re-exports for package ``__init__`` modules (PEP 562).

A package lists its public names with the module each lives in; `lazy_exports` returns the
package's ``__getattr__`` and ``__dir__``, so ``import native`` (or ``import compare``) costs
nothing until a name is used, and ``from native import solve`` still works::

    _LAZY = {"solve": (".solvers.registry", "solve")}
    __getattr__, __dir__ = lazy_exports(__name__, _LAZY)
    if TYPE_CHECKING:  # what type checkers and readers see
        from .solvers.registry import solve as solve
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, table: Mapping[str, tuple[str, str]]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package`` that import ``table``'s names on first use.

    Parameters
    ----------
    package : str
        The package's ``__name__`` (relative module names are resolved against it).
    table : mapping of str to (str, str)
        Public name -> (module, attribute in that module).

    Returns
    -------
    getattr, dir : callable
        Assign them to the package's ``__getattr__`` and ``__dir__``.
    """

    def __getattr__(name: str) -> Any:
        try:
            module, attribute = table[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        value = getattr(importlib.import_module(module, package), attribute)
        setattr(sys.modules[package], name, value)  # later look-ups skip this function
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
