"""Compatibility shim for ``sparseqr.rz`` as the course's environment had it.

The course's ``solvers.py`` was written against a fork of PySPQR whose ``rz`` reads::

    rz(A, B, tolerance=None, permc_spec='NATURAL')   # 'NATURAL', 'COLAMD', 'AMD' or 'METIS'

while the PyPI package ``sparseqr`` has::

    rz(A, B, tolerance=None, ordering=None)          # an SPQR_ORDERING_* integer or 'best'

`compat_rz` builds an ``rz`` that accepts both spellings and answers with the installed package:

* ``permc_spec='NATURAL' | 'COLAMD' | 'AMD' | 'METIS'`` (keyword, or a string as the fourth
  positional argument) maps to ``SPQR_ORDERING_NATURAL`` / ``_COLAMD`` / ``_AMD`` /
  ``_METIS``;
* ``ordering=`` (or an integer fourth argument) is passed through unchanged;
* with neither, the fork's default ``'NATURAL'`` applies, as in the course's environment
  (the PyPI package would choose its own fill-reducing order).

Like the fork, ``z`` comes back as an ``(N, 1)`` array (``N = A.shape[1]``), so student code
that flattens it, or forgets to, behaves as it did in the course. ``E`` is the column
permutation vector (``A[:, E] = Q R``); for ``'NATURAL'`` it is ``arange(N)``.

`install` patches the imported ``sparseqr`` module in place (the homework worker calls it
before loading any student file), and records each call so the report card can say that the
shim answered.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, Literal

import numpy as np

PermcSpec = Literal["NATURAL", "COLAMD", "AMD", "METIS"]
"""Column orderings of the course's fork, by name."""

PERMC_SPECS: tuple[str, ...] = ("NATURAL", "COLAMD", "AMD", "METIS")

calls: list[str] = []
"""How each shimmed call was spelled (``"permc_spec='COLAMD'"``), in call order."""


def compat_rz(original: Callable[..., Any], lib: Any) -> Callable[..., tuple]:
    """Build the shimmed ``rz`` around the installed ``sparseqr.rz`` and its ``lib``
    (``SPQR_ORDERING_*`` constants), without patching anything (see `install`)."""

    def ordering_of(permc_spec: str) -> int:
        if not isinstance(permc_spec, str) or permc_spec.upper() not in PERMC_SPECS:
            raise ValueError(
                f"rz: unknown permc_spec {permc_spec!r}; expected one of {', '.join(PERMC_SPECS)}"
            )
        return int(getattr(lib, f"SPQR_ORDERING_{permc_spec.upper()}"))

    def rz(A: Any, B: Any, tolerance: float | None = None, *args: Any, **kwargs: Any) -> tuple:
        """``sparseqr.rz`` accepting the fork's ``permc_spec`` as well as PyPI's ``ordering``.

        Parameters
        ----------
        A : scipy sparse matrix, shape (M, N)
            System matrix.
        B : array_like, shape (M,) or (M, k)
            Right-hand side(s).
        tolerance : float, optional
            Rank tolerance, passed through.
        permc_spec : {'NATURAL', 'COLAMD', 'AMD', 'METIS'}, optional
            The fork's column ordering (keyword, or a string fourth argument).
        ordering : int or 'best', optional
            PyPI's ordering (keyword, or an integer fourth argument), passed through.

        Returns
        -------
        z : ndarray, shape (N, 1) (or (N, k))
            ``Qᵀ B`` restricted to the first N rows.
        R : scipy sparse matrix, shape (N, N)
            Upper-triangular factor with ``Q R = A[:, E]``.
        E : ndarray of int, shape (N,)
            Column permutation.
        rank : int
            Estimated rank.
        """
        if len(args) > 1:
            raise TypeError(f"rz() takes at most 4 positional arguments ({3 + len(args)} given)")
        permc_spec = kwargs.pop("permc_spec", None)
        ordering = kwargs.pop("ordering", None)
        if kwargs:
            raise TypeError(f"rz() got an unexpected keyword argument {next(iter(kwargs))!r}")
        if args:
            if isinstance(args[0], str) and args[0].upper() in PERMC_SPECS:
                permc_spec = args[0]
            else:
                ordering = args[0]
        if permc_spec is not None and ordering is not None:
            raise TypeError("rz() got both permc_spec and ordering")
        if permc_spec is not None:
            calls.append(f"permc_spec={permc_spec!r}")
            ordering = ordering_of(permc_spec)
        elif ordering is None:
            calls.append("no ordering (fork default 'NATURAL')")
            ordering = ordering_of("NATURAL")
        else:
            calls.append(f"ordering={ordering!r}")
        z, R, E, rank = original(A, B, tolerance, ordering)
        z = np.asarray(z)
        if z.ndim == 1:
            z = z.reshape(-1, 1)
        return z, R, np.asarray(E, dtype=np.int64), rank

    rz.__compat_shim__ = True  # type: ignore[attr-defined]
    return rz


def install() -> bool:
    """Patch ``sparseqr.rz`` (in the worker process) with `compat_rz`; False when
    ``sparseqr`` is not installed."""
    try:
        import sparseqr
    except ImportError:
        return False
    if getattr(sparseqr.rz, "__compat_shim__", False):
        return True
    original = sparseqr.rz
    shimmed = compat_rz(original, sparseqr.lib)
    sparseqr.rz = shimmed
    inner = getattr(sparseqr, "sparseqr", None)  # the implementation submodule
    if inner is not None and getattr(inner, "rz", None) is original:
        inner.rz = shimmed
    return True


def installed() -> bool:
    """True when ``sparseqr.rz`` is the shim (in this process)."""
    sparseqr = sys.modules.get("sparseqr")
    return bool(sparseqr is not None and getattr(sparseqr.rz, "__compat_shim__", False))
