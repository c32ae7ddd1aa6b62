"""The compiled Fusion AHRS (testbench/evaluation/fusion_kernel.py) against imufusion 1.3.3's own
``Ahrs`` object (its C library, one ``update_no_magnetometer`` + ``get_quaternion`` per sample).

Equality level (tests/README.md's policy: another library's numbers): **within float32 rounding**
-- every quaternion component of every sample within :data:`tolerances.SAFETY` times the
computation's own spread when the float32 inputs move by 2 float32 ulps (measured with the kernel,
which is cheap; imufusion's is the same within a factor of two), floored at 8 float32 roundoffs.
On x86-64 the kernel and the C library agree bit for bit today, but the C library's bits are its
compiler's (an FMA-contracting build on another architecture rounds differently), so that is not
asserted; the discrete branches (rejection, recovery, restarts) are compared exactly through the
flags. The cases: noisy static + swing motion, the startup ramp and heading hold, an
acceleration rejection followed by the timeout's recovery, gyroscope overrange restarts, zero and
upside-down accelerometer samples, chunked feeding, and other settings (gain, rejection off,
timeout off, rates). The mutants at the end show that the comparison sees a 1e-3 change of the gain
and a 1-degree change of the rejection angle.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_array_equal
from scipy.spatial.transform import Rotation

imufusion = pytest.importorskip("imufusion")
pytestmark = pytest.mark.numeric

from tolerances import SAFETY, perturbation_spread  # noqa: E402

from testbench.evaluation import fusion_kernel as fk  # noqa: E402
from testbench.evaluation.peers import FUSION_SETTINGS, run_ahrs  # noqa: E402

F32 = np.float32
DEFAULT = dict(FUSION_SETTINGS)


def reference(
    gyro_deg: np.ndarray, accel_g: np.ndarray, q0: np.ndarray, rate: float, **settings: Any
) -> dict:
    """imufusion driven directly: quaternions (float32, (n, 4)) and the flags after each sample."""
    ahrs = imufusion.Ahrs()
    ahrs.set_settings(
        imufusion.AhrsSettings(sample_rate=rate, convention=imufusion.CONVENTION_ENU, **settings)
    )
    ahrs.set_quaternion(q0)
    n = gyro_deg.shape[0]
    q = np.empty((n, 4), dtype=np.float32)
    startup = np.empty(n, dtype=bool)
    ignored = np.empty(n, dtype=bool)
    recovery = np.empty(n, dtype=bool)
    for k in range(n):
        ahrs.update_no_magnetometer(gyro_deg[k], accel_g[k])
        q[k] = ahrs.get_quaternion()
        flags, states = ahrs.get_flags(), ahrs.get_internal_states()
        startup[k], recovery[k] = flags.startup, flags.acceleration_recovery
        ignored[k] = states.accelerometer_ignored
    trigger = ahrs.get_internal_states().acceleration_recovery_trigger
    return {"q": q, "startup": startup, "ignored": ignored, "recovery": recovery, "trigger": trigger}


class Kernel:
    """The kernel with the adapter's calling convention (settings as AhrsSettings reads them)."""

    def __init__(self, q0: np.ndarray, rate: float, **settings: Any) -> None:
        s = {**DEFAULT, **settings}
        self.gain = F32(s["gain"])
        self.settings = fk.fusion_settings(
            F32(rate), self.gain, F32(s["gyroscope_range"]), F32(s["acceleration_rejection"]),
            F32(s["rejection_timeout"]),
        )  # fmt: skip
        self.state = fk.initial_state(q0, self.settings[5])

    def run(self, gyro_deg: np.ndarray, accel_g: np.ndarray) -> np.ndarray:
        q = np.full((gyro_deg.shape[0], 4), np.nan)
        period, rate, over_on, over_thr, rejection, timeout = self.settings
        g32, a32 = gyro_deg.astype(np.float32), accel_g.astype(np.float32)
        periods = np.array([period], dtype=np.float32)  # one value: the settings' period
        fk.fusion_imu(
            g32, a32, self.state, periods, self.gain, rate, over_on, over_thr, rejection, timeout, q, 0
        )
        return q


def kernel(
    gyro_deg: np.ndarray, accel_g: np.ndarray, q0: np.ndarray, rate: float, **settings: Any
) -> np.ndarray:
    return Kernel(q0, rate, **settings).run(gyro_deg, accel_g)


#: float32's unit roundoff, and the input perturbation of the spread (2 float32 ulps, in float64 ulps).
U32 = 2.0**-24
ULPS32 = 2.0 * 2**29


def fusion_tolerance(
    gyro: np.ndarray, accel: np.ndarray, q0: np.ndarray, rate: float, **settings: Any
) -> float:
    """SAFETY times the kernel's spread under 2-float32-ulp input perturbations, plus 8 roundoffs."""

    def run(g: np.ndarray, a: np.ndarray) -> np.ndarray:
        return kernel(g, a, q0, rate, **settings)

    return SAFETY * perturbation_spread(run, [gyro, accel], ulps=ULPS32)[0] + 8 * U32


def assert_fusion_close(q: np.ndarray, ref: np.ndarray, tol: float) -> None:
    """Float32 values (widened), imufusion's within ``tol`` (:func:`fusion_tolerance`)."""
    assert q.dtype == np.float64 and np.array_equal(q.astype(np.float32), q)  # float32 values, widened
    assert q.shape == ref.shape
    err = np.abs(q - ref.astype(np.float64)).max(initial=0.0)
    assert err <= tol, (err, tol)


def swing(n: int = 2400, rate: float = 20.0, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Static for 10 s, then a two-axis swing (up to ~20 deg, ~0.1 Hz) with a yaw drift: gyro
    (deg/s, white noise + bias) and accelerometer (g, specific force + noise), consistent rates."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    m = np.clip(t - 10.0, 0.0, None)
    ang = np.c_[0.35 * np.sin(0.6 * m), 0.25 * np.sin(0.45 * m + 0.3) * (m > 0), 0.02 * m]
    rot = Rotation.from_euler("xyz", ang)
    rates = np.gradient(ang, t, axis=0)
    gyro = np.degrees(rates) + 0.05 * rng.standard_normal((n, 3)) + [0.1, -0.05, 0.02]
    accel = rot.inv().apply([0.0, 0.0, 1.0]) + 0.01 * rng.standard_normal((n, 3))
    return gyro, accel


def q_tilted() -> np.ndarray:
    return Rotation.from_euler("xyz", [0.2, -0.15, 0.7]).as_quat()[[3, 0, 1, 2]]


@pytest.mark.parametrize("rate", [20.0, 100.0])
def test_static_and_swing(rate: float) -> None:
    gyro, accel = swing(n=int(40 * rate), rate=rate)
    q0 = np.array([1.0, 0.0, 0.0, 0.0])
    ref = reference(gyro, accel, q0, rate, **DEFAULT)
    assert_fusion_close(kernel(gyro, accel, q0, rate), ref["q"], fusion_tolerance(gyro, accel, q0, rate))
    assert ref["startup"][0] and not ref["startup"][-1]


def test_startup_ramp_and_heading_hold() -> None:
    """The first 3 s: gain 10 ramped down, rejection off, heading held at 0 (a yaw rate and a
    tilted, yawed start make both matter); the ramp ends inside the record."""
    rate = 20.0
    gyro, accel = swing(n=200, rate=rate)
    gyro[:, 2] += 30.0  # yaw rate: heading hold active during startup
    accel[:20] += [0.6, 0.0, 0.0]  # large error during startup: not rejected
    ref = reference(gyro, accel, q_tilted(), rate, **DEFAULT)
    q = kernel(gyro, accel, q_tilted(), rate)
    assert_fusion_close(q, ref["q"], fusion_tolerance(gyro, accel, q_tilted(), rate))
    n_startup = int(ref["startup"].sum())
    assert 50 <= n_startup <= 61 and ref["startup"][:n_startup].all()
    assert not ref["ignored"][:n_startup].any()  # rejection off during startup
    yaw = Rotation.from_quat(q[:n_startup, [1, 2, 3, 0]]).as_euler("ZYX")[:, 0]
    assert np.abs(yaw).max() < 1e-5  # heading held at 0
    assert np.abs(np.diff(Rotation.from_quat(q[n_startup:, [1, 2, 3, 0]]).as_euler("ZYX")[:, 0])).max() > 0.01


def linear_push(rate: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Static, then 0.5 g of sideways linear acceleration for 12 s (longer than the 5 s timeout)."""
    gyro, accel = swing(n=int(60 * rate), rate=rate)
    gyro[: int(10 * rate)] *= 0.1
    push = slice(int(15 * rate), int(27 * rate))
    accel[push] += [0.5, 0.2, 0.0]
    accel[int(40 * rate) : int(41 * rate)] = 0.0  # no accelerometer: no feedback, trigger held
    accel[int(45 * rate)] = [0.0, 0.0, -1.0]  # upside down: normalised residual
    return gyro, accel


def test_acceleration_rejection_then_recovery() -> None:
    rate = 20.0
    gyro, accel = linear_push(rate)
    ref = reference(gyro, accel, q_tilted(), rate, **DEFAULT)
    tol = fusion_tolerance(gyro, accel, q_tilted(), rate)
    assert_fusion_close(kernel(gyro, accel, q_tilted(), rate), ref["q"], tol)
    push = slice(int(15 * rate), int(27 * rate))
    assert ref["ignored"][push].sum() > 50  # rejected at first ...
    assert ref["recovery"][push].sum() > 20  # ... then the timeout's recovery (trigger > threshold)
    assert not ref["ignored"][push][-20:].any()


def test_chunks_equal_one_call() -> None:
    """Cuts inside the startup, inside the rejection and the recovery: the state carries over."""
    rate = 20.0
    gyro, accel = linear_push(rate)
    cuts = [0, 1, 2, 30, 61, 350, 420, 500, 800, gyro.shape[0]]
    whole = kernel(gyro, accel, q_tilted(), rate)
    ref = reference(gyro, accel, q_tilted(), rate, **DEFAULT)
    tol = fusion_tolerance(gyro, accel, q_tilted(), rate)
    assert_fusion_close(whole, ref["q"], tol)
    k = Kernel(q_tilted(), rate)
    parts = []
    for i, j in zip(cuts[:-1], cuts[1:], strict=True):
        parts.append(k.run(gyro[i:j], accel[i:j]))
        # the carried state is imufusion's at the cut: quaternion, startup and recovery flags
        assert np.abs(k.state[:4] - ref["q"][j - 1]).max() <= tol
        assert bool(k.state[5]) == ref["startup"][j - 1]
        assert (k.state[6] > k.state[7]) == ref["recovery"][j - 1]
    assert_array_equal(np.concatenate(parts), whole)  # our own invariant: bit for bit
    assert k.state[6] / k.settings[5] == ref["trigger"]  # the recovery trigger, as imufusion reports it
    ends = np.array(cuts[1:]) - 1
    assert (
        {bool(r) for r in ref["recovery"][ends]} == {bool(r) for r in ref["startup"][ends]} == {True, False}
    )


SETTINGS = [
    ({"gain": 1.0}, 20.0),
    ({"gain": 0.2, "acceleration_rejection": 5.0}, 20.0),
    ({"acceleration_rejection": 0.0}, 20.0),  # rejection off
    ({"rejection_timeout": 0.0}, 20.0),  # timeout 0: rejection off
    ({"rejection_timeout": 2.0}, 50.0),
    ({"gain": 0.0}, 20.0),  # gyro only, rejection off
    ({"gyroscope_range": 40.0}, 20.0),  # overrange: soft restarts
    ({}, 100.0),
    ({}, 12.5),
]


@pytest.mark.parametrize(("settings", "rate"), SETTINGS, ids=[f"{s}-{r}" for s, r in SETTINGS])
def test_other_settings(settings: dict, rate: float) -> None:
    gyro, accel = linear_push(rate)
    if "gyroscope_range" in settings:
        gyro[int(35 * rate) : int(35 * rate) + 3] = [45.0, -10.0, 5.0]
    full = {**DEFAULT, **settings}
    ref = reference(gyro, accel, q_tilted(), rate, **full)
    tol = fusion_tolerance(gyro, accel, q_tilted(), rate, **settings)
    assert_fusion_close(kernel(gyro, accel, q_tilted(), rate, **settings), ref["q"], tol)
    if "gyroscope_range" in settings:  # the restart re-entered the startup
        i = int(35 * rate)
        assert not ref["startup"][i - 1] and ref["startup"][i]


def test_adapter_equals_imufusion_path() -> None:
    """Through the adapter (rad/s, m/s^2, our frames): compiled == per-sample imufusion, and the
    settings' overrides reach the kernel."""
    gyro, accel = linear_push()
    g, a = np.radians(gyro), accel * 9.80665
    for params in ({}, {"gain": 0.3, "acceleration_rejection": 4.0}):
        got = run_ahrs("fusion", g, a, 0.05, params=params)
        ref = run_ahrs("fusion", g, a, 0.05, params=params, implementation="ahrs")
        assert (
            np.abs(got[0] - ref[0]).max()
            <= SAFETY
            * perturbation_spread(
                lambda g, a: run_ahrs("fusion", g, a, 0.05, params=params)[0],  # noqa: B023 - called here
                [g, a],
                ulps=ULPS32,
            )[0]
            + 8 * U32
        )


def test_mutants_are_seen() -> None:
    """A wrong constant fails the tolerance: the gain off by 1e-3, the rejection timeout short by two
    samples (recovery starts earlier), the rejection angle above the push's ~28 deg error."""
    rate = 20.0
    gyro, accel = linear_push(rate)
    ref = reference(gyro, accel, q_tilted(), rate, **DEFAULT)["q"].astype(np.float64)
    tol = fusion_tolerance(gyro, accel, q_tilted(), rate)
    assert_fusion_close(kernel(gyro, accel, q_tilted(), rate), ref.astype(np.float32), tol)
    assert tol < 1e-5  # each mutant below is outside the tolerance
    off_gain = kernel(gyro, accel, q_tilted(), rate, gain=0.5 + 1e-3)
    assert np.abs(off_gain - ref).max() > 1e-5
    off_timeout = kernel(gyro, accel, q_tilted(), rate, rejection_timeout=4.9)
    assert np.abs(off_timeout - ref).max() > 1e-4
    off_angle = kernel(gyro, accel, q_tilted(), rate, acceleration_rejection=30.0)
    assert np.abs(off_angle - ref).max() > 1e-2


def test_random_settings_and_motion() -> None:
    """Random starts, rates up to ~300 deg/s, accelerometer directions anywhere (zero rows too) and
    random settings (rejection and overrange on and off): within rounding in every case."""
    rng = np.random.default_rng(7)
    for case in range(40):
        n = 1000
        rate = float(rng.choice([10.0, 20.0, 50.0, 100.0, 400.0, 33.3]))
        gyro = rng.standard_normal((n, 3)) * rng.uniform(0.1, 150.0, (n, 1))
        accel = Rotation.random(n, random_state=case).apply([0.0, 0.0, 1.0]) * rng.uniform(0.2, 3.0, (n, 1))
        accel[rng.integers(0, n, 5)] = 0.0
        settings = {
            "gain": float(rng.choice([0.0, rng.uniform(0.0, 2.0)])),
            "acceleration_rejection": float(rng.choice([0.0, rng.uniform(1.0, 90.0)])),
            "rejection_timeout": float(rng.choice([0.0, rng.uniform(0.05, 3.0)])),
            "gyroscope_range": float(rng.choice([0.0, rng.uniform(100.0, 400.0)])),
        }
        q0 = Rotation.random(random_state=100 + case).as_quat()[[3, 0, 1, 2]]
        ref = reference(gyro, accel, q0, rate, **{**DEFAULT, **settings})
        tol = fusion_tolerance(gyro, accel, q0, rate, **settings)
        assert_fusion_close(kernel(gyro, accel, q0, rate, **settings), ref["q"], tol)


def test_exactly_opposite_accelerometer() -> None:
    """Level start, accelerometer exactly upside down: the residual's cross product is zero
    (Residual's zero branch: no NaN), then a small tilt makes it the normalised cross."""
    gyro = np.zeros((80, 3))
    accel = np.tile([0.0, 0.0, -1.0], (80, 1))
    accel[40:] = [0.0, 1e-3, -1.0]
    for settings in ({}, {"rejection_timeout": 0.0}):
        ref = reference(gyro, accel, np.array([1.0, 0.0, 0.0, 0.0]), 20.0, **{**DEFAULT, **settings})
        q = kernel(gyro, accel, np.array([1.0, 0.0, 0.0, 0.0]), 20.0, **settings)
        assert_fusion_close(
            q, ref["q"], fusion_tolerance(gyro, accel, np.array([1.0, 0, 0, 0]), 20.0, **settings)
        )
        assert_array_equal(q[:40], np.tile([1.0, 0.0, 0.0, 0.0], (40, 1)))
        assert not np.array_equal(q[-1], q[0])
