"""Bounded reading of ``.npz`` archives: every size is checked before anything is decompressed.

``numpy.load`` trusts the file: a 3 MB archive whose member inflates to 3 GB (a zip bomb) is
inflated before anyone looks at it, a ``.npy`` header declaring shape ``(10**14, 2)`` ends in
a ``MemoryError``, a FIFO named ``x.npz`` blocks forever, and of two members with the same
name the last silently wins. `read_npz` reads an archive in this order, refusing with one
line (`NpzError`) at the first step that fails::

    1. open without blocking, fstat: refuse anything but a regular file (FIFO, device, socket)
    2. file size                      <= ReadLimits.max_file_bytes
    3. zip directory: member count    <= ReadLimits.max_members; no duplicate names
    4. per wanted key, before inflating a byte:
         declared (zip header) size   <= ReadLimits.max_array_bytes
         sum of wanted declared sizes <= ReadLimits.max_total_bytes
         .npy header: version 1 or 2, header <= 10 000 bytes, no object dtype
         shape x itemsize             <= ReadLimits.max_array_bytes, and == declared data size
    5. inflate exactly that many bytes, in chunks, into the array

Members that are not asked for are never inflated. The defaults are sized for 10**7
measurements: the largest course-schema array is then ``observations``, 10**7 x 4 float64 =
320 MB.
"""

from __future__ import annotations

import math
import os
import stat
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, BinaryIO, cast

import numpy as np

MiB = 2**20

NPY_MAX_HEADER = 10_000
"""Largest ``.npy`` header read [bytes] (numpy's own default ``max_header_size``)."""

CHUNK = 16 * MiB
"""Bytes inflated per read, so no second copy of a large member is ever held."""


class NpzError(ValueError):
    """An archive that cannot be read within the limits; the message is one line naming the
    file and, where there is one, the key."""


@dataclass(frozen=True)
class ReadLimits:
    """What `read_npz` accepts. Sized by default for 10**7 measurements (module docstring)."""

    max_file_bytes: int = 4 * 2**30
    """Size of the file on disk [bytes]; an archive is compressed, so this bounds little but
    the time to read its directory."""
    max_array_bytes: int = 512 * MiB
    """Uncompressed size of one array [bytes]: 10**7 observations x 4 float64 = 320 MB."""
    max_total_bytes: int = 2 * 2**30
    """Sum of the uncompressed sizes of the arrays read [bytes]: observations, odometry,
    trajectory and landmarks of a 10**7-measurement problem stay under 1 GB."""
    max_members: int = 1024
    """Entries in the zip directory (the schema has 7; MATLAB adds 3)."""

    def __post_init__(self) -> None:
        for name in ("max_file_bytes", "max_array_bytes", "max_total_bytes", "max_members"):
            if getattr(self, name) <= 0:
                raise ValueError(f"ReadLimits.{name} must be positive, got {getattr(self, name)}")


DEFAULT_LIMITS = ReadLimits()


def read_npz(
    path: str | Path,
    keys: Iterable[str] | None = None,
    limits: ReadLimits = DEFAULT_LIMITS,
    *,
    follow_symlinks: bool = True,
) -> dict[str, np.ndarray]:
    """Read arrays from an ``.npz`` archive, checking every size before decompressing.

    Parameters
    ----------
    path : str or Path
        The archive.
    keys : iterable of str, optional
        Keys to read (``"odom"`` reads member ``odom.npy``); keys the archive lacks are
        absent from the result. None reads every member.
    limits : ReadLimits
        Size limits (`DEFAULT_LIMITS`).
    follow_symlinks : bool
        False refuses a symbolic link as the last component (a file written by someone
        else, such as the homework sandbox).

    Returns
    -------
    dict of str to ndarray
        Key -> array, in archive order; never an object array.

    Raises
    ------
    NpzError
        One line: a special file, a file over a limit, a duplicate member, a member whose
        declared size or ``.npy`` shape is over a limit, an object dtype, a corrupt archive.
    """
    path = Path(path)
    with _open_regular(path, follow_symlinks) as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > limits.max_file_bytes:
            raise NpzError(
                f"{path}: {_bytes(size)} on disk, over the reading limit of "
                f"{_bytes(limits.max_file_bytes)}"
            )
        magic = fh.read(6)
        if magic.startswith(b"\x93NUMPY"):
            raise NpzError(f"{path}: a single .npy array, expected an .npz archive")
        if not magic.startswith(b"PK"):
            raise NpzError(f"{path}: not an .npz file (no zip signature)")
        fh.seek(0)
        try:
            with zipfile.ZipFile(fh) as archive:
                members = _members(archive, path, limits)
                wanted = list(members) if keys is None else [k for k in keys if k in members]
                _check_total(members, wanted, path, limits)
                for key in sorted(members.keys() - set(wanted)):
                    if not key.startswith("__"):
                        _refuse_objects(archive, members[key], key, path)
                return {k: _read_member(archive, members[k], k, path, limits) for k in wanted}
        except NpzError:
            raise
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError) as exc:
            raise NpzError(f"{path}: not a readable .npz file ({_one_line(exc)})") from None


def _open_regular(path: Path, follow_symlinks: bool) -> BinaryIO:
    """Open for reading without ever blocking (a FIFO would), then refuse non-regular files."""
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
    if not follow_symlinks:
        flags |= os.O_NOFOLLOW
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise NpzError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise NpzError(f"{path}: is a directory, expected an .npz file") from None
    except OSError as exc:
        if not follow_symlinks and path.is_symlink():
            raise NpzError(f"{path}: is a symbolic link; refused unread") from None
        raise NpzError(f"{path}: cannot be opened ({_one_line(exc)})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        if stat.S_ISDIR(mode):
            raise NpzError(f"{path}: is a directory, expected an .npz file")
        raise NpzError(f"{path}: is a {_file_kind(mode)}, not a regular file; refused unread")
    os.set_blocking(fd, True)
    return os.fdopen(fd, "rb")


def _file_kind(mode: int) -> str:
    kinds = {
        stat.S_ISFIFO: "FIFO (named pipe)",
        stat.S_ISCHR: "character device",
        stat.S_ISBLK: "block device",
        stat.S_ISSOCK: "socket",
    }
    return next((text for test, text in kinds.items() if test(mode)), "special file")


def _members(
    archive: zipfile.ZipFile, path: Path, limits: ReadLimits
) -> dict[str, zipfile.ZipInfo]:
    """Key -> zip entry, refusing too many entries and duplicate names."""
    infos = archive.infolist()
    if len(infos) > limits.max_members:
        raise NpzError(
            f"{path}: {len(infos)} archive members, over the reading limit of {limits.max_members}"
        )
    members: dict[str, zipfile.ZipInfo] = {}
    for info in infos:
        key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
        if key in members:
            raise NpzError(
                f"{path}: key {key!r} is stored twice (duplicate archive member "
                f"{info.filename!r}); refused rather than picking one"
            )
        members[key] = info
    return members


def _check_total(
    members: dict[str, zipfile.ZipInfo], wanted: list[str], path: Path, limits: ReadLimits
) -> None:
    for key in wanted:
        declared = members[key].file_size
        if declared > limits.max_array_bytes:
            raise NpzError(
                f"{path}: key {key!r} declares {_bytes(declared)} uncompressed, over the "
                f"reading limit of {_bytes(limits.max_array_bytes)} per array"
            )
    total = sum(members[k].file_size for k in wanted)
    if total > limits.max_total_bytes:
        raise NpzError(
            f"{path}: the keys read declare {_bytes(total)} uncompressed together, over the "
            f"reading limit of {_bytes(limits.max_total_bytes)}"
        )


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, path: Path, limits: ReadLimits
) -> np.ndarray:
    try:
        return _read_array(archive, info, key, path, limits)
    except NpzError:
        raise
    except (
        zipfile.BadZipFile,
        EOFError,
        OSError,
        zlib.error,
        RuntimeError,
        NotImplementedError,
        ValueError,
    ) as exc:
        # RuntimeError: an encrypted member; NotImplementedError: an unknown compression
        raise NpzError(f"{path}: key {key!r} is unreadable ({_one_line(exc)})") from None


def _read_array(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, path: Path, limits: ReadLimits
) -> np.ndarray:
    where = f"{path}: key {key!r}"
    with archive.open(info) as opened:
        member = cast(zipfile.ZipExtFile, opened)  # what ZipFile.open returns for reading
        shape, fortran, dtype = _header(opened, where)
        if any(not isinstance(n, int) or n < 0 for n in shape):
            raise NpzError(f"{where} has an invalid .npy shape")
        nbytes = math.prod(shape) * dtype.itemsize
        shape_text = "(" + ", ".join(_int_text(n) for n in shape) + ")"
        if nbytes > limits.max_array_bytes:
            raise NpzError(
                f"{where} declares shape {shape_text} {dtype} = {_bytes(nbytes)}, over the "
                f"reading limit of {_bytes(limits.max_array_bytes)} per array"
            )
        available = info.file_size - member.tell()
        if nbytes != available:
            raise NpzError(
                f"{where}: its .npy header declares shape {shape_text} {dtype} = "
                f"{_bytes(nbytes)}, but the member holds {_bytes(max(available, 0))} of data"
            )
        out = np.empty(shape, dtype=dtype, order="F" if fortran else "C")
        flat = out.reshape(-1, order="A").view(np.uint8)  # a view: out's own memory
        view = memoryview(flat.data) if out.size else None
        done = 0
        while view is not None and done < nbytes:
            n = member.readinto(view[done : done + CHUNK])
            if not n:
                raise NpzError(f"{where} is truncated ({_bytes(done)} of {_bytes(nbytes)})")
            done += n
    return out


def _header(member: IO[bytes], where: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """Shape, Fortran order and dtype from a ``.npy`` header (at most `NPY_MAX_HEADER`
    bytes inflated); object and zero-size dtypes refused."""
    fmt = np.lib.format
    try:
        version = fmt.read_magic(member)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(member, NPY_MAX_HEADER)
        elif version == (2, 0):
            shape, fortran, dtype = fmt.read_array_header_2_0(member, NPY_MAX_HEADER)
        else:
            raise NpzError(f"{where}: .npy format version {version} is not supported")
    except NpzError:
        raise
    except (ValueError, SyntaxError, TypeError) as exc:
        raise NpzError(f"{where} has an unreadable .npy header ({_one_line(exc)})") from None
    if dtype.hasobject:
        raise NpzError(f"{where} holds Python objects; only numeric arrays are accepted")
    if dtype.itemsize == 0:
        raise NpzError(f"{where} has the zero-size dtype {dtype}; only numeric arrays are accepted")
    return shape, fortran, dtype


def _refuse_objects(archive: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, path: Path) -> None:
    """An unused key: only its header is read, to refuse a pickled object array anywhere in
    the file; nothing else about it matters."""
    try:
        with archive.open(info) as member:
            _header(member, f"{path}: key {key!r}")
    except NpzError as exc:
        if "Python objects" in str(exc):
            raise
    except (zipfile.BadZipFile, EOFError, OSError, zlib.error, RuntimeError, ValueError):
        pass


def _int_text(n: int) -> str:
    """An integer for a message: digits up to 10**15, else its order of magnitude."""
    if abs(n) < 10**15:
        return str(n)
    if n.bit_length() < 1000:
        return f"{float(n):.3g}"
    return f"~1e{int(n.bit_length() * math.log10(2))}"


def _bytes(n: int) -> str:
    """A byte count for a message (``512 MiB``), bounded in length for any size."""
    for unit, scale in (("GiB", 2**30), ("MiB", MiB), ("KiB", 2**10)):
        if n >= scale:
            if n >= 10**6 * 2**30:
                return f"{_int_text(n)} bytes"
            return f"{n / scale:.3g} {unit}"
    return f"{n} bytes"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())[:200]
    return text or type(exc).__name__
