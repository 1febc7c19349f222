"""The real clients the verify tests run (evo, g2opy, gtsam): skipped when absent on a
developer's machine, a failure in CI (``CI=true``), where the test extra installs them."""

from __future__ import annotations

import importlib
import os
from types import ModuleType

import pytest


def client(module: str) -> ModuleType:
    """``import module``; skip when it is missing, unless ``CI=true`` (then the ImportError)."""
    if os.environ.get("CI") == "true":
        return importlib.import_module(module)
    return pytest.importorskip(module)
