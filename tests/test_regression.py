"""Regression tests against simulated truth: 60 s versions of the paper's experiments, fixed seeds.

The bounds come from independent reasoning, not from the runs themselves:

- On a table at rest or swinging symmetrically, a complementary filter's mean tilt error is the
  tilt that the accelerometer bias fakes: ``tilt_from_accel(g_up + mean(accel - truth))``. The
  filters must sit within 0.01 deg of it.
- In the swing, roll error is dominated by the IMU's anti-alias delay (8 Hz Butterworth, ~28 ms at
  5 deg/s peak = 0.14 deg peak): roll RMSE must stay below 0.16 deg, pitch RMSE below 0.03 deg.

Each injected fault (flipped gyro sign, swapped axes, one-sample shift of the IMU stream against
the truth, disabled correction) breaks at least one of these bounds; the tests show it.

The runs use ``paper-3dm-e10a-white`` (white noise at 20 Hz, 8 Hz anti-alias filter), the reading
these bounds were derived for; ``paper-3dm-e10a`` (issue 10: 5 Hz output chain, 45 ms delay, drawn
gyro misalignment) gives roll RMSE 0.18 deg and pitch RMSE 0.05 deg in the swing.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from filters.conventions import tilt_from_accel
from testbench.application.config import load_config
from testbench.core.samples import Recording
from testbench.evaluation.estimators import run_estimators
from testbench.evaluation.metrics import attitude_stats, gyro_rmse
from testbench.simulation.simulator import rng_for, simulate

pytestmark = pytest.mark.numeric

WARMUP_S = 10.0
MEAN_TOL_DEG = 0.01
SWING_ROLL_RMSE_DEG = 0.16
SWING_PITCH_RMSE_DEG = 0.03
ESTIMATORS = ("cf", "acf", "rwrls_acf")


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name in ("static", "swing"):
        cfg = load_config(f"experiments/{name}.toml", duration_s=60.0, imu_preset="paper-3dm-e10a-white")
        out[name] = (cfg, simulate(cfg))
    return out


def violations(cfg, rec: Recording, estimation=None) -> list[str]:
    """Every bound the run breaks (empty if it passes)."""
    est = estimation or cfg.estimation
    res = run_estimators(est, rec, gravity=cfg.gravity, rng=rng_for(cfg.seed, "rwrls"))
    bias = np.mean(rec.accel - rec.specific_force, axis=0)
    expected = np.degrees(tilt_from_accel(np.array([0.0, 0.0, cfg.gravity]) + bias))
    broken = []
    for name in est.estimators:
        if name == "paper_cf":  # the paper's slow CF from identity: studied, deliberately not bounded
            continue
        if est.estimators[name].filter == "gyro_only":  # the floor: no correction, nothing to bound
            continue
        stats = attitude_stats(rec.time, res.estimates[name].euler, rec.euler, WARMUP_S)
        for k, angle in enumerate(("roll", "pitch")):
            if abs(stats[angle].mean - expected[k]) > MEAN_TOL_DEG:
                broken.append(f"{name} {angle} mean {stats[angle].mean:.4f} vs {expected[k]:.4f}")
        if cfg.name == "swing":
            if stats["roll"].rmse > SWING_ROLL_RMSE_DEG:
                broken.append(f"{name} roll rmse {stats['roll'].rmse:.3f}")
            if stats["pitch"].rmse > SWING_PITCH_RMSE_DEG:
                broken.append(f"{name} pitch rmse {stats['pitch'].rmse:.3f}")
    return broken


@pytest.mark.parametrize("experiment", ["static", "swing"])
def test_filters_meet_the_bounds(runs, experiment):
    cfg, rec = runs[experiment]
    assert violations(cfg, rec) == []


def _flip_gyro_sign(rec):
    g = rec.gyro.copy()
    g[:, 1] *= -1.0
    return dataclasses.replace(rec, gyro=g)


def _swap_gyro_axes(rec):
    return dataclasses.replace(rec, gyro=rec.gyro[:, [1, 0, 2]].copy())


def _swap_accel_axes(rec):
    return dataclasses.replace(rec, accel=rec.accel[:, [1, 0, 2]].copy())


def _shift_one_sample(rec):
    late = np.vstack  # the IMU stream one sample late against the truth
    return dataclasses.replace(
        rec, gyro=late([rec.gyro[:1], rec.gyro[:-1]]), accel=late([rec.accel[:1], rec.accel[:-1]])
    )


FAULTS = {
    "gyro sign": _flip_gyro_sign,
    "swapped gyro axes": _swap_gyro_axes,
    "swapped accel axes": _swap_accel_axes,
    "one-sample shift": _shift_one_sample,
}


@pytest.mark.parametrize("fault", list(FAULTS))
def test_injected_faults_break_the_swing_bounds(runs, fault):
    cfg, rec = runs["swing"]
    assert violations(cfg, FAULTS[fault](rec)), f"{fault} was not caught"


@pytest.mark.parametrize("experiment", ["static", "swing"])
def test_disabled_correction_breaks_the_bounds(runs, experiment):
    cfg, rec = runs[experiment]
    est = cfg.estimation
    off = dataclasses.replace(
        est, estimators={k: dataclasses.replace(v, kp=0.0, ki=0.0) for k, v in est.estimators.items()}
    )
    assert violations(cfg, rec, off)


# (On a level, still table the gyro faults and an accelerometer axis swap are undetectable: the
# gyro reads zero and a swapped accelerometer is indistinguishable from one with another bias. The
# swing is where they show, and the tests above catch each of them there.)


def test_static_gyro_rmse_ordering(runs):
    """Our reading gives RLS < RW-RLS < raw on every axis (the paper's Table 2 has RW-RLS < RLS).

    The RLS predictor of white noise converges to small weights, so on a still table its output
    approaches the true rate (zero); RW-RLS feeds the weight update a weighted mean of past errors
    whose regressors do not match the current gain, and its weights wander more. The report states
    the disagreement with the paper; this test pins the behaviour so a change to it is noticed.
    """
    cfg, rec = runs["static"]
    res = run_estimators(cfg.estimation, rec, gravity=cfg.gravity, rng=rng_for(cfg.seed, "rwrls"))
    scored = rec.time >= WARMUP_S
    raw = gyro_rmse(rec.gyro, rec.body_rate, scored)
    rls = gyro_rmse(res.denoised["rls"], rec.body_rate, scored)
    rwrls = gyro_rmse(res.denoised["rwrls"], rec.body_rate, scored)
    assert np.all(rls < rwrls) and np.all(rwrls < raw), (raw, rls, rwrls)
    assert np.all(rls < 0.5 * raw)
