"""Signal-preservation checks of a denoiser (testbench/evaluation/denoiser_fidelity.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from filters import RLSDenoiser
from testbench.evaluation.denoiser_fidelity import (
    constant_rate_ratio,
    dominant_frequency,
    gain_and_lag,
    jitter_floor,
    shrinkage_verdict,
)
from testbench.evaluation.metrics import gyro_rmse

pytestmark = pytest.mark.numeric

FS = 20.0


def test_gain_and_lag_of_a_scaled_delayed_sinusoid() -> None:
    t = np.arange(8600) / FS
    w = 0.25
    gain, lag = gain_and_lag(t, np.sin(w * t), 0.8 * np.sin(w * (t - 0.3)) + 0.01, w)
    assert gain == pytest.approx(0.8, rel=1e-9)
    assert lag == pytest.approx(0.3, rel=1e-9)


def test_gain_and_lag_match_the_frequency_response_of_a_filter() -> None:
    t = np.arange(20000) / FS
    w = 2.0 * np.pi * 0.5  # 0.5 Hz
    b, a = signal.butter(2, 2.0, fs=FS)
    y = signal.lfilter(b, a, np.sin(w * t))
    gain, lag = gain_and_lag(t[2000:], np.sin(w * t[2000:]), y[2000:], w)
    _, h = signal.freqz(b, a, worN=[w / FS])
    assert gain == pytest.approx(abs(h[0]), rel=1e-6)
    assert lag == pytest.approx(-np.angle(h[0]) / w, rel=1e-6)


def test_dominant_frequency_finds_the_swing() -> None:
    t = np.arange(8600) / FS
    assert dominant_frequency(t, 3.0 + np.sin(0.25 * t)) == pytest.approx(0.25, rel=1e-3)


class _Identity:
    def run(self, data):
        return np.asarray(data, dtype=float)


class _Zero:
    def run(self, data):
        return np.zeros_like(np.asarray(data, dtype=float))


def test_rls_static_ratio_at_zero_truth_is_shrinkage() -> None:
    rng = np.random.default_rng(5)
    err = rng.normal(0.0, 1e-3, (8600, 3))
    zero = gyro_rmse(RLSDenoiser().run(err)[1000:], 0.0) / gyro_rmse(err[1000:], 0.0)
    floor = jitter_floor(4, 0.995)
    assert floor == pytest.approx(0.1001, abs=1e-4)
    np.testing.assert_allclose(zero, floor, rtol=0.25)
    const = constant_rate_ratio(RLSDenoiser, err, 0.01)  # 10 sigma
    assert (const > 0.4).all() and (const < 0.7).all(), const
    verdict = shrinkage_verdict(zero, const)
    assert verdict.shrinkage.all() and verdict.summary() == "shrinkage on x, y, z"


def test_verdict_on_an_identity_and_a_zero_output_denoiser() -> None:
    rng = np.random.default_rng(6)
    err = rng.normal(0.0, 1e-3, (2000, 3))
    ident = constant_rate_ratio(_Identity, err, 0.01)
    np.testing.assert_allclose(ident, 1.0)
    assert not shrinkage_verdict(np.ones(3), ident).shrinkage.any()
    zero_const = constant_rate_ratio(_Zero, err, 0.01)
    assert (zero_const > 9).all()  # outputs 0 while the truth is 10 sigma
    assert not shrinkage_verdict(np.zeros(3), np.zeros(3)).shrinkage.any()
    assert shrinkage_verdict(np.zeros(3), zero_const).shrinkage.all()
