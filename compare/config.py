"""Tolerances from ``pyproject.toml`` and the command line — of which none is left.

The nearest ``pyproject.toml`` from the starting directory upward is read (Python 3.11's
``tomllib``); its ``[tool.slam-xcheck]`` section may hold a ``tolerances`` table, and the
command line ``--tol NAME=VALUE`` items (parsed by `parse_overrides`). Every tolerance of the
checker is now derived (`compare.tolerances`), so any name there is a `ConfigError`: one
line naming the file (or ``--tol``) and the key, never silently ignored (an old
configuration must not appear to change something it no longer changes).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .errors import UsageError
from .tolerances import DERIVED, Tolerances

SECTION = "slam-xcheck"
"""Name of the table under ``[tool]``."""

KNOWN_KEYS: tuple[str, ...] = ("tolerances",)
"""Keys allowed directly in ``[tool.slam-xcheck]``."""


class ConfigError(UsageError):
    """A configuration that cannot be used (one line; the CLI exits with code 2)."""


def find_pyproject(start_dir: str | Path | None = None) -> Path | None:
    """The nearest ``pyproject.toml`` in ``start_dir`` (default: the current directory) or
    any parent, or None."""
    start = Path.cwd() if start_dir is None else Path(start_dir)
    start = start.resolve()
    for folder in (start, *start.parents):
        candidate = folder / "pyproject.toml"
        if candidate.is_file():
            return candidate
    return None


def read_section(path: str | Path) -> dict[str, Any]:
    """The ``[tool.slam-xcheck]`` table of a ``pyproject.toml`` (empty when absent).

    Raises
    ------
    ConfigError
        Unreadable file, invalid TOML, or a key not in `KNOWN_KEYS`.
    """
    path = Path(path)
    try:
        with path.open("rb") as fh:
            document = tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML ({' '.join(str(exc).split())})") from None
    section = document.get("tool", {}).get(SECTION, {})
    if not isinstance(section, dict):
        raise ConfigError(f"{path}: [tool.{SECTION}] must be a table")
    unknown = sorted(set(section) - set(KNOWN_KEYS))
    if unknown:
        raise ConfigError(
            f"{path}: unknown key {', '.join(unknown)} in [tool.{SECTION}]; "
            f"known: {', '.join(KNOWN_KEYS)}"
        )
    return section


def load_tolerances(
    start_dir: str | Path | None = None,
    overrides: Mapping[str, float] | None = None,
) -> Tolerances:
    """`Tolerances` from the defaults, the nearest ``pyproject.toml``, then ``overrides``.

    Parameters
    ----------
    start_dir : str or Path, optional
        Where to start looking for ``pyproject.toml`` (default: the current directory).
    overrides : mapping of str to float, optional
        Field values that win over the file (the command line's ``--tol``).

    Raises
    ------
    ConfigError
        One line naming the file (or ``--tol``) and the offending key or value.
    """
    tol = Tolerances()
    path = find_pyproject(start_dir)
    if path is not None:
        table = read_section(path).get("tolerances", {})
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [tool.{SECTION}] tolerances must be a table")
        tol = _apply(tol, table, f"{path}: [tool.{SECTION}.tolerances]")
    if overrides:
        tol = _apply(tol, dict(overrides), "--tol")
    return tol


def parse_overrides(items: Sequence[str]) -> dict[str, float]:
    """Parse command-line ``NAME=VALUE`` items (``shape_abs=1e-6``) into a mapping.

    Names are checked by `load_tolerances`; here only the form and the number.
    """
    out: dict[str, float] = {}
    for item in items:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f"--tol {item!r}: expected NAME=VALUE, e.g. shape_abs=1e-6")
        try:
            out[name] = float(text)
        except ValueError:
            raise ConfigError(f"--tol {item!r}: {text.strip()!r} is not a number") from None
    return out


def _apply(tol: Tolerances, values: dict[str, Any], where: str) -> Tolerances:
    unknown = sorted(set(values) - set(Tolerances.names()))
    if unknown:
        raise ConfigError(f"{where}: unknown tolerance {', '.join(unknown)}: {DERIVED}")
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
        if not math.isfinite(value) or value < 0:
            raise ConfigError(f"{where}: {name} must be finite and >= 0, got {value!r}")
    return tol.with_overrides({k: float(v) for k, v in values.items()})
