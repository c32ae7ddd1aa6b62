"""Scores against the simulated truth: gyro RMSE (paper eq. (22)) and attitude error statistics.

Erratum 4.7 of design.md: eq. (22)'s ``x_bar(t)`` is the *true* value; in simulation that is the
ground truth body rate, not the sample mean of the measurement.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.conventions import EULER_NAMES, euler_error

FloatArray = NDArray[np.float64]

#: Threshold of the "time to stay within" statistic (deg).
SETTLE_THRESHOLD_DEG = 0.1


def gyro_rmse(gyro: ArrayLike, truth: ArrayLike, mask: ArrayLike | None = None) -> FloatArray:
    """Per-axis RMSE of a gyro stream against the true body rate (paper eq. (22), erratum 4.7).

    ``RMSE = sqrt(mean_t (x(t) - x_true(t))^2)`` over the samples selected by ``mask`` (all if None).
    """
    d = np.asarray(gyro, dtype=np.float64) - np.asarray(truth, dtype=np.float64)
    if mask is not None:
        d = d[np.asarray(mask, dtype=bool)]
    return np.sqrt(np.mean(d * d, axis=0))


def time_to_stay_within(time: ArrayLike, error: ArrayLike, threshold: float) -> float:
    """First time after which ``|error| <= threshold`` holds to the end of the run (NaN if never).

    Returns the run's first time when the error is within the threshold from the start.
    """
    t = np.asarray(time, dtype=np.float64)
    outside = np.flatnonzero(np.abs(np.asarray(error, dtype=np.float64)) > threshold)
    if outside.size == 0:
        return float(t[0])
    last = outside[-1]
    return float(t[last + 1]) if last + 1 < t.size else float("nan")


@dataclass(frozen=True)
class AngleStats:
    """Error statistics of one angle (deg, except ``settle_s`` in s), over the scored window.

    ``mean`` is the paper's Table 3/5 statistic (signed mean of estimate - truth).
    ``settle_s`` is the time (from the start of the run, warm-up included) after which the error
    stays within :data:`SETTLE_THRESHOLD_DEG`; NaN if it never does.
    """

    mean: float
    rmse: float
    max_abs: float
    std: float
    settle_s: float

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def attitude_stats(
    time: ArrayLike, estimate_euler: ArrayLike, truth_euler: ArrayLike, warmup_s: float
) -> dict[str, AngleStats]:
    """Roll, pitch and heading error statistics of an estimate (Euler arrays in rad).

    Errors are ``estimate - truth`` with each angle wrapped to [-180, 180) deg (heading wrap).
    Samples with ``time < time[0] + warmup_s`` are excluded from mean, RMSE, max and std.
    """
    t = np.asarray(time, dtype=np.float64)
    err = np.degrees(euler_error(estimate_euler, truth_euler))
    scored = t >= t[0] + warmup_s
    if not np.any(scored):
        raise ValueError(f"warm-up of {warmup_s:g} s leaves no samples to score")
    out = {}
    for k, name in enumerate(EULER_NAMES):
        e = err[scored, k]
        out[name] = AngleStats(
            mean=float(np.mean(e)),
            rmse=float(np.sqrt(np.mean(e * e))),
            max_abs=float(np.max(np.abs(e))),
            std=float(np.std(e)),
            settle_s=time_to_stay_within(t, err[:, k], SETTLE_THRESHOLD_DEG),
        )
    return out
