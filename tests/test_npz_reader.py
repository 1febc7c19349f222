"""Bounded reading (`native.schema.npz_reader`): bombs built here, over lowered limits, are refused
in one line before they are inflated; unused keys are never inflated."""

from __future__ import annotations

import io
import os
import re
import threading
import tracemalloc
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_one_line_error, npz_arrays, run_cli, tiny_dataset

from native.schema.dataset import DatasetError, load
from native.schema.npz_reader import NpzError, ReadLimits, read_npz

SMALL = ReadLimits(max_array_bytes=2**20, max_total_bytes=3 * 2**20, max_members=16)
"""Limits lowered to 1 MiB per array so that CI-sized bombs are over them."""


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    return buf.getvalue()


def _npy_declaring(shape: tuple[int, ...], data: bytes = b"", descr: str = "<f8") -> bytes:
    """A .npy file whose header declares ``shape`` whatever ``data`` follows it."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue() + data


def _zip(path: Path, members: list[tuple[str, bytes]]) -> Path:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # zipfile warns about duplicate names
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, data in members:
                zf.writestr(name, data)
    return path


@pytest.fixture
def arrays() -> dict[str, np.ndarray]:
    return npz_arrays(tiny_dataset("linear", np.random.default_rng(3)))


def _schema_zip(path: Path, arrays: dict[str, np.ndarray], **extra: bytes) -> Path:
    """The schema arrays, with the members named in ``extra`` replaced by raw .npy bytes."""
    members = [(f"{k}.npy", _npy(v)) for k, v in arrays.items() if k not in extra]
    return _zip(path, members + [(f"{k}.npy", v) for k, v in extra.items()])


def _error(path: Path, **kwargs: object) -> str:
    with pytest.raises(NpzError) as info:
        read_npz(path, **kwargs)  # type: ignore[arg-type]
    message = str(info.value)
    assert "\n" not in message, message
    assert message.startswith(f"{path}: "), message
    assert message.count(str(path)) == 1, message
    return message


def _peak_bytes(fn) -> int:  # type: ignore[no-untyped-def]
    """Peak memory numpy and Python allocated while ``fn`` ran (numpy reports to tracemalloc)."""
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_reads_what_numpy_writes(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    written = {
        "c": rng.normal(size=(5, 3)),
        "fortran": np.asfortranarray(rng.normal(size=(4, 2))),
        "big_endian": rng.normal(size=7).astype(">f8"),
        "ints": np.arange(6, dtype=np.int32).reshape(2, 3),
        "empty": np.zeros((0, 4)),
        "text": np.array("bearing_range"),
    }
    path = tmp_path / "ok.npz"
    np.savez_compressed(path, **written)
    read = read_npz(path)
    assert list(read) == list(written)
    for key, value in written.items():
        assert read[key].dtype == value.dtype, key
        np.testing.assert_array_equal(read[key], value, err_msg=key)
    assert set(read_npz(path, ["c", "absent"])) == {"c"}


def test_zip_bomb_is_refused_before_inflating(tmp_path: Path, arrays) -> None:
    bomb = np.zeros((2**18, 4))  # 8 MiB of zeros, a few KiB compressed
    path = _schema_zip(tmp_path / "bomb.npz", dict(arrays, observations=bomb))
    assert path.stat().st_size < 100_000
    message = _error(path, limits=SMALL)
    assert "key 'observations' declares 8 MiB uncompressed" in message
    assert "reading limit of 1 MiB per array" in message

    def refuse() -> None:
        with pytest.raises(NpzError):
            read_npz(path, limits=SMALL)

    peak = _peak_bytes(refuse)
    assert peak < 2**20, f"refusing the bomb allocated {peak} bytes"


def test_bomb_in_an_unused_key_is_never_inflated(tmp_path: Path, arrays) -> None:
    path = _schema_zip(tmp_path / "extra.npz", arrays, ignored=_npy(np.zeros((2**18, 4))))
    peak = _peak_bytes(lambda: load(path, limits=SMALL))
    assert peak < 2**20, f"loading allocated {peak} bytes for an 8 MiB key nobody uses"
    dataset = load(path, limits=SMALL)
    np.testing.assert_array_equal(dataset.odom, arrays["odom"])


def test_declared_shape_over_the_limit_is_refused(tmp_path: Path, arrays) -> None:
    path = _schema_zip(tmp_path / "shape.npz", arrays, odom=_npy_declaring((10**14, 2)))
    message = _error(path, keys=["odom"])
    assert "key 'odom' declares shape (100000000000000, 2) float64 = 1.6e+15 bytes" in message
    assert "reading limit of 512 MiB per array" in message


def test_a_300_digit_dimension_is_not_printed(tmp_path: Path) -> None:
    path = _zip(tmp_path / "huge.npz", [("odom.npy", _npy_declaring((10**300, 2)))])
    message = _error(path)
    assert not re.search(r"\d{20}", message), message
    assert "(1e+300, 2)" in message


def test_header_and_data_disagree(tmp_path: Path) -> None:
    data = np.arange(5.0).tobytes()
    path = _zip(tmp_path / "short.npz", [("odom.npy", _npy_declaring((3, 2), data))])
    message = _error(path)
    assert "declares shape (3, 2) float64 = 48 bytes, but the member holds 40 bytes" in message


def test_duplicate_members_are_refused(tmp_path: Path, arrays) -> None:
    members = [(f"{k}.npy", _npy(v)) for k, v in arrays.items()]
    path = _zip(tmp_path / "dup.npz", [*members, ("odom.npy", _npy(arrays["odom"] + 1.0))])
    message = _error(path)
    assert "key 'odom' is stored twice (duplicate archive member 'odom.npy')" in message


def test_too_many_members(tmp_path: Path) -> None:
    path = _zip(tmp_path / "many.npz", [(f"k{i}.npy", _npy(np.zeros(1))) for i in range(17)])
    assert "17 archive members, over the reading limit of 16" in _error(path, limits=SMALL)


def test_total_over_the_limit(tmp_path: Path) -> None:
    members = [(f"k{i}.npy", _npy(np.zeros(2**17 - 16))) for i in range(4)]  # ~1 MiB each
    path = _zip(tmp_path / "total.npz", members)
    assert "over the reading limit of 3 MiB" in _error(path, limits=SMALL)


def test_file_over_the_limit(tmp_path: Path) -> None:
    path = _zip(tmp_path / "file.npz", [("k.npy", _npy(np.zeros(10)))])
    message = _error(path, limits=ReadLimits(max_file_bytes=100))
    assert "on disk, over the reading limit of 100 bytes" in message


def test_object_dtype_is_refused_in_any_key(tmp_path: Path) -> None:
    path = _zip(tmp_path / "obj.npz", [("x.npy", _npy_declaring((1,), b"", descr="|O"))])
    assert "key 'x' holds Python objects" in _error(path, keys=[])


def test_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    path = tmp_path / "pipe.npz"
    os.mkfifo(path)
    messages: list[str] = []
    thread = threading.Thread(target=lambda: messages.append(_error(path)), daemon=True)
    thread.start()
    thread.join(10)
    if thread.is_alive():  # unblock the reader so the test process can end
        with open(path, "wb"):
            pass
        pytest.fail("reading a FIFO blocked")
    assert "is a FIFO (named pipe), not a regular file; refused unread" in messages[0]


def test_character_device_is_refused() -> None:
    assert "is a character device" in _error(Path("/dev/zero"))


def test_limits_must_be_positive() -> None:
    with pytest.raises(ValueError, match="max_array_bytes must be positive"):
        ReadLimits(max_array_bytes=0)


def test_load_turns_reading_errors_into_dataset_errors(tmp_path: Path, arrays) -> None:
    path = _schema_zip(tmp_path / "bomb.npz", dict(arrays, odom=np.zeros((2**18, 2))))
    with pytest.raises(DatasetError, match="key 'odom' declares 4 MiB uncompressed"):
        load(path, limits=SMALL)


def test_cli_refuses_a_shape_bomb_and_a_fifo(capsys, tmp_path: Path, arrays) -> None:
    bomb = _schema_zip(
        tmp_path / "2d_linear_bomb.npz", arrays, observations=_npy_declaring((10**14, 4))
    )
    code, _, err = run_cli(capsys, "solve", bomb, "--method", "default")
    assert_one_line_error(code, err, "key 'observations' declares shape (100000000000000, 4)")
    fifo = tmp_path / "2d_linear_pipe.npz"
    os.mkfifo(fifo)
    code, _, err = run_cli(capsys, "solve", fifo, "--method", "default")
    assert_one_line_error(code, err, "is a FIFO")
