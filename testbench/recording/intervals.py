"""A recording's clock from its sample intervals, in memory bounded by their distinct values.

:func:`timing` fills an ingest report's rate, jitter and gap fields and returns the estimators'
``dt``. Every statistic it reports is a function of the multiset of intervals
``d_k = t_{k+1} - t_k`` (integer ns), so :class:`IntervalStats` keeps that multiset as sorted
distinct values with counts, fed block by block: a streamed CSV (pass 1,
:mod:`testbench.recording.ingest_csv_stream`) never holds its time stamps, and a recording read
whole gives the same numbers bit for bit, because it goes through the same class (issue 24, item 4).

Its memory is that of the distinct intervals (16 bytes each), not of the samples: a logger's clock is
quantised (a 1 kHz clock stamped in ns with +-20 us of jitter has at most 40,001 distinct intervals,
whatever the length; one stamped in us, at most 41). Only a file whose every interval differs
(random stamps) holds one value per sample, as before.

Definitions (the report's fields; ``N`` intervals, ``med`` their median):

- ``med``: NumPy's median (the middle value, or the mean of the two middle values as NumPy takes it);
- jitter: the population standard deviation ``sqrt(sum c_v (v - mean)^2 / N)`` with the exact mean
  ``(t_last - t_first) / N``, summed over the distinct values ``v`` with counts ``c_v`` (NumPy's
  ``std`` of the intervals to rounding, not bit for bit);
- gaps: intervals above :data:`GAP_FACTOR` x ``med``; their count, largest, and total beyond the
  median from the counts; their positions (the first :data:`GAPS_LISTED`, and the first longest
  interval) from the stamps, which the caller gives as a block iterator
  (:meth:`IntervalStats.gap_stamps`);
- uniform: every interval within 1 % of ``med`` (its smallest and largest are).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: An interval above this multiple of the median interval is a gap.
GAP_FACTOR = 1.5
#: How many gap positions the ingest report lists (``gap_at_s``) and its note names.
GAPS_LISTED = 10
#: Most distinct intervals whose first stamps :class:`IntervalStats` keeps (``first_stamps``).
FIRST_STAMPS_VALUES = 4096
#: Stamps per block when a whole array is fed (bounds the temporaries).
_BLOCK = 1 << 16


class IntervalStats:
    """The multiset of a clock's intervals, fed its stamps block by block (module docstring).

    ``first_stamps``: also keep, for each distinct interval, the stamps before its first
    :data:`GAPS_LISTED` occurrences, while there are at most :data:`FIRST_STAMPS_VALUES` distinct
    intervals; then :meth:`gap_stamps` needs no second look at the stamps (a streamed bag, whose
    every pass decodes it again: :mod:`testbench.recording.ingest_ros_stream`). The first gaps are
    among those: a gap that is not among the first occurrences of its value comes after
    :data:`GAPS_LISTED` earlier gaps.
    """

    def __init__(self, first_stamps: bool = False) -> None:
        self.samples = 0
        self.first: int | None = None
        self.last: int | None = None
        self.lowest: int | None = None  # the smallest stamp
        self.increasing = True  # every stamp after the one before
        self.longest_at: int | None = None  # index k of the first largest interval t[k+1] - t[k]
        self.longest_stamp: int | None = None  # t[k] of it
        self._max: int | None = None
        self._values = np.zeros(0, dtype=np.int64)
        self._counts = np.zeros(0, dtype=np.int64)
        self._pending: list[tuple[NDArray[np.int64], NDArray[np.int64]]] = []
        self._pending_n = 0
        # interval -> the (index, stamp before) of its first GAPS_LISTED occurrences; None: not kept
        self._firsts: dict[int, list[tuple[int, int]]] | None = {} if first_stamps else None

    @classmethod
    def of(cls, t_ns: NDArray[np.int64]) -> IntervalStats:
        """The statistics of a whole array of stamps (fed in blocks)."""
        stats = cls()
        t = np.asarray(t_ns, dtype=np.int64)
        for lo in range(0, len(t), _BLOCK):
            stats.feed(t[lo : lo + _BLOCK])
        return stats

    def feed(self, t: NDArray[np.int64]) -> None:
        """Add the next stamps ``t`` (int64 ns, in file order)."""
        t = np.asarray(t, dtype=np.int64)
        if len(t) == 0:
            return
        lo = int(t.min())
        self.lowest = lo if self.lowest is None else min(self.lowest, lo)
        joined = t if self.last is None else np.concatenate([[self.last], t])
        d = np.diff(joined)
        if self.first is None:
            self.first = int(t[0])
        start = self.samples - 1 if self.samples else 0  # index of d[0] among all intervals
        self.samples += len(t)
        self.last = int(t[-1])
        if len(d) == 0:
            return
        self.increasing = self.increasing and bool(np.all(d > 0))
        k = int(np.argmax(d))
        if self._max is None or int(d[k]) > self._max:
            self._max = int(d[k])
            self.longest_at = start + k
            self.longest_stamp = int(joined[k])
        values, counts = np.unique(d, return_counts=True)
        self._pending.append((values, counts.astype(np.int64)))
        if self._firsts is not None:
            self._keep_firsts(d, joined[:-1], start)
        self._pending_n += len(values)
        if self._pending_n > max(1 << 16, len(self._values)):
            self._merge()

    def _keep_firsts(self, d: NDArray[np.int64], before: NDArray[np.int64], start: int) -> None:
        """Add the block's first occurrences of each interval (``before``: the stamp before each)."""
        assert self._firsts is not None
        order = np.argsort(d, kind="stable")  # grouped by value, each group in index order
        sd = d[order]
        starts = np.flatnonzero(np.concatenate([[True], sd[1:] != sd[:-1]]))
        rank = np.arange(len(sd)) - np.repeat(starts, np.diff(np.append(starts, len(sd))))
        for k in order[rank < GAPS_LISTED].tolist():
            seen = self._firsts.setdefault(int(d[k]), [])
            if len(seen) < GAPS_LISTED:
                seen.append((start + k, int(before[k])))
        if len(self._firsts) > FIRST_STAMPS_VALUES:
            self._firsts = None  # too many distinct intervals: gap_stamps reads the stamps again

    def _merge(self) -> None:
        if not self._pending:
            return
        values = np.concatenate([self._values, *(v for v, _ in self._pending)])
        counts = np.concatenate([self._counts, *(c for _, c in self._pending)])
        self._values, inverse = np.unique(values, return_inverse=True)
        merged = np.zeros(len(self._values), dtype=np.int64)
        np.add.at(merged, inverse.ravel(), counts)
        self._counts = merged
        self._pending = []
        self._pending_n = 0

    def distinct(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """The distinct intervals (sorted) and how often each occurs."""
        self._merge()
        return self._values, self._counts

    @property
    def intervals(self) -> int:
        return max(self.samples - 1, 0)

    def median(self, positive: bool = False) -> float:
        """NumPy's ``median`` of the intervals (of the positive ones only with ``positive``); NaN
        when there are none."""
        values, counts = self.distinct()
        if positive:
            keep = values > 0
            values, counts = values[keep], counts[keep]
        total = int(counts.sum())
        if total == 0:
            return float("nan")
        ends = np.cumsum(counts)
        mid = total // 2
        upper = int(values[np.searchsorted(ends, mid, side="right")])
        if total % 2:
            return float(upper)
        lower = int(values[np.searchsorted(ends, mid - 1, side="right")])
        return float(np.mean(np.array([lower, upper], dtype=np.int64)))  # NumPy's mean of the pair

    def jitter(self) -> float:
        """The intervals' population standard deviation (module docstring), in ns."""
        values, counts = self.distinct()
        n = self.intervals
        assert self.first is not None and self.last is not None and n > 0
        mean = (self.last - self.first) / n  # exact integers: one correctly rounded division
        dev = values.astype(np.float64) - mean
        return float(np.sqrt(np.sum(counts * (dev * dev)) / n))

    def gap_stamps(self, med: float, stamps: Iterable[NDArray[np.int64]]) -> list[int]:
        """The stamps ``t[k]`` before the first :data:`GAPS_LISTED` gaps (``t[k+1] - t[k]`` above
        :data:`GAP_FACTOR` x ``med``), from the stamps again."""
        threshold = GAP_FACTOR * med
        if self._firsts is not None:
            values = np.array(list(self._firsts), dtype=np.int64)
            gaps = [self._firsts[int(v)] for v in values[values > threshold]]
            return [stamp for _, stamp in sorted(x for seen in gaps for x in seen)[:GAPS_LISTED]]
        out: list[int] = []
        prev: int | None = None
        for t in stamps:
            t = np.asarray(t, dtype=np.int64)
            joined = t if prev is None else np.concatenate([[prev], t])
            at = np.flatnonzero(np.diff(joined) > threshold)
            out += joined[at[: GAPS_LISTED - len(out)]].tolist()
            if len(out) >= GAPS_LISTED or len(t) == 0:
                break
            prev = int(t[-1])
        return out


def timing_report(stats: IntervalStats, report: Any, stamps: Iterable[NDArray[np.int64]]) -> float | None:
    """Fill ``report``'s rate, jitter and gap fields from ``stats``; return the uniform ``dt`` (s),
    or None when each sample needs its own interval.

    ``stamps``: the stamps in blocks (a lazy iterator: read only when there are gaps, for their
    positions); each gap's time is ``t_k - t_0``.
    """
    assert stats.first is not None and stats.last is not None
    values, counts = stats.distinct()
    med = stats.median()
    report.samples = stats.samples
    report.start_s = float(stats.first) * 1e-9
    report.duration_s = float(stats.last - stats.first) * 1e-9
    report.dt_median_s = med / 1e9
    report.rate_hz = 1e9 / med
    report.dt_jitter_s = stats.jitter() / 1e9
    gaps = values > GAP_FACTOR * med
    report.gaps = int(counts[gaps].sum())
    report.gap_max_s = float(values[gaps].max()) / 1e9 if report.gaps else 0.0
    report.gap_total_s = float(np.sum(counts[gaps] * (values[gaps] - med))) / 1e9 if report.gaps else 0.0
    # every |d - med| <= 1 % of med: the largest deviation is at the smallest or the largest interval
    report.uniform = bool(max(abs(float(values[0]) - med), abs(float(values[-1]) - med)) <= 0.01 * med)
    if report.gaps:
        first_stamp: int = stats.first
        report.gap_at_s = [float(s - first_stamp) * 1e-9 for s in stats.gap_stamps(med, stamps)]
        longest = int(stats.longest_at or 0)
        report.gap_longest_at_s = float(int(stats.longest_stamp or 0) - first_stamp) * 1e-9
        first = ", ".join(f"{x:.6g}" for x in report.gap_at_s)
        report.notes.append(
            f"{report.gaps} gaps (intervals above {GAP_FACTOR:g}x the median {med / 1e9:.6g} s), "
            f"longest {report.gap_max_s:.6g} s after sample {longest} (t = {report.gap_longest_at_s:.6g} s), "
            f"{report.gap_total_s:.6g} s missing in all; "
            f"{'first ' if report.gaps > GAPS_LISTED else ''}at t = {first} s; bridged: each "
            "estimator integrates the step as it is (docs/real_clocks.md)"
        )
    return med / 1e9 if report.uniform else None


def timing(t_ns: NDArray[np.int64], report: Any) -> float | NDArray[np.float64]:
    """Fill the report's rate, jitter and gap fields; return the estimators' ``dt``.

    A recording is *uniform* when every interval is within 1 % of the median: the estimators then
    get the scalar ``median / 1e9`` (bit for bit ``1 / rate`` for an integer-ns interval, as the
    simulation pipeline uses). Otherwise each sample gets its own interval (the first sample the
    median), so jitter and gaps are integrated as they happened.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    stats = IntervalStats.of(t)
    uniform = timing_report(stats, report, [t])
    if uniform is not None:
        return uniform
    return np.concatenate([[report.dt_median_s], np.diff(t) / 1e9])


__all__ = ["GAPS_LISTED", "GAP_FACTOR", "IntervalStats", "timing", "timing_report"]
