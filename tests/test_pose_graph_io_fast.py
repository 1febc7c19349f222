"""The reader's fast path (`native.io.fast`) gives exactly what the per-line path gives:
the same groups, bit-identical numbers (``float``'s), and None — never its own error —
for anything unusual, so that every message stays the per-line path's."""

from __future__ import annotations

from pathlib import Path
from unittest import mock

import numpy as np
import pytest

from native.io import fast, lines
from native.io.lines import Source
from native.schema.pose_graph import PoseGraphError


def _body(rows: list[str]) -> np.ndarray:
    return np.frombuffer("".join(f" {r}\n" for r in rows).encode(), dtype=np.uint8)


def _random_token(rng: np.random.Generator) -> str:
    mantissa = "".join(rng.choice(list("0123456789"), rng.integers(1, 22)))
    cut = int(rng.integers(0, len(mantissa) + 1))
    text = mantissa if rng.random() < 0.3 else f"{mantissa[:cut]}.{mantissa[cut:]}"
    text = rng.choice(["", "-", "+"]) + text
    if rng.random() < 0.3:
        text += rng.choice(["e", "E"]) + rng.choice(["", "-", "+"]) + str(rng.integers(0, 330))
    return text


def test_numbers_are_bit_identical_to_float() -> None:
    rng = np.random.default_rng(5)
    rows = [" ".join([str(rng.integers(0, 10**6)), *(_random_token(rng) for _ in range(6))])]
    rows += [
        " ".join([str(rng.integers(0, 10**6))] + [_random_token(rng) for _ in range(6)])
        for _ in range(3000)
    ]
    values = fast.parse_numbers(_body(rows), 7, 1)
    assert values is not None
    expected = np.array([[float(t) for t in r.split()] for r in rows])
    bad = values.view(np.int64) != expected.view(np.int64)
    assert not bad.any(), [rows[i] for i in np.flatnonzero(bad.any(axis=1))[:3]]


TOKENS = [
    "0",
    "-0",
    "+0",
    "0.0",
    "-0.0",
    ".5",
    "-.5",
    "5.",
    "+1",
    "-1",
    "007",
    "1.50",
    str(2**53 - 1),
    str(2**53),
    str(2**53 + 1),
    "9007199254740993.0",
    "0.1",
    "-0.99879",
    "12345678",
    "123456789",
    "1234567890123456",
    "12345678901234567",
    "1.234567890123456",
    "0.00000000000000000001",
    "123456789012345678901234567890",
    "1e5",
    "1E5",
    "1e+5",
    "1e-5",
    "-3.63222e-10",
    "4e-06",
    "1.e5",
    ".5e1",
    "1e0005",
    "1e22",
    "1e23",
    "1e-22",
    "1e-23",
    "5e-324",
    "1e308",
    "1e400",
    "1e-400",
    "-1e400",
    "2.5e-3",
    "123456789e-30",
    "1.7976931348623157e308",
    "0e999",
    "-0e-999",
    "1e00000000001",
    # refused by float: the per-line path names them
    "e",
    "E",
    "1e",
    "e5",
    "-e5",
    ".e5",
    ".",
    "-",
    "+",
    "1e5e5",
    "1e5.3",
    "1e+-5",
    "1..2",
    "1.2.3",
    "--1",
    "+-1",
    "1-2",
    "1e5-",
    "1.5-e3",
]


def _float_or_none(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def test_chunks_are_whole_lines(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    rows = [" ".join(["1", *(_random_token(rng) for _ in range(5))]) for _ in range(400)]
    rows.append(" ".join(["2", *["-1.5e-3"] * 2000, "1", "2", "3", "4"]))  # one 16 KB line
    width = [len(r.split()) for r in rows]
    body = _body(rows[:-1])
    whole = fast.parse_numbers(body, 6, 1)
    long_line = _body(rows[-1:])
    long_whole = fast.parse_numbers(long_line, width[-1], 1)
    monkeypatch.setattr(fast, "CHUNK_BYTES", 100)
    chunked = fast.parse_numbers(body, 6, 1)
    long_chunked = fast.parse_numbers(long_line, width[-1], 1)
    assert whole is not None
    assert chunked is not None
    assert chunked.tobytes() == whole.tobytes()
    assert long_whole is not None
    assert long_chunked is not None
    assert long_chunked.tobytes() == long_whole.tobytes()
    assert fast.parse_numbers(_body([*rows[:-1], "1 2 3 4 5 x"]), 6, 1) is None
    assert fast.parse_numbers(_body([*rows[:-1], "1 2 3 4 5"]), 6, 1) is None


@pytest.mark.parametrize("token", TOKENS)
def test_each_token_is_float_or_refused(token: str) -> None:
    expected = _float_or_none(token)
    values = fast.parse_numbers(_body([f"7 1 {token} 2"]), 4, 1)
    if expected is None:
        assert values is None
    else:
        assert values is not None
        assert values[0, 2].tobytes() == np.float64(expected).tobytes(), (values[0, 2], expected)
        np.testing.assert_array_equal(values[0, [0, 1, 3]], [7.0, 1.0, 2.0])


def test_all_tokens_in_one_body_are_bit_identical() -> None:
    good = [t for t in TOKENS if _float_or_none(t) is not None]
    values = fast.parse_numbers(_body([f"3 {t}" for t in good]), 2, 1)
    assert values is not None
    expected = np.array([float(t) for t in good])
    bad = values[:, 1].view(np.int64) != expected.view(np.int64)
    assert not bad.any(), [good[i] for i in np.flatnonzero(bad)]


@pytest.mark.parametrize("token", ["1e2", "-1", "+1", "1.", ".1", "1.0", "1e0", "-0"])
def test_ids_with_a_sign_dot_or_exponent_are_left_to_the_per_line_path(token: str) -> None:
    assert fast.parse_numbers(_body(["1 2 3", f"4 {token} 5"]), 3, 2) is None


def test_white_space_inside_lines_is_any_run_of_spaces_and_tabs() -> None:
    body = np.frombuffer(b" 1\t2  3.5 \n\t4 5\t\t-6e1\t\n", dtype=np.uint8)
    values = fast.parse_numbers(body, 3, 2)
    assert values is not None
    np.testing.assert_array_equal(values, [[1, 2, 3.5], [4, 5, -60]])
    assert fast.parse_numbers(body[:-4].copy(), 3, 2) is None  # not newline-terminated
    short = np.frombuffer(b" 1 2 \n 3 4 5 6\n", dtype=np.uint8)
    assert fast.parse_numbers(short, 3, 2) is None  # 2 + 4 tokens: 6 = 2 lines * 3


@pytest.mark.parametrize(
    "row",
    [
        "1 2 3",
        "1 2 3 4 5",
        "1 2 3 x",
        "1 2 nan 4",
        "1 2 inf 4",
        "1 2 1.2.3 4",
        "1 2 1-2 4",
        "1 2 . 4",
        "1 2 - 4",
        "1 2 1e 4",
        "1 2 e5 4",
        "1 2 1e5e5 4",
        "1 2 --1 4",
        "-1 2 3 4",
        "1.0 2 3 4",
        "1 2e1 3 4",
        "+1 2 3 4",
    ],
)
def test_unusual_lines_are_left_to_the_per_line_path(row: str) -> None:
    assert fast.parse_numbers(_body(["1 2 3 4", row]), 4, 2) is None


@pytest.mark.parametrize(
    "text",
    [
        "V 1 2\r\nV 3 4\r\n",
        "  V 1 2\n",
        "V 1 2\n \nV 3 4\n",
        "V 1 2\n\u00e9 1\n",
        "A_TAG_OF_SEVENTEEN 1\n",
        "V 1 2\x0b3\n",
        "SEVENTEEN_BYTES_X\n",
    ],
    ids=["crlf", "indented", "white_line", "non_ascii", "long_tag", "vertical_tab", "bare_tag"],
)
def test_unusual_files_are_left_to_the_per_line_path(text: str) -> None:
    assert fast.group_lines(text.encode()) is None


def _assert_groups_are_the_per_line_groups(text: str) -> list[str]:
    """The fast path's groups of ``text`` equal the per-line path's; their tags."""
    quick = Source("f", text)
    with mock.patch.object(lines, "group_lines", return_value=None):
        slow = Source("f", text)
    assert list(quick.groups) == list(slow.groups)
    for tag, group in slow.groups.items():
        np.testing.assert_array_equal(quick.groups[tag].lines, group.lines)
        assert quick.groups[tag].tokens == group.tokens
    return list(quick.groups)


def test_groups_equal_the_per_line_groups() -> None:
    text = "# c\nB 1 2\n\nA 3\nB 4 5 6\n#x\nA_LONGER 7\nA 8\nSIXTEEN_BYTES_XX\tx\nA\n"
    tags = _assert_groups_are_the_per_line_groups(text)
    assert tags == ["B", "A", "A_LONGER", "SIXTEEN_BYTES_XX"]


@pytest.mark.parametrize("n_tags", [2, 300], ids=["two", "more_than_a_byte"])
def test_interleaved_groups_equal_the_per_line_groups(n_tags: int) -> None:
    text = "".join(f"T{k % n_tags} {k} {k}.5\n\n# {k}\n" for k in range(2 * n_tags + 1))
    _assert_groups_are_the_per_line_groups(text)


@pytest.mark.parametrize(
    "line",
    [
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0",
        "EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1 2",
        "EDGE_SE2 0 x 1 0 0 1 0 0 1 0 1",
        "EDGE_SE2 0 1 1 0 zero 1 0 0 1 0 1",
        "EDGE_SE2 0 1 1 0 1e999 1 0 0 1 0 1",
        "EDGE_SE2 0 -1 1 0 0 1 0 0 1 0 1",
        "EDGE_SE2 0 99999999999 1 0 0 1 0 0 1 0 1",
    ],
    ids=["short", "long", "id", "word", "overflow", "negative_id", "huge_id"],
)
def test_messages_are_the_per_line_paths(line: str) -> None:
    text = f"VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n{line}\n"
    with pytest.raises(PoseGraphError) as quick:
        Source("f.g2o", text).table("EDGE_SE2", 2, 9)
    with (
        mock.patch.object(lines, "group_lines", return_value=None),
        pytest.raises(PoseGraphError) as slow,
    ):
        Source("f.g2o", text).table("EDGE_SE2", 2, 9)
    print(quick.value)
    assert str(quick.value) == str(slow.value)
    assert str(quick.value).startswith("f.g2o:4: ")


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"], ids=["lf", "crlf", "cr"])
def test_files_read_as_text_mode_reads_them(newline: str, tmp_path: Path) -> None:
    text = "# c\nVERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n"
    path = tmp_path / "f.g2o"
    path.write_bytes(text.replace("\n", newline).encode())
    read = Source(path)
    assert all(group.body is not None for group in read.groups.values()), "the fast path"
    with mock.patch.object(lines, "group_lines", return_value=None):
        slow = Source(path, path.read_text(encoding="utf-8"))
    assert list(read.groups) == list(slow.groups)
    for tag, group in slow.groups.items():
        np.testing.assert_array_equal(read.groups[tag].lines, group.lines)
        assert read.groups[tag].tokens == group.tokens


def test_non_ascii_files_take_the_per_line_path(tmp_path: Path) -> None:
    path = tmp_path / "f.g2o"
    path.write_bytes("# caf\u00e9\r\nVERTEX_SE2 0 0 0 0\r\n".encode())
    group = Source(path).groups["VERTEX_SE2"]
    assert group.body is None
    np.testing.assert_array_equal(group.lines, [2])
    assert group.tokens == [["0", "0", "0", "0"]]
    assert Source("f", "V 1\ud800\n").groups["V"].tokens == [["1\ud800"]]


def test_undecodable_files_are_named_as_read_text_names_them(tmp_path: Path) -> None:
    path = tmp_path / "f.g2o"
    path.write_bytes(b"VERTEX_SE2 0 0 0 0\r\n\xff\n")
    with pytest.raises(UnicodeDecodeError) as decoding:
        path.read_text(encoding="utf-8")
    with pytest.raises(PoseGraphError) as reading:
        Source(path)
    assert str(reading.value) == f"{path}: cannot read: {decoding.value}"
