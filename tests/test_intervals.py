"""The clock statistics from distinct intervals (testbench/recording/intervals.py) against NumPy on
the whole array: the median exactly (an order statistic, and the pair's mean as NumPy takes it), the
jitter to rounding, the gaps' count, size, total and positions, the uniform test; bounded memory."""

from __future__ import annotations

import numpy as np
import pytest

from testbench.recording.ingest import IngestReport
from testbench.recording.intervals import GAP_FACTOR, GAPS_LISTED, IntervalStats, timing


def _clock(n: int, seed: int, jitter_ns: int, gaps: int, resolution_ns: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = 1_000_000 + rng.integers(-jitter_ns, jitter_ns + 1, n - 1)
    d = d // resolution_ns * resolution_ns
    if gaps:
        d[rng.choice(n - 1, gaps, replace=False)] += rng.integers(2_000_000, 50_000_000, gaps)
    return np.concatenate([[123_456_789], 123_456_789 + np.cumsum(d)]).astype(np.int64)


def _old_timing(t_ns: np.ndarray) -> dict:
    """The whole-array definitions (the code this module replaced)."""
    d = np.diff(t_ns)
    med = float(np.median(d))
    gaps = d > GAP_FACTOR * med
    out = {
        "median": med,
        "jitter": float(np.std(d)),
        "gaps": int(np.count_nonzero(gaps)),
        "uniform": bool(np.all(np.abs(d - med) <= 0.01 * med)),
    }
    if out["gaps"]:
        out["gap_max"] = float(d[gaps].max())
        out["gap_total"] = float((d[gaps] - med).sum())
        out["gap_at"] = [float(t_ns[k] - t_ns[0]) * 1e-9 for k in np.flatnonzero(gaps)[:GAPS_LISTED]]
        out["longest_at"] = float(t_ns[int(np.argmax(d))] - t_ns[0]) * 1e-9
    return out


@pytest.mark.parametrize(
    ("n", "seed", "jitter", "gaps", "resolution"),
    [
        (5000, 0, 20_000, 0, 1),
        (5001, 1, 20_000, 7, 1),
        (200_000, 2, 50_000, 40, 1000),
        (3, 3, 0, 0, 1),
        (2, 4, 10, 0, 1),
        (70_000, 5, 0, 1, 1),
        (9000, 6, 500_000, 0, 1),
    ],
)
def test_matches_the_whole_array(n, seed, jitter, gaps, resolution) -> None:
    t = _clock(n, seed, jitter, gaps, resolution)
    old = _old_timing(t)
    stats = IntervalStats()
    for lo in range(0, n, 4093):  # blocks that do not divide anything
        stats.feed(t[lo : lo + 4093])
    assert stats.median() == old["median"]
    assert stats.jitter() == pytest.approx(old["jitter"], rel=1e-12, abs=1e-9)
    report = IngestReport(path="x", format="csv", time_source="csv", body_frame="rfu", reference_nav="enu")
    dt = timing(t, report)
    assert report.dt_median_s == old["median"] / 1e9
    assert report.gaps == old["gaps"] and report.uniform == old["uniform"]
    assert np.ndim(dt) == (0 if old["uniform"] else 1)
    if old["gaps"]:
        assert report.gap_max_s == old["gap_max"] / 1e9
        assert report.gap_total_s == pytest.approx(old["gap_total"] / 1e9, rel=1e-12)
        assert report.gap_at_s == old["gap_at"]
        assert report.gap_longest_at_s == old["longest_at"]


def test_median_even_count_and_positive_only() -> None:
    t = np.array([0, 10, 30, 31, 31, 100], dtype=np.int64)  # intervals 10, 20, 1, 0, 69
    stats = IntervalStats.of(t)
    assert stats.median() == float(np.median(np.diff(t)))
    d = np.diff(t)
    assert stats.median(positive=True) == float(np.median(d[d > 0]))
    assert not stats.increasing and stats.lowest == 0


def test_memory_is_the_distinct_intervals() -> None:
    """A quantised clock keeps its distinct intervals, not its samples."""
    t = _clock(400_000, 7, 20_000, 0, resolution_ns=1000)  # us stamps: at most 41 distinct intervals
    stats = IntervalStats()
    for lo in range(0, len(t), 16384):
        stats.feed(t[lo : lo + 16384])
    values, counts = stats.distinct()
    assert len(values) <= 41 and int(counts.sum()) == len(t) - 1
