"""Seed confidence intervals and verdicts of a claimed ratio (testbench/evaluation/claim_stats.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from testbench.evaluation.claim_stats import FAILS, HOLDS, TIE, ratio_stats

pytestmark = pytest.mark.numeric


def test_interval_is_the_student_t_interval() -> None:
    v = [0.91, 0.95, 0.88, 0.97, 0.93]
    r = ratio_stats(v)
    lo, hi = stats.t.interval(0.95, len(v) - 1, loc=np.mean(v), scale=stats.sem(v))
    assert (r.low, r.high) == (pytest.approx(lo, rel=1e-12), pytest.approx(hi, rel=1e-12))
    assert r.verdict == HOLDS and r.n == 5


@pytest.mark.parametrize(
    ("values", "verdict"),
    [
        ([0.5, 0.52, 0.49], HOLDS),
        ([1.2, 1.25, 1.22], FAILS),
        ([0.9, 1.1, 1.0], "inconclusive"),  # interval straddles 1 beyond the tie band
        ([0.998], TIE),  # one seed, inside the 0.5 % band
        ([0.99], HOLDS),
        ([float("nan"), 0.5, 0.5], HOLDS),  # a non-finite seed is dropped, not averaged
    ],
)
def test_verdicts(values: list[float], verdict: str) -> None:
    assert ratio_stats(values).verdict == verdict


def test_no_value_is_no_verdict() -> None:
    r = ratio_stats([float("inf")])
    assert r.verdict is None and r.n == 0 and r.cell() == "n/a"
    assert ratio_stats([0.5, 0.7]).cell(2).startswith("0.60 [")


def test_log_interval_stays_positive_and_uses_the_geometric_mean() -> None:
    v = [0.05, 0.4, 0.9, 0.2, 0.1]
    r = ratio_stats(v, log=True)
    logs = np.log(v)
    lo, hi = stats.t.interval(0.95, len(v) - 1, loc=logs.mean(), scale=stats.sem(logs))
    assert r.mean == pytest.approx(np.exp(logs.mean()), rel=1e-12)
    assert (r.low, r.high) == (pytest.approx(np.exp(lo), rel=1e-12), pytest.approx(np.exp(hi), rel=1e-12))
    assert r.low > 0
    assert ratio_stats([0.0, 0.5, 0.5], log=True).low < 0.5  # a zero falls back to the linear interval


def test_an_interval_beyond_the_tie_band_is_inconclusive_not_a_tie() -> None:
    from testbench.evaluation.claim_stats import INCONCLUSIVE

    assert ratio_stats([0.5, 2.0, 1.2, 0.8]).verdict == INCONCLUSIVE
    assert ratio_stats([0.999, 1.001, 1.0, 1.0005]).verdict == TIE
    assert ratio_stats([29.8, 1.0, 60.0], log=True).verdict == INCONCLUSIVE


def test_the_quantiles_are_scipy_stats_own_bit_for_bit() -> None:
    """The intervals call scipy.special directly (scipy.stats is heavy to import): the same values
    as ``scipy.stats.t.ppf`` and ``norm.ppf``, and summarize's half-width is the t interval's."""
    import math

    from testbench.evaluation.statistics import summarize, wilson_interval

    rng = np.random.default_rng(4)
    for n in (2, 3, 5, 10, 30, 100, 1000):
        x = rng.normal(size=n).tolist()
        s = summarize(x, 0.95)
        half = float(stats.t.ppf(0.975, n - 1)) * float(np.std(x, ddof=1)) / math.sqrt(n)
        assert (s.ci_low, s.ci_high) == (s.mean - half, s.mean + half)
    z = float(stats.norm.ppf(0.975))
    p, n = 7 / 20, 20
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    width = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    assert wilson_interval(7, 20, 0.95) == (max(0.0, centre - width), min(1.0, centre + width))
