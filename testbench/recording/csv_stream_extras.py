"""The optional columns of a streamed CSV (:mod:`testbench.recording.ingest_csv_stream`, issue 24, item 4).

What the whole-file reader decides over a whole column, decided here in pass 1 from statistics fed
block by block, and the per-block conversion of pass 2 -- the same values as the whole-file path's,
bit for bit:

- **magnetometer** (:class:`FieldScan`; :mod:`testbench.recording.ingest_csv_mag`): the median
  ``|B|`` range check (:func:`~testbench.recording.ingest_csv_mag.check_plausible_field`) from
  counts on either side of its bounds (:class:`~testbench.recording.median_check.MonotoneCount`;
  the median's value, for the refusal message, by
  :func:`~testbench.recording.median_check.exact_median` over the column read again), and the
  saturation flag (:func:`~testbench.recording.ingest_csv_mag.saturated_axes`) from each axis's
  extremes with their counts and the histogram of its run lengths (the median run: run lengths are
  integers summing to the row count, so there are fewer than ``sqrt(2 N)`` distinct ones);
- **a quaternion reference column set** (:class:`QuaternionScan`, :class:`ReferenceBlocks`): pass 1
  finds the first row that is not a unit quaternion (``| |q| - 1 | > 1e-3``, the message of
  :func:`~testbench.recording.ingest.build_recording`'s reference check); pass 2 normalises each
  block, puts it on the samples as :func:`~testbench.recording.ingest.interpolate_reference` does
  (``scipy``'s ``Slerp`` at the samples' own stamps: a sample's value depends on it and the one
  before, so each block is interpolated with the previous block's last key in front) and turns it
  into our frames (:func:`filters.conventions.attitude_to_ours`). The columns are on the IMU's own
  rows, so the reference covers every sample (``valid`` throughout); the scorer takes it from the
  chunks (:attr:`~testbench.recording.ingest.Reference.in_chunks`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from filters.conventions import attitude_to_ours
from testbench.recording.ingest import interpolate_reference
from testbench.recording.ingest_csv_mag import (
    FIELD_RANGE_UT,
    MAG_UNITS,
    SATURATION_HOLD_FACTOR,
    SATURATION_MIN_SAMPLES,
    field_in_range,
)
from testbench.recording.median_check import MonotoneCount, exact_median

FloatArray = NDArray[np.float64]


class AxisRuns:
    """One magnetometer axis fed block by block: its largest and smallest value with how often each
    occurs, and how many runs of equal consecutive values there are of each length."""

    def __init__(self) -> None:
        self.high = -np.inf
        self.high_count = 0
        self.low = np.inf
        self.low_count = 0
        self.last: float | None = None
        self.run = 0  # the length of the run still open
        self.lengths: dict[int, int] = {}

    def feed(self, x: FloatArray) -> None:
        hi, lo = float(x.max()), float(x.min())
        if hi > self.high:
            self.high, self.high_count = hi, 0
        if lo < self.low:
            self.low, self.low_count = lo, 0
        self.high_count += int(np.count_nonzero(x == self.high))
        self.low_count += int(np.count_nonzero(x == self.low))
        joined = x if self.last is None else np.concatenate([[self.last], x])
        starts = np.flatnonzero(np.diff(joined) != 0) + (1 if self.last is None else 0)  # new runs in x
        self.last = float(x[-1])
        if len(starts) == 0:
            self.run += len(x)
            return
        done = np.concatenate([[self.run + int(starts[0])], np.diff(starts)])
        for length, count in zip(*np.unique(done, return_counts=True), strict=True):
            self.lengths[int(length)] = self.lengths.get(int(length), 0) + int(count)
        self.run = len(x) - int(starts[-1])

    def hold(self) -> float:
        """NumPy's median of the run lengths (the open run closed)."""
        lengths = dict(self.lengths)
        lengths[self.run] = lengths.get(self.run, 0) + 1
        values = np.array(sorted(lengths), dtype=np.int64)
        ends = np.cumsum([lengths[int(v)] for v in values])
        total = int(ends[-1])
        upper = int(values[np.searchsorted(ends, total // 2, side="right")])
        if total % 2:
            return float(upper)
        lower = int(values[np.searchsorted(ends, total // 2 - 1, side="right")])
        return float(np.mean(np.array([lower, upper], dtype=np.int64)))  # NumPy's mean of the pair

    def saturated(self, rows: int) -> tuple[float, int] | None:
        """:func:`~testbench.recording.ingest_csv_mag.saturated_axes`'s verdict on this axis."""
        if rows < 2:
            return None
        limit = max(SATURATION_MIN_SAMPLES, SATURATION_HOLD_FACTOR * self.hold())
        for value, count in ((self.high, self.high_count), (self.low, self.low_count)):
            if count >= limit:
                return value, count
        return None


class FieldScan:
    """Pass 1 of the magnetometer columns (raw values in the file's ``unit``), module docstring."""

    def __init__(self, unit: str) -> None:
        self.unit = unit
        s, (lo, hi) = MAG_UNITS[unit], FIELD_RANGE_UT
        # lo <= median * s / 1e-6 <= hi, each side a monotone predicate of the median
        self.at_least_lo = MonotoneCount(lambda x: x * s / 1e-6 >= lo)
        self.above_hi = MonotoneCount(lambda x: x * s / 1e-6 > hi)
        self.axes = [AxisRuns() for _ in range(3)]
        self.rows = 0

    def feed(self, raw: FloatArray) -> None:
        norm = np.linalg.norm(raw, axis=1)
        self.at_least_lo.feed(norm)
        self.above_hi.feed(norm)
        for a, axis in enumerate(self.axes):
            axis.feed(raw[:, a])
        self.rows += len(raw)

    def check(self, path: object, blocks: Callable[[], Iterator[FloatArray]], names: list[str]) -> None:
        """Refuse a median ``|B|`` out of range with the whole-file reader's message
        (``blocks()``: the raw columns again, as (m, 3) blocks)."""
        n = self.rows
        if self.at_least_lo.at_median(n) and not self.above_hi.at_median(n):
            return

        def norms() -> Iterator[FloatArray]:
            for raw in blocks():
                yield np.linalg.norm(raw, axis=1)

        field_in_range(path, exact_median(norms, n), self.unit, names)  # type: ignore[arg-type]
        raise AssertionError("the median |B| is out of range: field_in_range refuses it")

    def saturated(self) -> dict[int, tuple[float, int]]:
        """:func:`~testbench.recording.ingest_csv_mag.saturated_axes` of the whole columns."""
        out = {}
        for a, axis in enumerate(self.axes):
            hit = axis.saturated(self.rows)
            if hit is not None:
                out[a] = hit
        return out


#: The reference check's tolerance on ``|q|`` (:func:`~testbench.recording.ingest.build_recording`).
UNIT_TOLERANCE = 1e-3


class QuaternionScan:
    """Pass 1 of the quaternion columns: the first row that is not a unit quaternion, if any, and
    whether every row is the first one bit for bit (``constant``: the whole-file reader's
    placeholder test, ``ingest._placeholder``, for its note)."""

    def __init__(self) -> None:
        self.rows = 0
        self.first_bad: int | None = None
        self._first: FloatArray | None = None
        self._same = True

    def feed(self, q: FloatArray) -> None:
        if self.first_bad is None:
            bad = np.abs(np.linalg.norm(q, axis=1) - 1.0) > UNIT_TOLERANCE
            if np.any(bad):
                self.first_bad = self.rows + int(np.argmax(bad))
        if len(q):
            if self._first is None:
                self._first = q[0].copy()
            self._same = self._same and bool(np.all(q == self._first))
        self.rows += len(q)

    @property
    def constant(self) -> bool:
        """More than one row, all equal to the first bit for bit (NaN never equal)."""
        return self.rows > 1 and self._same


class ReferenceBlocks:
    """Pass 2 of the quaternion columns: each block's reference ``q_b^n`` in our frames (module
    docstring), the previous block's last stamp and unit quaternion carried."""

    def __init__(self, body: str, nav: str) -> None:
        self.body, self.nav = body, nav
        self.prev: tuple[NDArray[np.int64], FloatArray] | None = None

    def block(self, t_ns: NDArray[np.int64], q: FloatArray) -> FloatArray:
        unit = q / np.linalg.norm(q, axis=1)[:, None]
        keys_t, keys_q = t_ns, unit
        if self.prev is not None:
            keys_t = np.concatenate([self.prev[0], t_ns])
            keys_q = np.concatenate([self.prev[1], unit])
        elif len(t_ns) == 1:  # a first block of one row (CSV_BLOCK_ROWS = 1): a second key after it,
            # apart in float64 too; sample 0 is the first key, alpha 0, its rotation exactly
            keys_t, keys_q = np.concatenate([t_ns, t_ns + (1 << 40)]), np.concatenate([unit, unit])
        self.prev = (t_ns[-1:].copy(), unit[-1:].copy())
        on_samples, _ = interpolate_reference(t_ns, keys_t, keys_q)
        return attitude_to_ours(on_samples, self.body, self.nav)


__all__ = ["AxisRuns", "FieldScan", "QuaternionScan", "ReferenceBlocks", "UNIT_TOLERANCE"]
