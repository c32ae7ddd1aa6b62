"""``--rate`` beside a CSV's time column (:mod:`testbench.recording.ingest_csv`): the two must agree.

With ``--rate HZ`` sample ``k`` is stamped ``round(k * 1e9 / HZ)`` ns and the time column is ignored
(a note says so) -- but a column that is all numbers is checked first: the median of its positive
intervals (each cell ``float(Decimal(text) * scale)`` ns, :func:`rate_times`) must give ``HZ``
within 1 % (:func:`check_rate_against_column`), else which one is right? A column that is not all
numbers, has no positive interval or a non-finite one is not judged. The whole-file reader holds
the column; the streamed CSV (:class:`RateColumn`, issue 24, item 4) decides the same from counts
(:mod:`testbench.recording.median_check`: the refusal is a monotone predicate of the median), and
finds the median's value only to name it in a refusal.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from decimal import Decimal
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from testbench.core.validate import is_number_text
from testbench.recording.ingest import IngestError
from testbench.recording.median_check import MonotoneCount, exact_median

FloatArray = NDArray[np.float64]


def rate_times(texts: Sequence[str], scale: int) -> FloatArray | None:
    """A block of a time column beside ``--rate`` in ns (float; ``scale`` ns per unit), or None if it
    is not all numbers."""
    if not all(is_number_text(t) for t in texts):
        return None  # a column that is not a time: --rate stands (the note says the column is ignored)
    return np.asarray([float(Decimal(x) * scale) for x in texts], dtype=np.float64)


def rate_disagrees(path: Path, rate_hz: float, med: float, unit: str, name: str) -> None:
    """Refuse ``--rate`` when the column's median positive interval ``med`` (ns) gives a rate more
    than 1 % away from it."""
    from testbench.recording.ingest_csv import shown

    column = 1e9 / med
    if abs(column - rate_hz) > 0.01 * rate_hz:
        raise IngestError(
            f"{path}: --rate {rate_hz:g} Hz disagrees with the time column {shown(name)} "
            f"({column:.4g} samples/s in {unit}); give one of them"
        )


def check_rate_against_column(path: Path, rate_hz: float, t: FloatArray, unit: str, name: str) -> None:
    """``--rate`` beside a time column (``t`` in ns): the two must agree within 1 % (module docstring)."""
    if len(t) < 2:
        return
    d = np.diff(t)
    d = d[d > 0]
    if len(d) == 0 or not np.all(np.isfinite(d)):
        return
    rate_disagrees(path, rate_hz, float(np.median(d)), unit, name)


class RateColumn:
    """:func:`check_rate_against_column` fed the column block by block, holding counts (module
    docstring). ``refused()`` is exactly whether the whole-file check refuses; :meth:`check` raises
    its message (the median found by :func:`~testbench.recording.median_check.exact_median` over the
    column read again, ``blocks()``)."""

    def __init__(self, rate_hz: float) -> None:
        r = rate_hz
        self.rate_hz = r
        self.numeric = True
        self.judged = True  # no non-finite positive interval
        self.n = 0  # positive intervals
        self.prev: float | None = None
        # abs(1e9/x - r) > 0.01 r is (r - 1e9/x > 0.01 r) or not (not (1e9/x - r > 0.01 r)): both
        # sides monotone non-decreasing in x (median_check)
        self.slow = MonotoneCount(lambda x: (r - 1e9 / x) > 0.01 * r)
        self.not_fast = MonotoneCount(lambda x: ~((1e9 / x - r) > 0.01 * r))

    def positive(self, t: FloatArray) -> FloatArray:
        """The positive intervals ending in the block ``t`` (the one before it carried)."""
        joined = t if self.prev is None else np.concatenate([[self.prev], t])
        if len(t):
            self.prev = float(t[-1])
        d = np.diff(joined)
        return d[d > 0]

    def feed(self, texts: Sequence[str], scale: int) -> None:
        if not self.numeric:
            return
        t = rate_times(texts, scale)
        if t is None:
            self.numeric = False
            return
        d = self.positive(t)
        if not np.all(np.isfinite(d)):
            self.judged = False
        if self.judged:
            self.n += len(d)
            self.slow.feed(d)
            self.not_fast.feed(d)

    def refused(self) -> bool:
        if not (self.numeric and self.judged and self.n):
            return False
        return self.slow.at_median(self.n) or not self.not_fast.at_median(self.n)

    def check(
        self, path: Path, blocks: Callable[[], Iterator[Sequence[str]]], scale: int, unit: str, name: str
    ) -> None:
        """Raise the whole-file reader's refusal when :meth:`refused`; ``blocks()``: the column's
        cells again, block by block."""
        if not self.refused():
            return

        def intervals() -> Iterator[FloatArray]:
            again = RateColumn(self.rate_hz)
            for texts in blocks():
                t = rate_times(texts, scale)
                assert t is not None
                yield again.positive(t)

        rate_disagrees(path, self.rate_hz, exact_median(intervals, self.n), unit, name)


def fixed_stamps(lo: int, hi: int, rate_hz: float) -> NDArray[np.int64]:
    """The stamps of samples ``lo .. hi-1`` at ``rate_hz`` (ns from sample 0), the whole-file reader's
    ``round(k * (1e9 / rate))`` element for element."""
    return np.round(np.arange(lo, hi) * (1e9 / rate_hz)).astype(np.int64)


__all__ = ["RateColumn", "check_rate_against_column", "fixed_stamps", "rate_disagrees", "rate_times"]
