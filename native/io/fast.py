"""The fast path of `Source`: lines grouped by tag and numbers converted from the bytes of
the file with numpy, for files made of plain ASCII lines of decimal numbers.

Anything else (a carriage return or another line break ``str.splitlines`` knows, non-ASCII
text, indented lines, a tag longer than `MAX_FAST_TAG` bytes, a token that is not a plain
decimal number, a line with a wrong token count) makes these functions return None, and
`Source` takes its per-line path, which names the line and the problem: the fast path
never raises and never decides an error message. (`Source` translates CR and CRLF line
ends first, as text mode does.)

Numbers are converted exactly as ``float`` does (correctly rounded), a chunk of whole lines
at a time. A one-byte token is a digit (or refused); the others are located by their marks
(sign, dot, exponent) and are ``m * 10^k`` with an integer mantissa ``m`` of at most 16
digits, read eight digits at a time from 8-byte words; when ``m < 2^53`` and ``|k| <= 22``
both are exact doubles and one IEEE multiplication or division rounds correctly (Clinger's
fast path); the few other tokens go through ``float``.

Reference: W. D. Clinger, "How to read floating point numbers accurately", PLDI 1990.
"""

from __future__ import annotations

import numpy as np

MAX_FAST_TAG = 16
"""Longest tag [bytes] the fast grouping handles (the formats' longest is 11)."""

WORD_DIGITS = 8
"""Digits read from one 8-byte word at once; a mantissa of up to two words (16 digits) is
converted without ``float``."""

CHUNK_BYTES = 96 * 1024
"""Bytes of a body converted at once (whole lines): the temporaries of one chunk stay in the
cache, and the next chunk reuses their memory. Larger chunks cost less Python per byte, but
past about this size their temporaries are handed back to the system and faulted in again
for the next chunk (glibc's allocator), which costs more."""

CLINGER_MAX_POWER = 22
"""Largest ``|k|`` with ``10^k`` an exact double."""

_SPACE, _TAB, _NEWLINE = 32, 9, 10
_POW10 = 10.0 ** np.arange(CLINGER_MAX_POWER + 1)
_TAG_MASK = np.where(np.arange(MAX_FAST_TAG) < np.arange(MAX_FAST_TAG + 1)[:, None], 255, 0).astype(
    np.uint8
)
"""Row ``n``: the first ``n`` bytes of a tag window kept, the others zeroed."""


def group_lines(data: bytes) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Lines of the file ``data`` grouped by tag: per tag (in order of first appearance),
    the 1-based line numbers (k,) and the bytes after the tag of those lines, each line
    ending in a newline (uint8); None where the file is not plain (module docstring). Blank
    lines and lines starting with ``#`` are skipped."""
    if not data.isascii():
        return None
    size = len(data) + (not data.endswith(b"\n"))
    # the file, newline-terminated, then newlines that tag windows may read past its end;
    # one writable copy, of which the bodies are views (fresh memory is what costs most)
    padded = np.empty(size + MAX_FAST_TAG + 1, dtype=np.uint8)
    padded[: len(data)] = np.frombuffer(data, dtype=np.uint8)
    padded[len(data) :] = _NEWLINE
    buf = padded[:size]
    flags = buf < 32
    n_control = np.count_nonzero(flags)
    ends = np.flatnonzero(np.equal(buf, _NEWLINE, out=flags))
    if n_control != ends.size and n_control - ends.size != np.count_nonzero(buf == _TAB):
        return None  # control characters (str.splitlines breaks more lines)
    starts = np.concatenate([[0], ends[:-1] + 1])
    blank = starts == ends
    first = buf[np.minimum(starts, buf.size - 1)]
    content = ~blank & (first != ord("#"))
    if ((first == _SPACE) | (first == _TAB))[content].any():
        return None  # an indented line (or one of white space only): the per-line path
    rows = np.flatnonzero(content)
    if rows.size == 0:
        return {}
    # the tag and the byte after it
    window = np.lib.stride_tricks.sliding_window_view(padded, MAX_FAST_TAG + 1)[starts[rows]]
    is_break = window <= _SPACE  # blank or newline: the other control bytes are refused
    tag_len = is_break.argmax(axis=1)
    if not is_break[np.arange(rows.size), tag_len].all():
        return None  # a tag longer than MAX_FAST_TAG
    keys = (window[:, :MAX_FAST_TAG] & _TAG_MASK[tag_len]).view(f"S{MAX_FAST_TAG}").ravel()
    # lines come in runs of one tag: the tags of the runs' first lines decide
    run = np.flatnonzero(np.concatenate([[True], keys[1:] != keys[:-1]]))
    unique, first_run, run_inverse = np.unique(keys[run], return_index=True, return_inverse=True)
    inverse = np.repeat(run_inverse.ravel(), np.diff(np.append(run, rows.size)))
    tag_end = starts[rows] + tag_len
    groups: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    labels = None
    for g in np.argsort(first_run, kind="stable").tolist():
        mine = np.flatnonzero(inverse == g)
        lines = rows[mine]
        if lines[-1] - lines[0] == lines.size - 1:  # one run of lines: blank its tags
            body = buf[tag_end[mine[0]] : ends[lines[-1]] + 1]
            tag = starts[lines[1:]]
            for _ in range(int(tag_len[mine[0]])):
                buf[tag] = _SPACE
                tag += 1
        else:  # interleaved with other tags: the bytes labelled with this group
            if labels is None:
                labels = _byte_groups(starts, ends, rows, tag_end, inverse, unique.size)
            body = buf[labels == g]  # long runs: faster than compress, no index array
        groups[unique[g].decode("ascii")] = (lines + 1, body)
    return groups


def _byte_groups(
    starts: np.ndarray,
    ends: np.ndarray,
    rows: np.ndarray,
    tag_end: np.ndarray,
    group: np.ndarray,
    n_groups: int,
) -> np.ndarray:
    """Per byte of the file: the group of its line's bytes after the tag (up to the
    newline), ``n_groups`` for tags and skipped lines; from the line ``starts`` and
    ``ends`` (newlines) of all lines, and ``tag_end`` and ``group`` of the ``rows`` read."""
    split = ends + 1  # a skipped line is tag only
    split[rows] = tag_end
    code = np.full(2 * starts.size, n_groups, dtype=np.uint8 if n_groups < 255 else np.int64)
    code[2 * rows + 1] = group
    lengths = np.empty(2 * starts.size, dtype=np.int64)
    lengths[0::2] = split - starts
    lengths[1::2] = ends + 1 - split
    return np.repeat(code, lengths)


_DOT, _MINUS, _PLUS = ord("."), ord("-"), ord("+")
_SPACE_CLASS, _NEWLINE_CLASS, _DOT_CLASS, _SIGN_CLASS, _EXP_CLASS, _OTHER_CLASS = range(1, 7)
_CLASS = np.full(256, _OTHER_CLASS, dtype=np.uint8)
"""Class of each byte: 0 for a digit, then blank, newline, dot, sign, exponent, other (the
marks dot, sign and exponent last, so that ``>= _DOT_CLASS`` finds them)."""
_CLASS[ord("0") : ord("9") + 1] = 0
_CLASS[[_SPACE, _TAB]] = _SPACE_CLASS
_CLASS[_NEWLINE] = _NEWLINE_CLASS
_CLASS[_DOT] = _DOT_CLASS
_CLASS[[_MINUS, _PLUS]] = _SIGN_CLASS
_CLASS[[ord("e"), ord("E")]] = _EXP_CLASS
_DIGIT_BYTES = 0x0F0F0F0F0F0F0F0F
_DIGIT_MASK = np.array(
    [0] + [(_DIGIT_BYTES << (8 * (8 - n))) & (2**64 - 1) for n in range(1, 9)], dtype=np.uint64
)
"""The low nibbles of the last ``n`` bytes of a little-endian 8-byte word, ``n = 0 .. 8``."""
_POW10_INT = 10 ** np.arange(2 * WORD_DIGITS + 1, dtype=np.uint64)


def _eight_digits(words: np.ndarray) -> np.ndarray:
    """The numbers (uint64) written by 8-byte little-endian ``words`` of digit values 0..9,
    the first byte the most significant digit.

    Reference: D. Lemire, "Number parsing at a gigabyte per second", Softw. Pract. Exp.
    51(8), 2021 (``parse_eight_digits_unrolled``).
    """
    words = words * np.uint64(10) + (words >> np.uint64(8))
    pairs = np.uint64(0x000000FF000000FF)
    return (
        (words & pairs) * np.uint64(100 + (1000000 << 32))
        + ((words >> np.uint64(16)) & pairs) * np.uint64(1 + (10000 << 32))
    ) >> np.uint64(32)


def _digits(words: np.ndarray, end: np.ndarray, count: np.ndarray) -> np.ndarray:
    """The numbers (uint64) written by the ``count`` (0 .. 16) digits before byte ``end`` of
    a body; ``words[j]`` is the 8-byte word of body bytes ``j - 8 .. j - 1``."""
    out = _eight_digits(words[end] & _DIGIT_MASK[np.minimum(count, WORD_DIGITS)])
    long = np.flatnonzero(count > WORD_DIGITS)
    if long.size:
        high = words[end[long] - WORD_DIGITS] & _DIGIT_MASK[count[long] - WORD_DIGITS]
        out[long] += _eight_digits(high) * _POW10_INT[WORD_DIGITS]
    return out


def parse_numbers(body: np.ndarray, width: int, n_ids: int) -> np.ndarray | None:
    """Values (k, width) of the ``k`` newline-terminated lines ``body`` (uint8, each line
    starting with white space, as the bytes after a tag do), each of exactly ``width``
    decimal tokens, the first ``n_ids`` of them digits only; None otherwise (the caller then
    names the problem).

    A token is ``[sign] digits [. digits] [e [sign] digits]`` (a digit before or after the
    dot), converted here by Clinger's fast path where it applies; ``float`` converts the
    others (None if it refuses: a misplaced sign, two dots, no digit ...). The body is
    converted `CHUNK_BYTES` at a time (whole lines).
    """
    out = np.empty((np.count_nonzero(body == _NEWLINE), width))
    lo = row = 0
    while lo < body.size:
        hi = _line_end(body, lo + CHUNK_BYTES)
        rows = _parse_chunk(body[lo:hi], width, n_ids, out[row:])
        if rows is None:
            return None
        lo, row = hi, row + rows
    return out


def _line_end(body: np.ndarray, at: int) -> int:
    """One past the first newline of ``body`` at or after byte ``at``; else its size."""
    step = 4096
    while at < body.size:
        found = np.flatnonzero(body[at : at + step] == _NEWLINE)
        if found.size:
            return at + int(found[0]) + 1
        at += step
    return body.size


def _parse_chunk(body: np.ndarray, width: int, n_ids: int, out: np.ndarray) -> int | None:
    """`parse_numbers` of whole lines, into the first rows of ``out``; how many lines."""
    cls = _CLASS.take(body)
    if cls[-1] != _NEWLINE_CLASS or cls[0] > _NEWLINE_CLASS or cls.max() > _EXP_CLASS:
        return None  # letters (nan, inf, a typo) or another byte: the per-line path decides
    newline = cls == _NEWLINE_CLASS
    k = int(np.count_nonzero(newline))
    space = (cls - np.uint8(_SPACE_CLASS)) < 2  # blank or newline
    edges = np.flatnonzero(space[:-1] != space[1:]) + 1  # white space to token and back
    starts, ends = edges[0::2], edges[1::2]  # ends: one past the token
    n = starts.size
    if n != k * width:
        return None
    if not newline[ends[width - 1 :: width]].all():  # a line's last token not at its newline
        found = np.searchsorted(starts, np.flatnonzero(newline))
        if (found != width * np.arange(1, k + 1)).any():
            return None  # a line with another token count
    values = out[:k].reshape(n)
    short = (ends - starts) == 1  # one byte: a digit (w10000's "0" and "1") or refused
    one = starts[short]
    if (cls[one] != 0).any():
        return None  # a lone sign, dot or e
    values[short] = body[one] - np.uint8(ord("0"))
    longer = np.flatnonzero(~short)
    if longer.size:
        mark_at = np.flatnonzero(cls >= _DOT_CLASS)
        first, last = starts[longer], ends[longer]
        mark_token = np.searchsorted(first, mark_at, "right") - 1  # among the longer ones
        if n_ids and (longer[mark_token] % width < n_ids).any():
            return None  # an id with a sign, a dot or an exponent
        converted = _convert(body, cls, first, last, mark_at, mark_token)
        if converted is None:
            return None
        values[longer] = converted
    return k


def _convert(
    body: np.ndarray,
    cls: np.ndarray,
    starts: np.ndarray,
    ends: np.ndarray,
    mark_at: np.ndarray,
    mark_token: np.ndarray,
) -> np.ndarray | None:
    """Values (n,) of the tokens ``body[starts:ends]``, whose marks (signs, dots, exponents)
    are at ``mark_at`` in tokens ``mark_token``; None if ``float`` refuses one."""
    n = starts.size
    mark_cls = cls[mark_at]
    special = np.zeros(n, dtype=bool)  # tokens float converts
    # where the mantissa ends: at the exponent, else at the token's end
    is_exp = mark_cls == _EXP_CLASS
    exp_token, exp_at = mark_token.compress(is_exp), mark_at.compress(is_exp)
    if exp_token.size:
        mantissa_end = ends.copy()
        mantissa_end[exp_token] = exp_at
        special[exp_token[1:][np.diff(exp_token) == 0]] = True  # two exponents
    else:
        mantissa_end = ends
    # where the integer digits end: at the dot, else where the mantissa ends
    is_dot = mark_cls == _DOT_CLASS
    dot_token, dot_at = mark_token.compress(is_dot), mark_at.compress(is_dot)
    int_end = mantissa_end.copy()
    int_end[dot_token] = dot_at
    special[dot_token[1:][np.diff(dot_token) == 0]] = True  # two dots
    is_sign = mark_cls == _SIGN_CLASS
    sign_token, sign_at = mark_token.compress(is_sign), mark_at.compress(is_sign)
    leading = sign_at == starts[sign_token]
    if exp_token.size:
        special[dot_token[dot_at > mantissa_end[dot_token]]] = True  # a dot in the exponent
        after_exp = sign_at == mantissa_end[sign_token] + 1
        special[sign_token[~leading & ~after_exp]] = True  # a sign inside a number
    else:
        special[sign_token[~leading]] = True
    signed = np.zeros(n, dtype=bool)
    signed[sign_token[leading]] = True
    n_int = int_end - starts - signed
    n_frac = mantissa_end - int_end
    n_frac -= 1
    np.maximum(n_frac, 0, out=n_frac)
    n_mantissa = n_int + n_frac
    special |= (n_mantissa - 1).astype(np.uint64) >= 2 * WORD_DIGITS  # none, or too many
    special |= n_int < 0
    np.clip(n_int, 0, 2 * WORD_DIGITS, out=n_int)
    np.minimum(n_frac, 2 * WORD_DIGITS, out=n_frac)
    words = _words(body)
    mantissa = _mantissa(words, int_end, n_int, mantissa_end, n_frac)
    special |= mantissa >= np.uint64(2**53)
    values = mantissa.astype(np.float64)
    if exp_token.size:
        power = -n_frac  # the value is mantissa * 10^power
        exp_sign = np.zeros(n, dtype=bool)
        exp_sign[sign_token[after_exp]] = True
        n_exp = ends[exp_token] - exp_at - 1 - exp_sign[exp_token]
        special[exp_token[(n_exp <= 0) | (n_exp > WORD_DIGITS)]] = True
        e = _digits(words, ends[exp_token], np.clip(n_exp, 0, WORD_DIGITS)).astype(np.int64)
        power[exp_token] += np.where(body[exp_at + 1] == _MINUS, -e, e)
        special |= np.abs(power) > CLINGER_MAX_POWER
        np.clip(power, -CLINGER_MAX_POWER, CLINGER_MAX_POWER, out=power)
        up = power > 0
        values /= _POW10[np.where(up, 0, -power)]
        values[up] *= _POW10[power[up]]
    else:
        special |= n_frac > CLINGER_MAX_POWER
        values /= _POW10.take(np.minimum(n_frac, CLINGER_MAX_POWER))
    minus = sign_token[leading]
    minus = minus[body[sign_at[leading]] == _MINUS]
    values[minus] = -values[minus]
    return _by_float(values, special, body, starts, ends)


def _words(body: np.ndarray) -> np.ndarray:
    """``words[j]``: the little-endian 8-byte word of body bytes ``j - 8 .. j - 1`` (zeros
    before the body), shape (body.size + 1,), a strided view of one padded copy."""
    padded = np.concatenate([np.zeros(WORD_DIGITS, dtype=np.uint8), body])
    return np.ndarray((body.size + 1,), dtype="<u8", buffer=padded, strides=(1,))


def _mantissa(
    words: np.ndarray,
    int_end: np.ndarray,
    n_int: np.ndarray,
    mantissa_end: np.ndarray,
    n_frac: np.ndarray,
) -> np.ndarray:
    """The integer mantissas (uint64): the ``n_int`` digits before ``int_end`` followed by
    the ``n_frac`` digits before ``mantissa_end`` (at most 16 in all)."""
    mantissa = _digits(words, int_end, n_int)
    fraction = np.flatnonzero(n_frac)
    if fraction.size:
        mantissa[fraction] *= _POW10_INT[n_frac[fraction]]
        mantissa[fraction] += _digits(words, mantissa_end[fraction], n_frac[fraction])
    return mantissa


def _by_float(
    values: np.ndarray, special: np.ndarray, body: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray | None:
    """``values`` with the ``special`` tokens (long or extreme, and malformed ones) converted
    by ``float`` instead; None when ``float`` refuses one."""
    for t in np.flatnonzero(special):
        try:
            values[t] = float(body[starts[t] : ends[t]].tobytes())
        except ValueError:
            return None
    return values
