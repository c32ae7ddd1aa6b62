"""The static test of a recording analysed against its mean (``testbench allan``, issue 25).

Against its mean, a recording's Allan deviation is the sensor's noise only if the sensor did not
move; :func:`check_static` is the stated test that refuses a moving recording with the motion
measured (a 60 deg/s swing gives a "bias instability" of 13 deg/s otherwise).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

#: The static test of a recording analysed against its mean (:func:`check_static`): the 1 s means
#: of each gyro axis stay within this (rad/s; 1 deg/s) of their median, plus six standard errors of
#: a window mean (a powered-up MEMS gyro's bias drifts far less; any turntable motion moves them more)...
MEAN_STATIC_GYRO_TOL = math.radians(1.0)
#: ... and those of each accelerometer axis within this (m/s^2; a tilt of about 3 deg).
MEAN_STATIC_ACCEL_TOL = 0.5
#: Window of that test (s), at least :data:`MEAN_STATIC_MIN_WINDOW` samples.
MEAN_STATIC_WINDOW_S = 1.0
MEAN_STATIC_MIN_WINDOW = 16


def check_static(gyro: ArrayLike, accel: ArrayLike, rate_hz: float, label: str = "recording") -> None:
    """Refuse a recording that is not static (one line naming the axis and the motion measured).

    Analysed against its mean, a recording's Allan deviation is its sensor noise only if the sensor
    did not move. The stated test: cut the record into windows of :data:`MEAN_STATIC_WINDOW_S`
    (at least :data:`MEAN_STATIC_MIN_WINDOW` samples); on every axis the window means must stay
    within :data:`MEAN_STATIC_GYRO_TOL` (gyro) or :data:`MEAN_STATIC_ACCEL_TOL` (accelerometer) of
    their median, plus six standard errors of a window mean (the white noise measured from
    successive differences, so a noisy sensor is not mistaken for a moving one). A 60 deg/s swing
    fails it by far; a zero-mean vibration faster than the window is not detected by it.

    Raises
    ------
    AllanError
        ``label: not a static recording: ...`` (exit code 2).
    """
    from testbench.evaluation.allan import AllanError

    n = max(MEAN_STATIC_MIN_WINDOW, int(round(MEAN_STATIC_WINDOW_S * rate_hz)))
    for name, data, tol, unit, scale in (
        ("gyro", gyro, MEAN_STATIC_GYRO_TOL, "deg/s", 180.0 / math.pi),
        ("accel", accel, MEAN_STATIC_ACCEL_TOL, "m/s^2", 1.0),
    ):
        x = np.asarray(data, dtype=np.float64)
        k = len(x) // n
        if k < 2:
            return  # shorter than two windows: nothing to compare (the Allan fit refuses it anyway)
        means = x[: k * n].reshape(k, n, -1).mean(axis=1)
        sigma = 1.4826 * np.median(np.abs(np.diff(x, axis=0)), axis=0) / math.sqrt(2.0)
        limit = tol + 6.0 * sigma / math.sqrt(n)
        spread = np.max(np.abs(means - np.median(means, axis=0)), axis=0)
        worst = int(np.argmax(spread - limit))
        if spread[worst] > limit[worst]:
            raise AllanError(
                f"{label}: not a static recording: the {name} {'xyz'[worst]} {n}-sample means move by "
                f"{spread[worst] * scale:.3g} {unit} (a static sensor's stay within "
                f"{limit[worst] * scale:.3g} {unit}); the Allan deviation of a moving sensor is not its noise"
            )


__all__ = ["check_static"]
