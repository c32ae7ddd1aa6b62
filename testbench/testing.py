"""Test helpers for users' filters: limits on :class:`~testbench.evaluation.attitude_scores.Scores`
with a failure message that is a table.

::

    from testbench.testing import assert_scores

    assert_scores(testbench.score(q, rec), {"tilt_rmse_deg": 0.5, "heading_drift_deg_per_s": (-0.1, 0.1)},
                  estimator="my_mahony", seed=rec.seed)

A limit is an upper bound (``value <= limit``) or a ``(low, high)`` range; a NaN value (nothing to
score, e.g. a class with no samples) fails. ``scores`` may also be a mapping ``seed -> Scores`` (one
row per seed and metric). The message lists every checked row, failing ones marked::

    testbench: 1 of 2 limits failed
    estimator  metric          limit    value     seed  verdict
    my_mahony  tilt_rmse_deg   <= 0.5   3.21457   3     FAIL
    my_mahony  roll_rmse_deg   <= 0.5   0.31      3     ok
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any


def _limit_text(limit: float | tuple[float, float]) -> str:
    if isinstance(limit, tuple):
        return f"[{limit[0]:g}, {limit[1]:g}]"
    return f"<= {limit:g}"


def _passes(value: float, limit: float | tuple[float, float]) -> bool:
    if not isinstance(value, int | float) or math.isnan(value):
        return False
    if isinstance(limit, tuple):
        return limit[0] <= value <= limit[1]
    return value <= limit


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows)


def score_table(
    scores: Any, limits: Mapping[str, float | tuple[float, float]], *, estimator: str, seed: int | None = None
) -> tuple[int, str]:
    """The number of failed limits and the table (module docstring) of ``scores`` against ``limits``."""
    by_seed = dict(scores) if isinstance(scores, Mapping) else {seed: scores}
    header = ["estimator", "metric", "limit", "value", "seed", "verdict"]
    rows, failed = [header], 0
    for s, sc in by_seed.items():
        values = sc.as_dict()
        for metric, limit in limits.items():
            if metric not in values:
                known = ", ".join(values)
                raise KeyError(f"unknown score {metric!r} (known: {known})")
            if isinstance(limit, list):
                limit = tuple(limit)  # type: ignore[assignment]
            value = values[metric]
            ok = _passes(value, limit)
            failed += not ok
            rows.append([estimator, metric, _limit_text(limit), f"{value:.6g}", "-" if s is None else str(s),
                         "ok" if ok else "FAIL"])  # fmt: skip
    return failed, _table(rows)


def assert_scores(
    scores: Any, limits: Mapping[str, float | tuple[float, float]], *, estimator: str = "estimate",
    seed: int | None = None,
) -> None:  # fmt: skip
    """Raise ``AssertionError`` with the table (module docstring) unless every limit holds."""
    failed, table = score_table(scores, limits, estimator=estimator, seed=seed)
    if failed:
        checked = len(table.splitlines()) - 1
        raise AssertionError(f"testbench: {failed} of {checked} limits failed\n{table}")
