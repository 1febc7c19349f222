"""The import rules (docs/architecture.md), read from the sources (AST); the agreement selection.

- `native` imports neither gtsam, nor `slam_gtsam`, nor `compare`;
- `slam_gtsam` imports from `native` only `native.schema` (`SCHEMA`), never native's math,
  and never `compare`;
- nothing outside `compare` imports `compare` (its own modules and the tests may).

That independence is what the cross-check is worth: GTSAM's answer must not come from
native's code, nor native's from GTSAM's.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

SCHEMA = "native.schema"
"""The one package of `native` that `slam_gtsam` may import: types and validation, no math."""

PACKAGES = ("native", "slam_gtsam", "compare")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """``(line, absolute module name)`` of every import in ``path`` (relative ones resolved)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            found.append((node.lineno, module))
            # ``from native import dataset`` imports the submodule native.schema.dataset
            found += [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
    return found


def _sources(package: str) -> list[Path]:
    return sorted((REPO / package).rglob("*.py"))


def _top(module: str) -> str:
    return module.split(".", 1)[0]


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _violations(package: str) -> list[str]:
    out = []
    for path in _sources(package):
        for line, module in _imports(path):
            where = f"{path.relative_to(REPO)}:{line} imports {module}"
            top = _top(module)
            if package == "native" and top in ("gtsam", "slam_gtsam", "compare"):
                out.append(where)
            if package == "slam_gtsam":
                if top == "compare":
                    out.append(where)
                if top == "native" and module != "native" and not _within(module, SCHEMA):
                    # ``from native.schema import X`` also yields native.schema.X: allowed
                    out.append(where)
                if module == "native":
                    out.append(where + " (the package root re-exports native's math)")
    return out


@pytest.mark.parametrize("package", ["native", "slam_gtsam"])
def test_import_rules(package: str) -> None:
    assert _sources(package), f"no sources found for {package}"
    assert not _violations(package), "\n".join(_violations(package))


def test_nothing_imports_compare() -> None:
    offenders = [
        f"{path.relative_to(REPO)}:{line} imports {module}"
        for package in ("native", "slam_gtsam")
        for path in _sources(package)
        for line, module in _imports(path)
        if _top(module) == "compare"
    ]
    assert not offenders, "\n".join(offenders)


def test_the_rule_checker_catches_a_violation(tmp_path: Path, monkeypatch) -> None:
    """The checker itself can fail: a native module importing gtsam and a slam_gtsam module
    importing native's math are both reported."""
    fake = tmp_path / "repo"
    (fake / "native").mkdir(parents=True)
    (fake / "slam_gtsam").mkdir()
    (fake / "native" / "bad.py").write_text("import gtsam\n")
    (fake / "slam_gtsam" / "bad.py").write_text(
        "from native.schema.dataset import Dataset\nfrom native.solvers.registry import solve\n"
        "from native import course\n"
    )
    monkeypatch.setattr(sys.modules[__name__], "REPO", fake)
    assert _violations("native") == ["native/bad.py:1 imports gtsam"]
    assert _violations("slam_gtsam") == [
        "slam_gtsam/bad.py:2 imports native.solvers.registry",
        "slam_gtsam/bad.py:2 imports native.solvers.registry.solve",
        "slam_gtsam/bad.py:3 imports native (the package root re-exports native's math)",
        "slam_gtsam/bad.py:3 imports native.course",
    ]


def _collected(*selection: str) -> set[str]:
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "--collect-only",
            "-q",
            "-n",
            "0",
            "-p",
            "no:cacheprovider",
            *selection,
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {line for line in out.splitlines() if "::" in line}


def test_selection_of_the_backend_suite_by_name_and_by_marker_is_the_same() -> None:
    by_name = _collected("-k", "agreement")
    by_marker = _collected("-m", "agreement")
    assert by_name, "no agreement tests collected"
    assert by_name == by_marker, sorted(by_name ^ by_marker)[:10]
    assert all("/test_agreement_" in node for node in by_name)
    # (this test's own name must not contain the word, or -k would select it)


MAX_FUNCTION_LINES = 80
"""Longest function (``def`` to its last line, docstring included) outside the tests."""

MAX_MODULE_LINES = 600
"""Longest module outside the tests: past it, a module is a package waiting to happen."""


def _oversized(root: Path) -> list[str]:
    """Every function over `MAX_FUNCTION_LINES` and module over `MAX_MODULE_LINES` below
    ``root``'s packages, as ``path:line name (N lines)``."""
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            source = path.read_text()
            where = path.relative_to(root)
            n_lines = source.count("\n")
            if n_lines > MAX_MODULE_LINES:
                found.append(f"{where} ({n_lines} lines)")
            for node in ast.walk(ast.parse(source, filename=str(path))):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    length = (node.end_lineno or node.lineno) - node.lineno + 1
                    if length > MAX_FUNCTION_LINES:
                        found.append(f"{where}:{node.lineno} {node.name} ({length} lines)")
    return found


def test_functions_and_modules_stay_small() -> None:
    assert not _oversized(REPO), "\n".join(_oversized(REPO))


def test_the_size_checker_catches_a_long_function_and_module(tmp_path: Path) -> None:
    (tmp_path / "native").mkdir()
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    (tmp_path / "native" / "long.py").write_text(f"def f():\n{body}" + "\n" * MAX_MODULE_LINES)
    assert _oversized(tmp_path) == [
        f"native/long.py ({MAX_FUNCTION_LINES + 1 + MAX_MODULE_LINES} lines)",
        f"native/long.py:1 f ({MAX_FUNCTION_LINES + 1} lines)",
    ]
