"""Block conversions of CSV text without a Python call per cell or line (issue 24, item 4).

Each function here is a fast path: it converts a block only when every cell (or line) has the plain
form it checks (one regular expression over the block's joined text) and returns None otherwise, so that
the caller's per-cell conversion -- the one that names the line, column and value of a bad cell
(:mod:`testbench.recording.ingest_csv`) -- decides. Whatever a fast path accepts, the per-cell path
accepts and converts to the same value (tests/test_csv_numbers.py checks both on the same text).
"""

from __future__ import annotations

import operator
import re
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

#: Most digits of a cell a fast path takes (below 10**18 < 2**63: exact in int64).
MAX_DIGITS = 18
_INT64_MAX = 2**63 - 1


@lru_cache(maxsize=32)
def _fixed_point(decimals: int) -> re.Pattern[str]:
    """Lines of ``-?D+.F`` with exactly ``decimals`` digits F (none and no point when 0)."""
    frac = rf"\.[0-9]{{{decimals}}}" if decimals else ""
    cell = rf"-?[0-9]{{1,{MAX_DIGITS - decimals}}}{frac}"
    return re.compile(rf"{cell}(?:\n{cell})*")


def fixed_point_ns(texts: Sequence[str], scale: int) -> np.ndarray | None:
    """Time stamps ``texts`` times ``scale`` (ns per unit, a power of ten) as int64, exactly.

    The block is converted when every cell is ``[-]digits[.digits]`` with the same number of
    decimals, at most as many as ``scale`` has zeros (so the product is an integer: what
    ``Decimal(text) * scale`` gives, no rounding), at most :data:`MAX_DIGITS` digits, and every
    product within int64; else None.
    """
    if not texts:
        return None
    first = texts[0]
    dot = first.find(".")
    decimals = 0 if dot < 0 else len(first) - dot - 1
    zeros = len(str(scale)) - 1
    if 10**zeros != scale or decimals > zeros or decimals >= MAX_DIGITS:
        return None
    joined = "\n".join(texts)
    if _fixed_point(decimals).fullmatch(joined) is None:
        return None
    units = np.fromstring(joined.replace(".", "") if decimals else joined, dtype=np.int64, sep="\n")
    if len(units) != len(texts):  # cannot happen after the match; never trust it silently
        return None
    factor = 10 ** (zeros - decimals)
    if factor > 1 and int(np.max(np.abs(units))) > _INT64_MAX // factor:
        return None  # beyond the int64 ns range: the per-cell path names the cell
    return units * factor


_BLANK_OR_HASH = "# \t\n\r\v\f"  # a line starting otherwise holds data (and "" is in every string)
#: First characters (``ln[:1]``) of a line that may be blank or a comment ("": an empty line).
_MAYBE_DROPPED = frozenset(_BLANK_OR_HASH) | {""}
_FIRST = operator.itemgetter(slice(None, 1))


def kept_lines(chunk: list[str], start: int) -> list[tuple[int, str]]:
    """(line number, text) of the lines of ``chunk`` (numbered from ``start``) that hold data: blank
    lines and ``#`` comments dropped.

    A chunk none of whose lines is empty or starts with a blank or ``#`` keeps every line (looked at
    and numbered in C); otherwise each line is looked at.
    """
    if _MAYBE_DROPPED.isdisjoint(map(_FIRST, chunk)):
        return list(zip(range(start, start + len(chunk)), chunk, strict=True))
    return [
        (k, ln)
        for k, ln in enumerate(chunk, start)
        if ln[:1] not in _BLANK_OR_HASH or ((s := ln.lstrip()) and s[0] != "#")
    ]


def unquoted_cells(cells: list[str]) -> list[str] | None:
    """``cells`` without their quotes when each is unquoted or a whole quoted field with no quote
    inside (``"0.5"``: what :mod:`csv` reads as ``0.5``); None when any is not (a stray or doubled
    quote: :mod:`csv` decides, and names the line)."""
    if '"' not in "".join(cells):
        return cells
    if not all(len(c) >= 2 and c[0] == '"' == c[-1] for c in cells):
        return None
    inner = [c[1:-1] for c in cells]
    return None if '"' in "".join(inner) else inner
