"""Peer estimators (testbench/evaluation/peers.py): ahrs 0.4.0 Mahony, Madgwick, EKF and x-io's
Fusion (imufusion 1.3.3, acceleration rejection on) through our convention adapter.

Ideal (noise-free) data are built here with scipy: ``gyro[k]`` is the constant body rate that
carries the truth from ``t_{k-1}`` to ``t_k``, ``accel[k]`` the specific force at ``t_k`` (+g on
body z when level). Measured accuracy on these data, t >= 10 s, 20 Hz (bounds below, with a small
margin; ahrs defaults k_P = 1, k_I = 0.3 / gain 0.033 / noises 0.3^2, 0.5^2):

=========  ===========================  ===========================================================
peer       max roll/pitch error (deg)   why
=========  ===========================  ===========================================================
mahony     0.283                        compares accel[k] with the a-priori q[k-1]: a lag of about
                                        one sample of rotation (5 deg/s * 0.05 s = 0.25 deg)
madgwick   0.378 (0.390 tilted swing)   same lag plus a gradient step bounded by its gain
ekf        1.1e-5                       corrects the predicted state: no lag
fusion     0.224                        explicit form like Mahony (one sample of lag); float32
=========  ===========================  ===========================================================

Every wrong adapter below (quaternion read as q_n^b, a NED/FRD remap without the gravity flip,
the EKF's ``frame='ENU'``) errs by tens of degrees on the same data.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from tolerances import SAFETY, U, perturbation_spread

from filters import conventions as cv
from testbench.core.results import EstimateTrack

ahrs = pytest.importorskip("ahrs")

imufusion = pytest.importorskip("imufusion")

from testbench.evaluation.peers import (  # noqa: E402
    AHRS_FRAMES,
    AHRS_PEERS,
    FUSION_SETTINGS,
    PEERS,
    FrameMap,
    PeersUnavailable,
    initial_quaternion,
    peer_speed,
    run_ahrs,
    run_peer,
    run_peers,
)

pytestmark = pytest.mark.numeric

DT = 0.05
G = cv.STANDARD_GRAVITY
#: Max roll/pitch error (deg) after 10 s on the noise-free swings (see the module docstring).
BOUND_DEG = {"mahony": 0.30, "madgwick": 0.42, "ekf": 1e-3, "fusion": 0.25}
SWAP_NED = ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0))  # ENU -> NED and RFU -> FRD


def ideal(euler: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(q_true, gyro, accel) for an Euler trajectory ``[roll, pitch, heading]`` (N, 3) at 20 Hz."""
    rot = cv.euler_to_rotation(euler)
    gyro = np.empty((len(euler), 3))
    gyro[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / DT
    gyro[0] = gyro[1]
    accel = rot.inv().apply(np.tile([0.0, 0.0, G], (len(euler), 1)))
    return cv.from_rotation(rot), gyro, accel


def swing(
    angle: int, duration: float = 60.0, offset_deg: tuple[float, float, float] = (0, 0, 0)
) -> np.ndarray:
    """The paper's swing, 20 deg amplitude, 5 deg/s peak: angle 0 = roll (body y), 1 = pitch (body x)."""
    t = np.arange(int(duration / DT)) * DT
    e = np.tile(np.deg2rad(offset_deg), (t.size, 1)).astype(float)
    amp = np.deg2rad(20.0)
    e[:, angle] += amp * np.sin(np.deg2rad(5.0) / amp * t)
    return e


def tilt_err_deg(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.abs(cv.euler_error(cv.quat_to_euler(q_est), cv.quat_to_euler(q_true))))[:, :2]


MOTIONS = {
    "roll_about_body_y": swing(0),
    "pitch_about_body_x": swing(1),
    "roll_swing_tilted_heading": swing(0, offset_deg=(0.0, -7.0, 40.0)),
}
LATE = np.arange(int(60.0 / DT)) * DT >= 10.0


def test_ideal_data_are_what_they_claim() -> None:
    q, gyro, accel = ideal(swing(0))
    assert np.allclose(gyro[:, [0, 2]], 0.0, atol=1e-12)  # roll is about body y
    assert np.max(np.abs(gyro[:, 1])) == pytest.approx(np.deg2rad(5.0), rel=1e-3)
    _, gyro, _ = ideal(swing(1))
    assert np.allclose(gyro[:, 1:], 0.0, atol=1e-12)  # pitch is about body x
    np.testing.assert_allclose(accel, cv.gravity_specific_force(q), atol=1e-12)


@pytest.mark.parametrize("peer", AHRS_PEERS)
def test_adapter_reproduces_ahrs_batch_output(peer: str) -> None:
    """The adapter adds no algorithm: ahrs' own batch run from the same q0 gives the same output."""
    q, gyro, accel = ideal(swing(0, 15.0, (5.0, -3.0, 20.0)))
    q0 = initial_quaternion(accel[0])
    cls = {"mahony": ahrs.filters.Mahony, "madgwick": ahrs.filters.Madgwick, "ekf": ahrs.filters.EKF}[peer]
    kw = {"frame": "NED"} if peer == "ekf" else {}

    def batch(g: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ref = cls(gyr=g, acc=a, frequency=1.0 / DT, q0=q0, **kw)
        return cv.canonical(ref.Q), getattr(ref, "b", np.zeros(3))

    ref_q, ref_b = batch(gyro, accel)
    est, bias = run_ahrs(peer, gyro, accel, DT)
    # ahrs' numbers: SAFETY x its own 2-ulp spread (tests/README.md; Madgwick's is ~1e-12 here, its
    # normalised gradient step divides by a vanishing gradient on ideal data), not bit for bit
    spread_q, spread_b = perturbation_spread(batch, [gyro, accel])
    np.testing.assert_allclose(est, ref_q, rtol=0, atol=SAFETY * spread_q + 8 * U)
    if peer == "mahony":
        np.testing.assert_allclose(bias[-1], ref_b, rtol=0, atol=SAFETY * spread_b + 8 * U)


@pytest.mark.parametrize("motion", list(MOTIONS))
@pytest.mark.parametrize("peer", PEERS)
def test_peer_tracks_truth_on_ideal_swings(peer: str, motion: str) -> None:
    q, gyro, accel = ideal(MOTIONS[motion])
    track = run_peer(peer, gyro, accel, DT)
    err = tilt_err_deg(track.quaternion, q)[LATE]
    assert err.max() < BOUND_DEG[peer], err.max(axis=0)
    if peer != "ekf":  # the lag is real: it is not accidentally zero
        assert err.max() > 0.2


WRONG = {
    "quaternion_read_as_q_n^b": FrameMap(peer_quaternion_is_nav_to_body=True),
    "ned_frd_without_gravity_flip": FrameMap(body=SWAP_NED, nav=SWAP_NED),
    "ekf_frame_enu": FrameMap(ekf_frame="ENU"),
}


WRONG_CASES = [(p, w) for w in WRONG for p in PEERS if w != "ekf_frame_enu" or p == "ekf"]


@pytest.mark.parametrize(("peer", "wrong"), WRONG_CASES)
def test_wrong_convention_fails_the_bound(peer: str, wrong: str) -> None:
    q, gyro, accel = ideal(MOTIONS["roll_about_body_y"])
    est, _ = run_ahrs(peer, gyro, accel, DT, frames=WRONG[wrong])
    err = tilt_err_deg(est, q)[LATE]
    assert err.max() > 10.0 > BOUND_DEG[peer]


@pytest.mark.parametrize("peer", PEERS)
def test_equivalent_mapping_gives_the_same_answer(peer: str) -> None:
    """NED/FRD *with* the accelerometer negated (gravity vector, as ahrs' a_ref = +z down expects) is
    the same convention as ours: same output to rounding -- the mapping is understood, not tuned."""
    q, gyro, accel = ideal(MOTIONS["roll_swing_tilted_heading"][:400])
    ours, _ = run_ahrs(peer, gyro, accel, DT, frames=AHRS_FRAMES)
    ned, _ = run_ahrs(peer, gyro, accel, DT, frames=FrameMap(body=SWAP_NED, nav=SWAP_NED, accel_sign=-1.0))
    if peer == "fusion":
        # Fusion zeroes its own (ZYX) heading during its 3 s startup, which is a different rotation in
        # the swapped frames; heading is unobservable, so the same answer is the same tilt (float32).
        assert tilt_err_deg(ned, ours).max() < 1e-4
        return
    np.testing.assert_allclose(ned, ours, atol=1e-9)
    if peer == "ekf":
        q0 = initial_quaternion(accel[0])
        enu_neg, _ = run_ahrs(peer, gyro, -accel, DT, q0=q0, frames=FrameMap(ekf_frame="ENU"))
        np.testing.assert_allclose(enu_neg, ours, atol=1e-12)


def test_static_tilted_pose() -> None:
    euler = np.tile(np.deg2rad([12.0, -8.0, 30.0]), (400, 1))  # 20 s
    q, gyro, accel = ideal(euler)
    assert not gyro.any()
    for peer in PEERS:  # started from the accelerometer tilt, every peer holds it exactly
        bound = 1e-5 if peer == "fusion" else 1e-9  # float32
        assert tilt_err_deg(run_peer(peer, gyro, accel, DT).quaternion, q).max() < bound
    level = [1.0, 0.0, 0.0, 0.0]
    ekf = run_peer("ekf", gyro, accel, DT, q0=level)
    err = tilt_err_deg(ekf.quaternion, q)
    assert err[0].max() > 7.0 and err[100:].max() < 0.01 and err[-1].max() < 1e-5  # converges in 5 s
    # ahrs 0.4.0 zero-gyro trap: Mahony and Madgwick return q unchanged when |gyro| == 0
    for peer in ("mahony", "madgwick"):
        stuck = tilt_err_deg(run_peer(peer, gyro, accel, DT, q0=level).quaternion, q)
        np.testing.assert_allclose(stuck[-1], [12.0, 8.0], atol=1e-9)
    # the same wrong adapter that fails the swings fails here, from the level start
    est, _ = run_ahrs("ekf", gyro, accel, DT, q0=level, frames=WRONG["quaternion_read_as_q_n^b"])
    assert tilt_err_deg(est, q)[-1].max() > 5.0


def test_estimate_tracks() -> None:
    q, gyro, accel = ideal(swing(0, 10.0))
    tracks = run_peers(gyro, accel, DT)
    assert list(tracks) == ["mahony", "madgwick", "ekf", "fusion"]
    for name, tr in tracks.items():
        assert isinstance(tr, EstimateTrack)
        assert (tr.name, tr.filter, tr.gyro_source) == (name, name, "raw")
        assert tr.quaternion.shape == (200, 4) and tr.bias.shape == (200, 3)
        assert tr.kp.shape == tr.alpha.shape == (200,) and not tr.kp.any() and not tr.alpha.any()
        assert tr.motion_class.dtype == np.int8 and np.all(tr.motion_class == -1)
        np.testing.assert_allclose(np.linalg.norm(tr.quaternion, axis=1), 1.0, atol=1e-12)
        assert np.all(tr.quaternion[:, 0] >= 0.0)
        assert tr.euler.shape == (200, 3)
    assert tracks["mahony"].bias.any() and not tracks["ekf"].bias.any() and not tracks["fusion"].bias.any()
    t = run_peer("mahony", gyro, accel, DT, params={"k_P": 0.5, "k_I": 0.1}, name="mahony_kp05")
    assert t.name == "mahony_kp05" and not np.allclose(t.quaternion, tracks["mahony"].quaternion)


def test_peer_speed_reports_every_peer() -> None:
    speed = peer_speed(n_samples=200, repeats=1)
    assert set(speed) == set(PEERS) and all(v > 0.0 for v in speed.values())


def test_bad_inputs_and_missing_ahrs(monkeypatch: pytest.MonkeyPatch) -> None:
    _, gyro, accel = ideal(swing(0, 1.0))
    with pytest.raises(ValueError, match="unknown peer"):
        run_peer("ukf", gyro, accel, DT)
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        run_peer("ekf", gyro[:, :2], accel, DT)
    with pytest.raises(ValueError, match="dt"):
        run_peer("ekf", gyro, accel, 0.0)
    with pytest.raises(ValueError, match="unknown fusion setting"):
        run_peer("fusion", gyro, accel, DT, params={"k_P": 1.0})
    monkeypatch.setitem(sys.modules, "ahrs", None)
    with pytest.raises(PeersUnavailable, match="install the 'peers' extra"):
        run_peer("mahony", gyro, accel, DT)
    monkeypatch.setitem(sys.modules, "imufusion", None)
    with pytest.raises(PeersUnavailable, match="install the 'peers' extra"):
        run_peer("fusion", gyro, accel, DT)


# --------------------------------------------------------------------------------------------------
# x-io Fusion: the adapter adds nothing, its frames hold, and its acceleration rejection acts
# --------------------------------------------------------------------------------------------------


def test_fusion_adapter_is_fusions_own_loop() -> None:
    """imufusion driven directly (deg/s, g, ENU, the adapter's settings) gives the adapter's output."""
    q, gyro, accel = ideal(swing(0, 15.0, (5.0, -3.0, 20.0)))
    ahrs_f = imufusion.Ahrs()
    ahrs_f.set_settings(
        imufusion.AhrsSettings(sample_rate=1.0 / DT, convention=imufusion.CONVENTION_ENU, **FUSION_SETTINGS)
    )
    ref = np.empty((len(q), 4))
    ref[0] = initial_quaternion(accel[0])
    ahrs_f.set_quaternion(ref[0])
    for k in range(1, len(q)):
        ahrs_f.update_no_magnetometer(np.degrees(gyro[k]), accel[k] / G)
        ref[k] = ahrs_f.get_quaternion()
    est, bias = run_ahrs("fusion", gyro, accel, DT)
    # float32 inside Fusion: the adapter's q0 (through its frame map, equal to 1e-16) may round
    # differently in the last float32 bit, nothing more
    np.testing.assert_allclose(est, cv.canonical(ref), atol=1e-6)
    assert not bias.any()


def test_fusion_frames_on_static_tilt_and_rotations() -> None:
    """Static tilt from a level start, and a rotation about each table axis: Fusion converges to and
    follows the truth (independent scipy trajectory); Fusion's NED convention with our data, which
    reads +g up, turns it upside down."""
    euler = np.tile(np.deg2rad([12.0, -8.0, 30.0]), (400, 1))
    q, gyro, accel = ideal(euler)
    err = tilt_err_deg(run_peer("fusion", gyro, accel, DT, q0=[1.0, 0.0, 0.0, 0.0]).quaternion, q)
    assert err[0].max() > 7.0 and err[-1].max() < 1e-4  # from level to the tilt (startup gain)
    for motion in ("roll_about_body_y", "pitch_about_body_x"):
        q, gyro, accel = ideal(MOTIONS[motion])
        tr = run_peer("fusion", gyro, accel, DT)
        err = tilt_err_deg(tr.quaternion, q)
        assert 0.2 < err[LATE].max() < BOUND_DEG["fusion"]
        # the swung angle is the one that moves: roll for body y, pitch for body x
        k = 0 if motion.startswith("roll") else 1
        swung = np.degrees(cv.quat_to_euler(tr.quaternion)[:, k])
        assert np.ptp(swung) == pytest.approx(40.0, abs=0.5)
    est, _ = run_ahrs("fusion", gyro, accel, DT, frames=FrameMap(body=SWAP_NED, nav=SWAP_NED))
    assert tilt_err_deg(est, q)[LATE].max() > 90.0


def test_fusion_acceleration_rejection_is_on() -> None:
    """A 2 s lateral 0.5 g push on a level, still table (true attitude level): with rejection on
    (10 deg, timeout 5 s) Fusion ignores the accelerometer and stays level; with it off it tilts
    towards the false vertical by degrees."""
    n = 400
    q, gyro, accel = ideal(np.zeros((n, 3)))
    gyro = gyro + 1e-6  # not exactly zero
    push = (np.arange(n) * DT >= 10.0) & (np.arange(n) * DT < 12.0)
    accel = accel.copy()
    accel[push, 0] += 0.5 * G
    on = tilt_err_deg(run_peer("fusion", gyro, accel, DT).quaternion, q)[push].max()
    off = tilt_err_deg(
        run_peer("fusion", gyro, accel, DT, params={"acceleration_rejection": 0.0}).quaternion, q
    )[push].max()
    assert on < 0.05 and off > 5.0, (on, off)
