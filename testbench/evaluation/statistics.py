"""Statistics over seeds: mean, sample std and Student-t interval of a metric; the share of seeds in
which a claim of the paper holds, with its Wilson interval."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import special

from testbench.evaluation.formatting import fmt_share
from testbench.evaluation.paper import FAILS, HOLDS, TIE, Claim, Verdict

#: Confidence level of the intervals (``sweep.md``).
CONFIDENCE = 0.95


@dataclass(frozen=True)
class Summary:
    """Statistics of one metric over the replicas of a group.

    ``std`` is the sample standard deviation (``ddof=1``); ``ci_low``/``ci_high`` the
    :data:`CONFIDENCE` interval of the mean, ``mean -+ t_{(1+c)/2, n-1} std / sqrt(n)``
    (Student t); NaN when ``n < 2``.
    """

    n: int
    mean: float
    std: float
    ci_low: float
    ci_high: float


def summarize(values: Iterable[float | None], confidence: float = CONFIDENCE) -> Summary:
    """Mean, sample std and t-interval of the mean of ``values`` (None entries skipped)."""
    x = np.array([v for v in values if v is not None], dtype=np.float64)
    n = int(x.size)
    if n == 0:
        nan = float("nan")
        return Summary(0, nan, nan, nan, nan)
    mean = float(np.mean(x))
    if n < 2:
        nan = float("nan")
        return Summary(1, mean, nan, nan, nan)
    std = float(np.std(x, ddof=1))
    # Student's t quantile: scipy.stats.t.ppf(q, df) is special.stdtrit(df, q), called directly (the
    # same value; importing scipy.stats costs a process about a second: the sweep's main process)
    half = float(special.stdtrit(n - 1, 0.5 + confidence / 2.0)) * std / math.sqrt(n)
    return Summary(n, mean, std, mean - half, mean + half)


def wilson_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Wilson score interval of a binomial share ``k / n`` (NaN when ``n == 0``)."""
    if n == 0:
        return float("nan"), float("nan")
    z = float(special.ndtri(0.5 + confidence / 2.0))  # scipy.stats.norm.ppf's own function
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class ClaimShare:
    """How often a claim held on one axis/angle over a group's replicas.

    ``share`` = ``holds / checked`` (``checked`` = runs with a verdict); ``share_low``/``high``
    its Wilson score interval at :data:`CONFIDENCE`; ``diff`` the statistics of the paired
    difference ``a - b`` (negative when the claim holds on average).
    """

    claim: Claim
    key: str
    holds: int
    fails: int
    ties: int
    checked: int
    share: float
    share_low: float
    share_high: float
    diff: Summary

    @property
    def judged(self) -> bool:
        return self.key not in self.claim.not_judged

    @property
    def most(self) -> bool:
        """True when the claim holds in more than half of the checked seeds."""
        return self.checked > 0 and 2 * self.holds > self.checked

    @property
    def outcome(self) -> str:
        """``holds`` / ``fails`` / ``tie`` when one verdict has a majority of the checked seeds,
        else ``mixed`` (``unchecked`` when no run could check it)."""
        if self.checked == 0:
            return "unchecked"
        for name, count in (("holds", self.holds), ("fails", self.fails), ("tie", self.ties)):
            if 2 * count > self.checked:
                return name
        return "mixed"

    def brief(self) -> str:
        """``RLS < raw (gyro RMSE) on x (holds in 100 %)``, ties and fails shown when present."""
        parts = [f"holds in {fmt_share(self.share)}"]
        if self.ties and self.checked:
            parts.append(f"ties in {fmt_share(self.ties / self.checked)}")
        return f"{self.claim.full_statement} on {self.key} ({', '.join(parts)})"


def claim_share(
    claim: Claim, key: str, verdicts: Sequence[Verdict], differences: Iterable[float | None]
) -> ClaimShare:
    """The :class:`ClaimShare` of ``claim`` on ``key`` from its per-seed verdicts and paired
    differences ``subject - baseline`` (None where a seed has no value)."""
    holds, fails, ties = (sum(v == s for v in verdicts) for s in (HOLDS, FAILS, TIE))
    checked = holds + fails + ties
    lo, hi = wilson_interval(holds, checked)
    share = holds / checked if checked else float("nan")
    return ClaimShare(claim, key, holds, fails, ties, checked, share, lo, hi, summarize(differences))
