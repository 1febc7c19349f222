"""A course-model estimate: the state ``x`` (N,) in the course's column order, in a file.

==========  ==========================================================================
suffix      content
==========  ==========================================================================
``.npz``    ``x`` (N,), or ``traj`` (n_poses, 2) and ``landmarks`` (n_landmarks, 2)
``.npy``    ``x`` (N,) (any shape with N values, read in C order)
``.csv``    N numbers, separated by commas or white space, in the course order
==========  ==========================================================================

``x = [r0x, r0y, ..., l0x, l0y, ...]`` (`native.schema.layout.StateLayout`). Errors are one
`native.schema.dataset.DatasetError` naming the file, the key and the first bad entry.
"""

from __future__ import annotations

import io as _io
import re
import zipfile
from pathlib import Path

import numpy as np

from ..schema.dataset import DatasetError
from ..schema.layout import StateLayout
from .estimates import rounding_bound, significant_digits
from .write import atomic_write

STATE_SUFFIXES = (".npz", ".npy", ".csv")
"""Suffixes of course-state files, read and written."""


def read_state(path: str | Path, layout: StateLayout) -> tuple[np.ndarray, np.ndarray, int | None]:
    """``(x (N,), rounding (N,), digits)`` of a state file; ``rounding`` is the half unit in
    the last place each value holds (one double ulp for binary files), ``digits`` the most
    significant digits of any value (None for binary files).

    Raises
    ------
    DatasetError
        Unreadable file, wrong size or shape (both sizes named), a non-finite entry (its
        pose or landmark named), a pose-graph estimate.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        x = _from_npz(path, layout)
        digits: int | None = None
    elif suffix == ".npy":
        try:
            x = np.asarray(np.load(path, allow_pickle=False), dtype=float).reshape(-1)
        except (OSError, ValueError) as exc:
            raise DatasetError(f"cannot read estimate {path}: {exc}") from None
        digits = None
    elif suffix in (".csv", ".txt"):
        x, digits = _from_text(path)
    else:
        raise DatasetError(
            f"{path}: a course estimate is {', '.join(STATE_SUFFIXES)} (x in the course order)"
        )
    if x.shape != (layout.n_cols,):
        raise DatasetError(
            f"{path}: the estimate has {x.size} values; the problem needs {layout.n_cols} "
            f"= 2 x ({layout.n_poses} poses + {layout.n_landmarks} landmarks)"
        )
    bad = np.flatnonzero(~np.isfinite(x))
    if bad.size:
        raise DatasetError(f"{path}: x[{bad[0]}] ({_entry(layout, int(bad[0]))}) is {x[bad[0]]}")
    return x, rounding_bound(x, digits), digits


def _entry(layout: StateLayout, k: int) -> str:
    """``pose 3 y`` / ``landmark 0 x`` for column ``k``."""
    axis = "xy"[k % 2]
    if k < layout.landmark_offset:
        return f"pose {k // 2} {axis}"
    return f"landmark {(k - layout.landmark_offset) // 2} {axis}"


def _from_npz(path: Path, layout: StateLayout) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetError(f"cannot read estimate {path}: {exc}") from None
    if "x" in arrays:
        return arrays["x"].astype(float).reshape(-1)
    if "traj" in arrays and "landmarks" in arrays:
        traj, landmarks = arrays["traj"], arrays["landmarks"]
        for key, a, n in (
            ("traj", traj, layout.n_poses),
            ("landmarks", landmarks, layout.n_landmarks),
        ):
            if a.shape != (n, 2):
                raise DatasetError(f"{path}: {key!r} has shape {a.shape}; expected ({n}, 2)")
        return layout.join(traj.astype(float), landmarks.astype(float))
    hint = " (it holds 'poses': a pose-graph estimate)" if "poses" in arrays else ""
    raise DatasetError(f"{path}: a course estimate needs 'x', or 'traj' and 'landmarks'{hint}")


def _from_text(path: Path) -> tuple[np.ndarray, int]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read estimate {path}: {exc}") from None
    values: list[float] = []
    digits = 0
    for number, line in enumerate(text.splitlines(), start=1):
        if line.lstrip().startswith("#"):
            continue
        for token in re.split(r"[,\s]+", line.strip()):
            if not token:
                continue
            try:
                values.append(float(token))
            except ValueError:
                raise DatasetError(f"{path}:{number}: {token!r} is not a number") from None
            digits = max(digits, significant_digits(token))
    return np.array(values, dtype=float), digits


def state_bytes(path: str | Path, layout: StateLayout, x: np.ndarray) -> bytes:
    """The content of a state file for ``path``'s suffix: ``.npz`` with ``x``, ``traj`` and
    ``landmarks``; ``.npy`` with ``x``; ``.csv`` one ``repr`` per line."""
    x = np.asarray(x, dtype=float).reshape(-1)
    suffix = Path(path).suffix.lower()
    buffer = _io.BytesIO()
    if suffix == ".npz":
        traj, landmarks = layout.split(x)
        np.savez(buffer, x=x, traj=traj, landmarks=landmarks)
    elif suffix == ".npy":
        np.save(buffer, x)
    elif suffix == ".csv":
        buffer.write(("\n".join(repr(v) for v in x.tolist()) + "\n").encode("ascii"))
    else:
        raise ValueError(f"{path}: a course estimate is written as {', '.join(STATE_SUFFIXES)}")
    return buffer.getvalue()


def write_state(path: str | Path, layout: StateLayout, x: np.ndarray) -> Path:
    """Write ``x`` (N,) atomically in the format of ``path``'s suffix (`state_bytes`)."""
    return atomic_write(path, state_bytes(path, layout, x))
