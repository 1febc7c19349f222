"""The fast path of `Source`: lines grouped by tag and numbers converted from the bytes of
the file with numpy, for files made of plain ASCII lines of decimal numbers.

Anything else (a carriage return or another line break ``str.splitlines`` knows, non-ASCII
text, indented lines, a tag longer than `MAX_FAST_TAG` bytes, a token that is not a plain
decimal number, a line with a wrong token count) makes these functions return None, and
`Source` takes its per-line path, which names the line and the problem: the fast path
never raises and never decides an error message.

Numbers are converted exactly as ``float`` does (correctly rounded): a token whose decimal
mantissa has at most 18 digits is ``m * 10^k`` with an integer ``m``; when ``m < 2^53``
and ``|k| <= 22`` both are exact doubles and one IEEE multiplication or division rounds
correctly (Clinger's fast path); the few other tokens go through ``float``.

Reference: W. D. Clinger, "How to read floating point numbers accurately", PLDI 1990.
"""

from __future__ import annotations

import numpy as np

MAX_FAST_TAG = 16
"""Longest tag [bytes] the fast grouping handles (the formats' longest is 11)."""

MAX_MANTISSA_DIGITS = 18
"""Most mantissa digits of a token converted without ``float``: ``9.99e17 < 2^63``."""

CLINGER_MAX_POWER = 22
"""Largest ``|k|`` with ``10^k`` an exact double."""

_SPACE, _TAB, _NEWLINE = 32, 9, 10
_POW10 = 10.0 ** np.arange(CLINGER_MAX_POWER + 1)


def group_lines(text: str) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """Lines grouped by tag: per tag (in order of first appearance), the 1-based line
    numbers (k,) and the bytes after the tag of those lines, each line ending in a newline
    (uint8); None where the file is not plain (module docstring). Blank lines and lines
    starting with ``#`` are skipped."""
    try:
        raw = text.encode("ascii")
    except UnicodeEncodeError:
        return None
    if not raw.endswith(b"\n"):
        raw += b"\n"
    buf = np.frombuffer(raw, dtype=np.uint8)
    if ((buf < 32) & (buf != _TAB) & (buf != _NEWLINE)).any() or (buf >= 128).any():
        return None  # control characters (str.splitlines breaks more lines) or non-ASCII
    ends = np.flatnonzero(buf == _NEWLINE)
    starts = np.concatenate([[0], ends[:-1] + 1])
    blank = starts == ends
    first = buf[np.minimum(starts, buf.size - 1)]
    content = ~blank & (first != ord("#"))
    if ((first == _SPACE) | (first == _TAB))[content].any():
        return None  # an indented line (or one of white space only): the per-line path
    rows = np.flatnonzero(content)
    is_space = (buf == _SPACE) | (buf == _TAB) | (buf == _NEWLINE)
    breaks = np.flatnonzero(is_space)
    tag_end = breaks[np.searchsorted(breaks, starts[rows])]
    tag_len = tag_end - starts[rows]
    if tag_len.size and tag_len.max() > MAX_FAST_TAG:
        return None
    padded = np.concatenate([buf, np.zeros(MAX_FAST_TAG, dtype=np.uint8)])
    window = padded[starts[rows, None] + np.arange(MAX_FAST_TAG)]
    window[np.arange(MAX_FAST_TAG) >= tag_len[:, None]] = 0
    keys = np.ascontiguousarray(window).view(f"S{MAX_FAST_TAG}").ravel()
    unique, first_row, inverse = np.unique(keys, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    groups: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for g in np.argsort(first_row, kind="stable"):
        mine = np.flatnonzero(inverse == g)
        lines = rows[mine]
        if lines[-1] - lines[0] == lines.size - 1:  # one run of lines: copy it, blank the tags
            lo = tag_end[mine[0]]
            body = buf[lo : ends[lines[-1]] + 1].copy()
            width = int(tag_len[mine[0]])
            body[(starts[lines[1:], None] - lo + np.arange(width)).ravel()] = _SPACE
        else:  # interleaved with other tags: gather each line's bytes after its tag
            lo, hi = tag_end[mine], ends[lines] + 1
            lengths = hi - lo
            offsets = np.repeat(lo - (np.cumsum(lengths) - lengths), lengths)
            body = buf[np.arange(int(lengths.sum())) + offsets]
        groups[unique[g].decode("ascii")] = (lines + 1, body)
    return groups


_SPACE_CLASS, _DIGIT, _DOT, _SIGN, _EXPONENT, _OTHER = range(6)
_CLASS = np.full(256, _OTHER, dtype=np.uint8)
_CLASS[[_SPACE, _TAB, _NEWLINE]] = _SPACE_CLASS
_CLASS[ord("0") : ord("9") + 1] = _DIGIT
_CLASS[ord(".")] = _DOT
_CLASS[[ord("-"), ord("+")]] = _SIGN
_CLASS[[ord("e"), ord("E")]] = _EXPONENT


def parse_numbers(body: np.ndarray, width: int, n_ids: int) -> np.ndarray | None:
    """Values (k, width) of the ``k`` newline-terminated lines ``body`` (uint8), each of
    exactly ``width`` plain decimal tokens, the first ``n_ids`` of them digits only; None
    otherwise (the caller then names the problem).

    A token is ``[sign] digits [. digits]`` (at least one digit), converted here, or one
    with an exponent, converted by ``float`` (None if it refuses).
    """
    newlines = np.flatnonzero(body == _NEWLINE)
    k = newlines.size
    if k == 0:
        return np.zeros((0, width))
    cls = _CLASS[body]
    if (cls == _OTHER).any():
        return None  # letters (nan, inf, a typo): the per-line path decides
    space = cls == _SPACE_CLASS
    edge = np.diff(space.view(np.int8), prepend=np.int8(1), append=np.int8(1))
    starts = np.flatnonzero(edge == -1)  # white space to token
    ends = np.flatnonzero(edge == 1)  # token to white space (one past the token)
    n = starts.size
    token = np.cumsum(edge[:-1] == -1, dtype=np.int32) - 1  # token of each byte (or the last)
    if n != k * width or (token[newlines] != width * np.arange(1, k + 1) - 1).any():
        return None  # a line with another token count
    is_digit = cls == _DIGIT
    before = np.zeros(body.size + 1, dtype=np.int32)  # digits before each byte
    np.cumsum(is_digit, out=before[1:])
    first_digit = before[starts]
    n_digits = before[ends] - first_digit
    special = np.zeros(n, dtype=bool)  # tokens float converts
    exponents = np.flatnonzero(cls == _EXPONENT)
    special[token[exponents]] = True
    signs = np.flatnonzero(cls == _SIGN)
    sign_token = token[signs]
    if ((signs != starts[sign_token]) & ~special[sign_token]).any():
        return None  # a sign inside a number
    dots = np.flatnonzero(cls == _DOT)
    dot_token = token[dots]
    plain_dots = ~special[dot_token]
    if (np.diff(dot_token[plain_dots]) == 0).any() or ((n_digits == 0) & ~special).any():
        return None  # two dots, or no digit
    if n_ids:
        column = np.arange(n).reshape(k, width)[:, :n_ids].ravel()
        odd = np.zeros(n, dtype=bool)
        odd[sign_token] = odd[dot_token] = True
        if (odd[column] | special[column]).any():
            return None  # an id with a sign, a dot or an exponent
    n_frac = np.zeros(n, dtype=np.int64)
    n_frac[dot_token[plain_dots]] = before[ends[dot_token[plain_dots]]] - before[dots[plain_dots]]
    long = n_digits > MAX_MANTISSA_DIGITS
    special |= long | (n_frac > CLINGER_MAX_POWER)
    # place of each digit in its token's mantissa (exponent digits count too: those
    # tokens are special and their value is replaced below)
    total = int(before[-1])
    place = np.repeat(first_digit + n_digits - 1, n_digits)
    place -= np.arange(total, dtype=np.int32)
    np.minimum(place, MAX_MANTISSA_DIGITS - 1, out=place)
    terms = (body[is_digit] - ord("0")) * _POW10.take(place)  # digit * 10^place, exact
    has = n_digits > 0
    mantissa = np.zeros(n)
    mantissa[has] = np.add.reduceat(terms, first_digit[has]) if total else 0.0
    special |= mantissa >= 2.0**53
    values = mantissa / _POW10[np.minimum(n_frac, CLINGER_MAX_POWER)]
    values[body[starts] == ord("-")] *= -1.0
    for t in np.flatnonzero(special):  # exponents, long or extreme tokens: float itself
        try:
            values[t] = float(body[starts[t] : ends[t]].tobytes())
        except ValueError:
            return None
    return values.reshape(k, width)
