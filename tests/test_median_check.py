"""The unit check's median decided in constant memory (testbench/recording/median_check.py) against
NumPy's median of the whole column: the range decision on every side of each bound (odd and even
counts, the two middle values straddling a bound, NaN), and the exact value by radix selection."""

from __future__ import annotations

import numpy as np
import pytest

from testbench.recording.median_check import RangeCheck, exact_median

G = 9.80665


def _decide(x: np.ndarray, f, lo: float, hi: float, block: int = 7) -> bool:
    check = RangeCheck(f, lo, hi)
    for k in range(0, len(x), block):
        check.feed(x[k : k + block])
    return check.holds()


def _numpy(x: np.ndarray, f, lo: float, hi: float) -> bool:
    med = float(np.median(x))
    return bool(lo < f(np.array([med]))[0] < hi)


@pytest.mark.parametrize("seed", range(40))
def test_range_decision_is_numpys(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 60))
    for f, lo, hi in ((lambda v: v, 0.5, 2.0), (lambda v: v / G, 5.0, 15.0)):
        centre = rng.choice([lo, hi, (lo + hi) / 2, lo * 0.9, hi * 1.1])
        x = np.abs(centre * (1 + rng.normal(0, 0.05, n))) * (G if f(np.array([G]))[0] == 1.0 else 1.0)
        assert _decide(x, f, lo, hi) == _numpy(x, f, lo, hi)


def test_straddling_middle_values() -> None:
    """Even count, the two middle values on either side of a bound: their mean decides."""
    f = lambda v: v  # noqa: E731
    x = np.array([0.1, 0.4, 0.55, 3.0])  # median 0.475: not in (0.5, 2)
    assert not _decide(x, f, 0.5, 2.0) and not _numpy(x, f, 0.5, 2.0)
    x = np.array([0.1, 0.45, 0.75, 3.0])  # median 0.6
    assert _decide(x, f, 0.5, 2.0) and _numpy(x, f, 0.5, 2.0)
    x = np.array([1.0, 1.9, 2.2, 9.0])  # median 2.05
    assert not _decide(x, f, 0.5, 2.0)
    x = np.array([1.0, 1.0, np.nan])  # NumPy: NaN, no range holds it
    assert not _decide(x, f, 0.5, 2.0) and not _numpy(x, f, 0.5, 2.0)


@pytest.mark.parametrize("n", [1, 2, 3, 1000, 1001, 1_300_000])
def test_exact_median_by_selection(n: int) -> None:
    rng = np.random.default_rng(n)
    x = np.abs(1.0 + rng.normal(0, 0.002, n))
    x[: n // 3] = x[0]  # ties
    blocks = lambda: (x[k : k + 65536] for k in range(0, n, 65536))  # noqa: E731
    assert exact_median(blocks, n) == float(np.median(x))
