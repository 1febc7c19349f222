"""Library APIs that the course's era had and today's numpy and scipy removed.

A student's file written for an older environment fails on them with a bare
``AttributeError``; `explain` turns the error into one line naming the removal and the fix.
One record per API in `REMOVED` (the pattern is matched against the error's last line).
"""

from __future__ import annotations

import re

REMOVED: tuple[tuple[str, str], ...] = (
    (
        r"object has no attribute 'A'",
        "scipy.sparse matrices lost the .A shortcut (scipy 1.14): use .toarray()",
    ),
    (
        r"object has no attribute 'A1'",
        "scipy.sparse matrices lost .A1 (scipy 1.14): use .toarray().ravel()",
    ),
    (
        r"object has no attribute 'H'",
        "scipy.sparse matrices lost .H (scipy 1.14): use .conj().T (.T for real matrices)",
    ),
    (
        r"module 'numpy' has no attribute '(float|int|bool|object|complex|str)'",
        "np.float, np.int, np.bool, np.object, ... were removed (numpy 1.24): use the builtin "
        "(float, int, ...) or np.float64, np.int64",
    ),
    (
        r"module 'numpy' has no attribute '(float_|complex_|NaN|Inf|infty|PINF|NINF)'",
        "numpy 2.0 removed this alias: use np.float64, np.complex128, np.nan or np.inf",
    ),
    (
        r"module 'numpy' has no attribute '(product|cumproduct|alltrue|sometrue|asscalar)'",
        "numpy removed this function: use np.prod, np.cumprod, np.all, np.any, or .item()",
    ),
    (
        r"module 'numpy' has no attribute 'mat'",
        "numpy 2.0 removed np.mat: use np.asmatrix, or better a plain np.asarray",
    ),
)
"""(regular expression on the error, the one-line explanation with the fix)."""


def explain(error: str | None) -> str | None:
    """The explanation of a removed-API error, or None when it is not one."""
    if not error:
        return None
    for pattern, text in REMOVED:
        if re.search(pattern, error):
            return text
    return None


def remarks(error: str | None) -> tuple[str, ...]:
    """The card's remark on a removed-API error (empty when it is not one)."""
    text = explain(error)
    return (f"a library API the code uses no longer exists: {text}",) if text else ()
