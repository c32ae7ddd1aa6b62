"""Whether a column's median lies in a range, in constant memory, exactly as NumPy's median would say.

The CSV reader's unit check refuses ``0.5 < median |a| < 2 m/s^2`` (``g`` read as ``m/s^2``) and
``5 < median |a| / g < 15`` (the other way round). Holding ``|a|`` for NumPy's median costs 8 bytes a
sample; a streamed CSV's pass 1 (:mod:`testbench.recording.ingest_csv_stream`) decides instead from
counts (issue 24, item 4: bounded memory at any length):

- each side of a range is a *monotone* predicate ``Q`` of the value (``x > 0.5``, ``x / g >= 15``:
  false below a point, true above it, also in floating point);
- for ``n`` values, NumPy's median is the middle one (``n`` odd) or the mean of the two middle ones
  ``x_(k-1), x_(k)`` with ``k = n // 2``; so ``Q(median)`` follows from how many values satisfy ``Q``,
  except when exactly ``k`` do -- then the two middle values are the largest value failing ``Q``
  and the smallest satisfying it, both kept, and the median is their mean as NumPy takes it
  (``(a + b) / 2`` lies between ``a`` and ``b``, so a monotone ``Q`` is decided by the counts in the
  other cases);
- a NaN anywhere makes NumPy's median NaN: no range holds it.

Only when the median *is* in a range (the file is refused) is its value needed, for the message:
:func:`exact_median` finds it by radix selection on the values' bit patterns, re-reading the column
(a few extra passes, 16 bits at a time) and holding at most the candidates of one bucket.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class MonotoneCount:
    """How many values satisfy a monotone predicate ``above(x)``, the smallest that does and the
    largest that does not (module docstring)."""

    def __init__(self, above: Callable[[FloatArray], NDArray[np.bool_]]) -> None:
        self.above = above
        self.true = 0
        self.min_true = np.inf
        self.max_false = -np.inf

    def feed(self, x: FloatArray) -> None:
        mask = self.above(x)
        t = int(np.count_nonzero(mask))
        self.true += t
        if t:
            self.min_true = min(self.min_true, float(np.min(x[mask])))
        if t < len(x):
            self.max_false = max(self.max_false, float(np.max(x[~mask])))

    def at_median(self, n: int) -> bool:
        """``above(median)`` for the ``n`` values fed (no NaN among them)."""
        k = n // 2
        if n % 2:
            return self.true >= n - k
        if self.true != k:
            return self.true > k
        mid = float(np.mean(np.array([self.max_false, self.min_true])))  # NumPy's mean of the pair
        return bool(self.above(np.array([mid]))[0])


class RangeCheck:
    """``lo < f(median) < hi`` for a monotone ``f`` (``f(x) = x`` or ``x / g``), fed block by block."""

    def __init__(self, f: Callable[[FloatArray], FloatArray], lo: float, hi: float) -> None:
        self.above_lo = MonotoneCount(lambda x: f(x) > lo)
        self.at_or_above_hi = MonotoneCount(lambda x: f(x) >= hi)
        self.n = 0
        self.nan = False

    def feed(self, x: FloatArray) -> None:
        x = np.asarray(x, dtype=np.float64)
        self.n += len(x)
        if np.isnan(x).any():
            self.nan = True
        if not self.nan:
            self.above_lo.feed(x)
            self.at_or_above_hi.feed(x)

    def holds(self) -> bool:
        """Whether NumPy's median of every value fed satisfies ``lo < f(median) < hi``."""
        if self.nan or self.n == 0:
            return False
        return self.above_lo.at_median(self.n) and not self.at_or_above_hi.at_median(self.n)


def _select(blocks: Callable[[], Iterable[FloatArray]], rank: int) -> float:
    """The ``rank``-th smallest (0-based) of non-negative, non-NaN values, by radix selection on their
    IEEE bit patterns (in order for non-negative doubles), 16 bits a pass; the candidates sorted once
    they fit in a million."""
    prefix, shift, r = 0, 64, rank
    while shift:
        shift -= 16
        counts = np.zeros(1 << 16, dtype=np.int64)
        picked: list[NDArray[np.uint64]] = []
        total = 0
        for x in blocks():
            bits = np.asarray(x, dtype=np.float64).view(np.uint64)
            if shift < 48:
                bits = bits[(bits >> np.uint64(shift + 16)) == np.uint64(prefix)]
            counts += np.bincount(
                ((bits >> np.uint64(shift)) & np.uint64(0xFFFF)).astype(np.int64), minlength=1 << 16
            )
            if total <= 1 << 20:
                picked.append(bits)
                total += len(bits)
        if total <= 1 << 20:  # every candidate held: sort them
            return float(np.sort(np.concatenate(picked)).view(np.float64)[r])
        ends = np.cumsum(counts)
        bucket = int(np.searchsorted(ends, r, side="right"))
        r -= int(ends[bucket - 1]) if bucket else 0
        prefix = (prefix << 16) | bucket
    return float(np.array([prefix], dtype=np.uint64).view(np.float64)[0])


def exact_median(blocks: Callable[[], Iterator[FloatArray]], n: int) -> float:
    """NumPy's median of the ``n`` non-negative values that ``blocks()`` yields (fresh each call)."""
    k = n // 2
    if n % 2:
        return _select(blocks, k)
    return float(np.mean(np.array([_select(blocks, k - 1), _select(blocks, k)])))


__all__ = ["MonotoneCount", "RangeCheck", "exact_median"]
