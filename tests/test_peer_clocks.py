"""The peers on a real clock: per-sample ``dt`` (issue 24, item 1; docs/real_clocks.md).

A jittered record (each interval drawn uniformly within +-20 % of the nominal 50 ms) of an analytic
two-axis swing: the truth is a closed-form attitude, the gyro the exact mean body rate over each
sample's own interval (scipy ``Rotation``: the increment's rotation vector over its ``dt``), the
accelerometer the specific force at the sample's time plus white noise.

- Each peer's per-sample-dt result (compiled kernels, the default) equals its library stepped
  sample by sample with that sample's dt -- ahrs' ``updateIMU(q, gyr, acc, dt=dt[k])`` /
  ``EKF.update(q, gyr, acc, dt=dt[k])``, imufusion's ``set_sample_period(dt[k])`` before each
  ``update_no_magnetometer`` -- written out here, not through the adapter's loop. Tolerance
  (tests/README.md, another library's numbers): SAFETY times the reference's own spread under
  2-ulp input perturbations (2 float32 ulps for Fusion), plus 8 roundoffs.
- Using the nominal dt on the same jittered data gives a measurably larger tilt error against the
  truth than the per-sample dt (the feature matters).
- Chunked feeding with per-sample dt equals one call (own invariant: bit for bit).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters import conventions as cv

ahrs = pytest.importorskip("ahrs")
imufusion = pytest.importorskip("imufusion")

from tolerances import SAFETY, U, perturbation_spread  # noqa: E402

from testbench.evaluation.peers import FUSION_SETTINGS, PEERS, PeerFilter, initial_quaternion  # noqa: E402

pytestmark = pytest.mark.numeric

G = cv.STANDARD_GRAVITY
T = 0.01  # nominal interval (s): 100 Hz, as the public handheld CSV
JITTER = 0.2  # +-20 % of T
NOISE = 0.05  # accelerometer white noise (m/s^2)
N = 3000  # 30 s
WARMUP_S = 5.0  # past Fusion's 3 s startup ramp and the filters' convergence
#: Input perturbation of the spread, in float64 ulps: 2 (Fusion: 2 float32 ulps, its working type).
SPREAD_ULPS = {"fusion": 2.0 * 2**29}


def _attitude(t: np.ndarray) -> Rotation:
    """The truth ``q_b^n``: roll 25 deg at 1.05 Hz, pitch 15 deg at 0.66 Hz (up to ~3 rad/s, a
    handheld motion: fast enough that a wrong interval shows above each peer's own error)."""
    roll = np.deg2rad(25.0) * np.sin(2 * np.pi * 1.05 * t)
    pitch = np.deg2rad(15.0) * np.sin(2 * np.pi * 0.66 * t + 0.7)
    return cv.euler_to_rotation(np.column_stack([roll, pitch, np.zeros_like(t)]))


def jittered_record(seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, dt, gyro, accel, truth_q)``: ``dt[k]`` ends at sample ``k`` (``dt[0] = T``)."""
    rng = np.random.default_rng(seed)
    dt = T * (1.0 + rng.uniform(-JITTER, JITTER, N))
    dt[0] = T
    t = np.cumsum(dt) - dt[0]
    rot = _attitude(t)
    gyro = np.empty((N, 3))
    gyro[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt[1:, None]  # mean body rate over dt[k]
    gyro[0] = gyro[1]
    accel = rot.inv().apply(np.tile([0.0, 0.0, G], (N, 1))) + NOISE * rng.standard_normal((N, 3))
    return t, dt, gyro, accel, cv.from_rotation(rot)


def library_reference(peer: str, gyro: np.ndarray, accel: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """The library's own filter stepped sample by sample with that sample's ``dt`` (identity frames:
    our data go in unchanged, peers.py's convention mapping), started from the adapter's q0."""
    q = np.empty((len(gyro), 4))
    q[0] = initial_quaternion(accel[0])
    if peer == "fusion":
        f = imufusion.Ahrs()
        enu = imufusion.CONVENTION_ENU
        f.set_settings(imufusion.AhrsSettings(sample_rate=1.0 / dt[0], convention=enu, **FUSION_SETTINGS))
        f.set_quaternion(q[0])
        for k in range(1, len(gyro)):
            f.set_sample_period(dt[k])
            f.update_no_magnetometer(np.degrees(gyro[k]), accel[k] / G)
            q[k] = f.get_quaternion()
        return cv.canonical(q)
    if peer == "mahony":
        step = ahrs.filters.Mahony(frequency=1.0 / T).updateIMU
    elif peer == "madgwick":
        step = ahrs.filters.Madgwick(frequency=1.0 / T).updateIMU
    else:
        step = ahrs.filters.EKF(frequency=1.0 / T, frame="NED").update
    for k in range(1, len(gyro)):
        q[k] = step(q[k - 1], gyro[k], accel[k], dt=dt[k])
    return cv.canonical(q)


def tilt_error_deg(q: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Angle between the estimated and the true body-frame vertical (heading-free), per sample."""
    up = np.array([0.0, 0.0, 1.0])
    est = cv.to_rotation(q).inv().apply(up)
    tru = cv.to_rotation(truth).inv().apply(up)
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", est, tru), -1.0, 1.0)))


def tilt_rms(q: np.ndarray, truth: np.ndarray, t: np.ndarray) -> float:
    e = tilt_error_deg(q, truth)[t >= WARMUP_S]
    return float(np.sqrt(np.mean(e**2)))


@pytest.fixture(scope="module")
def record() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    return jittered_record()


@pytest.mark.parametrize("peer", PEERS)
def test_per_sample_dt_equals_the_library_stepped_with_each_dt(peer: str, record: tuple) -> None:
    t, dt, gyro, accel, truth = record
    got, _ = PeerFilter(peer).run_arrays(gyro, accel, dt)
    ref = library_reference(peer, gyro, accel, dt)
    spread = perturbation_spread(
        lambda g, a: library_reference(peer, g, a, dt), [gyro, accel], ulps=SPREAD_ULPS.get(peer, 2.0)
    )[0]
    u = 2.0**-24 if peer == "fusion" else U  # Fusion computes in float32
    tol = SAFETY * spread + 8 * u
    diff = float(np.abs(got - ref).max())
    assert diff <= tol, (peer, diff, tol)
    # the ahrs-objects path of the adapter steps the same library calls
    objects, _ = PeerFilter(peer, implementation="ahrs").run_arrays(gyro, accel, dt)
    assert float(np.abs(objects - ref).max()) <= tol
    # and it is a real estimate: near the truth (measured 0.02 .. 0.54 deg RMS; an untracked
    # 25 deg swing is ~15 deg)
    assert tilt_rms(got, truth, t) < 1.5


@pytest.mark.parametrize("peer", PEERS)
def test_the_nominal_dt_on_jittered_data_is_measurably_worse(peer: str, record: tuple) -> None:
    """The same jittered data with the scalar nominal interval (what the peers were limited to
    before): the attitude integrates each sample's rate over the wrong interval. Measured tilt RMS
    (deg, per-sample / nominal): Mahony 0.21 / 1.11, Madgwick 0.54 / 1.01, EKF 0.022 / 1.48,
    Fusion 0.10 / 1.64."""
    t, dt, gyro, accel, truth = record
    per_sample, _ = PeerFilter(peer).run_arrays(gyro, accel, dt)
    nominal, _ = PeerFilter(peer).run_arrays(gyro, accel, T)
    e_per, e_nom = tilt_rms(per_sample, truth, t), tilt_rms(nominal, truth, t)
    assert e_nom > 1.5 * e_per, (peer, e_per, e_nom)


@pytest.mark.parametrize("peer", PEERS)
def test_chunks_with_per_sample_dt_equal_one_call(peer: str, record: tuple) -> None:
    _, dt, gyro, accel, _ = record
    whole, b_whole = PeerFilter(peer).run_arrays(gyro, accel, dt)
    f = PeerFilter(peer)
    parts = [f.run_arrays(gyro[i : i + 257], accel[i : i + 257], dt[i : i + 257]) for i in range(0, N, 257)]
    assert np.array_equal(np.concatenate([p[0] for p in parts]), whole)
    assert np.array_equal(np.concatenate([p[1] for p in parts]), b_whole)


def test_bad_per_sample_dt_is_refused_naming_the_sample(record: tuple) -> None:
    _, dt, gyro, accel, _ = record
    bad = dt.copy()
    bad[17] = 0.0
    with pytest.raises(ValueError, match=r"dt\[17\] = 0.0"):
        PeerFilter("mahony").run_arrays(gyro, accel, bad)
    with pytest.raises(ValueError, match="shape"):
        PeerFilter("mahony").run_arrays(gyro, accel, dt[:-1])
    f = PeerFilter("madgwick")
    f.run_arrays(gyro[:10], accel[:10], T)
    with pytest.raises(ValueError, match="one dt per sample"):
        f.run_arrays(gyro[10:20], accel[10:20], 2 * T)
