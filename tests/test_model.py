"""The turntable MJCF and its loader: names, kinematics, frames, servo behaviour, JointSpec values."""

from __future__ import annotations

import ctypes.util
import dataclasses
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from filters.conventions import canonical, from_rotation, quat_multiply, to_rotation
from testbench.core.paths import default_model_path, models_dir
from testbench.simulation.model import SENSOR_NAMES, ModelError, Turntable, load_turntable

pytestmark = pytest.mark.numeric

DEG = np.pi / 180.0


@pytest.fixture(scope="module")
def table() -> Turntable:
    return load_turntable()


def _data_at(table: Turntable, main: float, pitch: float) -> mujoco.MjData:
    m = table.model
    d = table.make_data()
    d.qpos[m.jnt_qposadr[m.joint("main").id]] = main
    d.qpos[m.jnt_qposadr[m.joint("pitch").id]] = pitch
    mujoco.mj_kinematics(m, d)
    return d


def _same_rotation(q1: np.ndarray, q2: np.ndarray, atol: float = 1e-12) -> bool:
    return bool(np.allclose(canonical(q1), canonical(q2), atol=atol))


# ----------------------------------------------------------------------------------------- loading


def test_loads_with_options(table: Turntable) -> None:
    m = table.model
    # Semi-implicit Euler with every force explicit, so the accelerometer's qacc is what is integrated.
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    assert m.opt.timestep == 0.001
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.80665])
    assert table.path == default_model_path().resolve()
    assert table.xml == default_model_path().read_text(encoding="utf-8")
    assert (m.nq, m.nv, m.nu) == (2, 2, 2)


def test_timestep_override_and_bad_input(tmp_path: Path) -> None:
    assert load_turntable(timestep=0.002).model.opt.timestep == 0.002
    with pytest.raises(ModelError):
        load_turntable(timestep=0.0)
    with pytest.raises(ModelError, match="cannot load"):
        load_turntable(tmp_path / "missing.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text(default_model_path().read_text().replace('name="imu_gyro"', 'name="gyro0"'))
    with pytest.raises(ModelError, match="imu_gyro"):
        load_turntable(bad)


def test_names_exist(table: Turntable) -> None:
    m = table.model
    for kind, names in (
        (mujoco.mjtObj.mjOBJ_BODY, ("base", "outer", "platform")),
        (mujoco.mjtObj.mjOBJ_JOINT, ("main", "pitch")),
        (mujoco.mjtObj.mjOBJ_ACTUATOR, ("main", "pitch")),
        (mujoco.mjtObj.mjOBJ_SITE, ("imu",)),
        (mujoco.mjtObj.mjOBJ_SENSOR, SENSOR_NAMES),
        (mujoco.mjtObj.mjOBJ_KEY, ("level",)),
    ):
        for name in names:
            assert mujoco.mj_name2id(m, kind, name) >= 0, (kind, name)
    # Menagerie style: every joint, actuator and site is named.
    assert all(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt))
    assert all(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, i) for i in range(m.nu))
    assert all(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, i) for i in range(m.nsite))


def test_sensor_slices(table: Turntable) -> None:
    s = table.sensor_slices
    assert list(s) == list(SENSOR_NAMES)
    dims = {k: v.stop - v.start for k, v in s.items()}
    assert dims == {
        "imu_gyro": 3,
        "imu_accel": 3,
        "imu_quat": 4,
        "imu_pos": 3,
        "main_pos": 1,
        "main_vel": 1,
        "pitch_pos": 1,
        "pitch_vel": 1,
    }
    m = table.model
    assert m.sensor("imu_quat").objtype == mujoco.mjtObj.mjOBJ_SITE
    # Slices read the right sensors: joint angles and site pose at a non-zero pose.
    d = _data_at(table, 0.3, -0.2)
    mujoco.mj_forward(m, d)
    assert d.sensordata[s["main_pos"]][0] == pytest.approx(0.3)
    assert d.sensordata[s["pitch_pos"]][0] == pytest.approx(-0.2)
    np.testing.assert_allclose(d.sensordata[s["imu_pos"]], d.site_xpos[m.site("imu").id])
    assert _same_rotation(d.sensordata[s["imu_quat"]], d.site_xquat[m.site("imu").id])


# ------------------------------------------------------------------------------------- kinematics


def test_level_keyframe_is_identity(table: Turntable) -> None:
    m = table.model
    d = table.make_data()
    s = table.sensor_slices
    # MuJoCo's forward kinematics of the level keyframe: a few roundings of unit values (1e-15 = 9 u)
    np.testing.assert_allclose(d.sensordata[s["imu_quat"]], [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(d.site_xmat[m.site("imu").id].reshape(3, 3), np.eye(3), atol=1e-15)
    # Ideal accelerometer at rest, level: +g on body z (design.md section 3); the table is balanced,
    # so it does not even start to move.
    np.testing.assert_allclose(d.sensordata[s["imu_accel"]], [0.0, 0.0, 9.80665], atol=1e-9)
    np.testing.assert_allclose(d.sensordata[s["imu_gyro"]], 0.0, atol=1e-15)


def test_hinge_axes_at_zero_pose(table: Turntable) -> None:
    m = table.model
    d = _data_at(table, 0.0, 0.0)
    np.testing.assert_allclose(d.xaxis[m.joint("main").id], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(d.xaxis[m.joint("pitch").id], [1.0, 0.0, 0.0], atol=1e-15)
    # Both axes pass through the same point (the axes intersection).
    np.testing.assert_allclose(d.xanchor[m.joint("main").id], d.xanchor[m.joint("pitch").id], atol=1e-15)


@pytest.mark.parametrize("main_deg", [-135.0, -20.0, 7.5, 20.0, 90.0, 400.0])
def test_main_alone_is_rotation_about_y(table: Turntable, main_deg: float) -> None:
    d = _data_at(table, main_deg * DEG, 0.0)
    q = d.site_xquat[table.model.site("imu").id]
    expected = from_rotation(Rotation.from_rotvec([0.0, main_deg * DEG, 0.0]))
    assert _same_rotation(q, expected)


def test_pitch_after_main(table: Turntable) -> None:
    # Pitch is carried by the outer gimbal: q = Ry(main) * Rx(pitch) (intrinsic y then x).
    d = _data_at(table, 0.4, -0.7)
    q = d.site_xquat[table.model.site("imu").id]
    expected = from_rotation(Rotation.from_euler("YX", [0.4, -0.7]))
    assert _same_rotation(q, expected)


def test_frames_compose_to_mujoco_site_pose(table: Turntable) -> None:
    frames = table.frames()
    assert [(f.parent, f.child) for f in frames] == [
        ("world", "base"),
        ("base", "outer"),
        ("outer", "platform"),
        ("platform", "imu"),
    ]
    assert [f.joint for f in frames] == [None, "main", "pitch", None]
    m = table.model
    site = m.site("imu").id
    rng = np.random.default_rng(7)
    for _ in range(25):
        angles = {
            "main": rng.uniform(-2 * np.pi, 2 * np.pi),
            "pitch": rng.uniform(*table.joints["pitch"].range_rad),
        }
        d = _data_at(table, angles["main"], angles["pitch"])
        pos, quat = np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0])
        for f in frames:
            qf = f.quaternions(angles[f.joint] if f.joint else 0.0)[0]
            pos = pos + to_rotation(quat).apply(f.translation)
            quat = quat_multiply(quat, qf)
        # MuJoCo's chain of frames against ours (scipy): ~10 products of O(0.1 m) offsets and unit rotations
        np.testing.assert_allclose(pos, d.site_xpos[site], atol=1e-14)
        assert _same_rotation(quat, d.site_xquat[site], atol=1e-14)


def test_lever_arm(table: Turntable) -> None:
    np.testing.assert_allclose(table.imu_lever_arm, [0.03, 0.02, 0.04], atol=1e-15)
    # Usable directly with scipy (Rotation.apply refuses read-only buffers).
    Rotation.from_rotvec([0.0, 0.3, 0.0]).apply(table.imu_lever_arm)
    # Equals the site position relative to the axes intersection, in the platform frame, at any pose.
    m = table.model
    d = _data_at(table, 0.9, -0.6)
    platform = m.body("platform").id
    rel = d.site_xpos[m.site("imu").id] - d.xanchor[m.joint("pitch").id]
    np.testing.assert_allclose(d.xmat[platform].reshape(3, 3).T @ rel, table.imu_lever_arm, atol=1e-15)
    # Off both axes, so rotation about either gives centripetal/tangential specific force.
    assert np.hypot(table.imu_lever_arm[0], table.imu_lever_arm[2]) > 0.01  # distance from y (main)
    assert np.hypot(table.imu_lever_arm[1], table.imu_lever_arm[2]) > 0.01  # distance from x (pitch)


def test_no_contacts_anywhere_in_range() -> None:
    """The shipped model skips contact detection (its parts cannot touch): checked here with the
    detection switched back on, over the whole joint range."""
    for name in ("turntable.xml", "scene.xml"):
        m = mujoco.MjModel.from_xml_path(str(models_dir() / name))
        assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT  # what the physics runs with
        m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        d = mujoco.MjData(m)
        rng = np.random.default_rng(3)
        for _ in range(300):
            d.qpos[:] = [rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi / 2, np.pi / 2)]
            mujoco.mj_forward(m, d)
            assert d.ncon == 0, (name, d.qpos)


# ------------------------------------------------------------------------------------- JointSpec


def test_integrated_velocity_is_the_sensed_acceleration(table: Turntable) -> None:
    """v_{k+1} = v_k + dt qacc_k exactly, qacc_k being what mj_forward (and so the accelerometer) computes."""
    m = table.model
    d = table.make_data()
    worst = peak = 0.0
    for k in range(200):  # a servo accelerating hard on both axes (the velocity terms kv, c are large)
        d.ctrl[:] = [0.2 * min(k + 1, 100) * 1e-3, -0.1 * min(k + 1, 100) * 1e-3]
        mujoco.mj_forward(m, d)
        qacc, v0 = d.qacc.copy(), d.qvel.copy()
        mujoco.mj_step(m, d)
        worst = max(worst, float(np.max(np.abs((d.qvel - v0) / m.opt.timestep - qacc))))
        peak = max(peak, float(np.max(np.abs(qacc))))
    assert peak > 5.0  # rad/s^2 (9.5)
    assert worst < 1e-9  # round-off; implicitfast gives 2.3 rad/s^2 here


def test_timestep_beyond_the_explicit_stability_bound_is_refused() -> None:
    """The single-axis bound a + 2b < 4 is where the linearised two-axis step loses stability."""
    spec = load_turntable().joints["main"]
    # (kp dt^2 + 2 (kv + c) dt) / I = 4: the larger root, by hand.
    a2, b1 = spec.kp / spec.inertia, 2.0 * (spec.kv + spec.damping) / spec.inertia
    bound = (-b1 + np.sqrt(b1 * b1 + 16.0 * a2)) / (2.0 * a2)
    assert 6e-3 < bound < 7e-3  # 6.6x the shipped 1 ms step
    for factor, stable in ((0.99, True), (1.01, False)):
        dt = factor * bound
        if stable:
            m = load_turntable(timestep=dt).model
        else:
            with pytest.raises(ModelError, match="servo 'main'.*needs < 4"):
                load_turntable(timestep=dt)
            m = load_turntable().model
            m.opt.timestep = dt
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        a = np.zeros((2 * m.nv, 2 * m.nv))
        mujoco.mjd_transitionFD(m, d, 1e-8, True, a, None, None, None)
        rho = np.max(np.abs(np.linalg.eigvals(a)))
        assert (rho < 1.0) == stable, (factor, rho)


def test_joint_specs_match_xml(table: Turntable) -> None:
    root = ET.fromstring(table.xml)
    numerics = {n.get("name"): float(n.get("data")) for n in root.iter("numeric")}
    joints = {j.get("name"): j for j in root.iter("joint") if j.get("name")}
    actuators = {a.get("name"): a for a in root.find("actuator")}
    m = table.model
    for name, spec in table.joints.items():
        assert spec.name == name
        act = actuators[name]
        assert act.tag == "position" and act.get("joint") == name
        assert spec.kp == float(act.get("kp"))
        assert spec.kv == float(act.get("kv"))
        assert spec.torque_limit == max(abs(float(v)) for v in act.get("forcerange").split())
        jnt = joints[name]
        if jnt.get("limited") == "false":
            assert spec.range_rad == (-np.inf, np.inf)
        else:
            assert spec.range_rad == tuple(float(v) for v in jnt.get("range").split())
        assert spec.damping == float(jnt.get("damping"))
        assert spec.armature == float(jnt.get("armature"))
        assert spec.max_rate_rad_s == pytest.approx(numerics[f"{name}_max_rate_deg_s"] * DEG, rel=1e-15)
        assert spec.max_accel_rad_s2 == pytest.approx(numerics[f"{name}_max_accel_deg_s2"] * DEG, rel=1e-15)
        # Inertia = mass-matrix diagonal at level, which includes the armature.
        d = table.make_data()
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        dof = m.jnt_dofadr[m.joint(name).id]
        assert spec.inertia == full[dof, dof]
        assert spec.inertia > spec.armature > 0.0
        # The servo is a well-damped loop that 1 kHz resolves, and the acceleration limit is reachable.
        assert 0.9 < spec.damping_ratio < 1.1
        assert spec.natural_frequency_rad_s * m.opt.timestep < 0.2
        assert (
            spec.max_accel_rad_s2 * spec.inertia + spec.damping * spec.max_rate_rad_s
            < 0.5 * spec.torque_limit
        )
    assert table.joints["main"].range_rad == (-np.inf, np.inf)  # continuous, slip ring
    assert table.joints["pitch"].range_rad == pytest.approx((-np.pi / 2, np.pi / 2))
    assert table.joints["main"].inertia == pytest.approx(0.13964, rel=1e-4)
    assert table.joints["pitch"].inertia == pytest.approx(0.0081151, rel=1e-4)


def test_max_accel_falls_back_to_torque(tmp_path: Path) -> None:
    text = default_model_path().read_text()
    text = text.replace('<numeric name="pitch_max_accel_deg_s2" data="1000"/>', "")
    p = tmp_path / "turntable.xml"
    p.write_text(text)
    spec = load_turntable(p).joints["pitch"]
    assert spec.max_accel_rad_s2 == pytest.approx(
        (0.8 * spec.torque_limit - spec.damping * spec.max_rate_rad_s) / spec.inertia
    )


# ------------------------------------------------------------------------------------------ servo


def _simulate(
    table: Turntable, reference, seconds: float, exact: bool = False
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step at 1 kHz with the runner's feed-forward control (or ``JointSpec.control`` if ``exact``).

    Returns time, joint angles and reference after each step.
    """
    m = table.model
    d = mujoco.MjData(m)
    specs = [table.joints["main"], table.joints["pitch"]]
    kp = np.array([s.kp for s in specs])
    kv = np.array([s.kv for s in specs])
    inertia = np.array([s.inertia for s in specs])
    q, v, _ = reference(0.0)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_forward(m, d)
    n = int(round(seconds / m.opt.timestep))
    t, qs, refs = np.empty(n), np.empty((n, 2)), np.empty((n, 2))
    for k in range(n):
        q, v, a = reference(d.time)
        if exact:
            d.ctrl[:] = [s.control(q[i], v[i], a[i]) for i, s in enumerate(specs)]
        else:
            d.ctrl[:] = q + kv / kp * v + inertia / kp * a
        mujoco.mj_step(m, d)
        t[k], qs[k], refs[k] = d.time, d.qpos, reference(d.time)[0]
    assert d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 0
    return t, qs, refs


def _quintic_move(target: np.ndarray, duration: float):
    """Rest-to-rest move 0 -> target, ``s = 10u^3 - 15u^4 + 6u^5`` (as motion.Steps), then hold."""

    def ref(t: float):
        u = min(max(t / duration, 0.0), 1.0)
        s = 10 * u**3 - 15 * u**4 + 6 * u**5
        ds = (30 * u**2 - 60 * u**3 + 30 * u**4) / duration
        dds = (60 * u - 180 * u**2 + 120 * u**3) / duration**2
        return target * s, target * ds, target * dds

    return ref


def test_held_servo_settles_and_stays(table: Turntable) -> None:
    # A shaped move (peak 94 deg/s, 577 deg/s^2: inside the servo limits) to 25 / -12 deg, then 9.5 s hold.
    target = np.array([25.0, -12.0]) * DEG
    t, q, ref = _simulate(table, _quintic_move(target, 0.5), 10.0)
    assert np.all(np.isfinite(q))
    assert np.abs(q - ref).max() / DEG < 0.01  # tracks the move itself (5e-3 deg, see next test)
    err = np.abs(q - target) / DEG
    assert err[t >= 0.55].max() < 1e-3  # deg, from 50 ms after the end of the move to 10 s
    assert err[t > 2.0].max() < 1e-9  # and stays there (the platform is mass balanced)


def test_exact_control_removes_discretisation_lag(table: Turntable) -> None:
    move = _quintic_move(np.array([25.0, 0.0]) * DEG, 0.5)
    _, q_plain, ref = _simulate(table, move, 0.6)
    _, q_exact, _ = _simulate(table, move, 0.6, exact=True)
    plain, exact = np.abs(q_plain - ref)[:, 0].max() / DEG, np.abs(q_exact - ref)[:, 0].max() / DEG
    assert 2e-3 < plain < 1e-2  # 5e-3 deg
    assert exact < 5e-5  # 2.7e-5 deg: what is left is the pitch axis' coupling, not the discretisation
    spec = table.joints["main"]
    assert spec.timestep == table.model.opt.timestep
    u = spec.control(0.1, 0.2, 0.3)
    d = spec.kv + spec.damping
    # Explicit Euler: the velocity terms act on v_k = r' - (dt/2) r'', an inertia of -dt d / 2.
    assert spec.step_inertia == pytest.approx(-0.5e-3 * d, rel=1e-12)
    assert u == pytest.approx(0.1 + d / spec.kp * 0.2 + (spec.inertia - 0.5e-3 * d) / spec.kp * 0.3)
    # The sign is the derivation's: without the term, or with the implicit integrators' +dt d / 2,
    # the move lags by 4.6e-3 and 9.1e-3 deg.
    for wrong in (0.0, 0.5e-3 * d):
        joints = {
            k: dataclasses.replace(j, step_inertia=wrong * j.kv / spec.kv) for k, j in table.joints.items()
        }
        _, q_wrong, _ = _simulate(dataclasses.replace(table, joints=joints), move, 0.6, exact=True)
        assert np.abs(q_wrong - ref)[:, 0].max() / DEG > 100 * exact


def test_unshaped_step_is_stable(table: Turntable) -> None:
    # A raw 10 deg step saturates the torque limits (the PD servo knows nothing of them) and overshoots,
    # but it is stable and settles quickly.
    target = np.array([10.0, 10.0]) * DEG
    t, q, _ = _simulate(table, lambda t: (target, np.zeros(2), np.zeros(2)), 10.0)
    err = np.abs(q - target) / DEG
    assert err[t > 0.3].max() < 1e-3
    assert err[t > 2.0].max() < 1e-9
    overshoot = (np.abs(q).max(axis=0) - np.abs(target)) / DEG
    assert overshoot[0] < 3.0 and overshoot[1] < 0.01


def test_sine_with_feedforward_tracks(table: Turntable) -> None:
    # Paper swing: +-20 deg, 5 deg/s peak rate on main (omega = 0.25 rad/s); a smaller swing on pitch.
    amp, rate = 20.0 * DEG, 5.0 * DEG
    w = rate / amp
    gain = np.array([1.0, 0.5])

    def swing(t: float):
        return (
            gain * amp * np.sin(w * t),
            gain * amp * w * np.cos(w * t),
            -gain * amp * w * w * np.sin(w * t),
        )

    t, q, ref = _simulate(table, swing, 8.0)
    err = np.abs(q - ref) / DEG
    assert err.max() < 1e-3  # deg; the requirement is 0.01 deg


def test_constant_rate_tracks(table: Turntable) -> None:
    rate = np.array([100.0, 0.0]) * DEG  # continuous rotation of the main axis
    t, q, ref = _simulate(table, lambda t: (rate * t, rate, np.zeros(2)), 4.0)
    err = np.abs(q - ref) / DEG
    # Lag from joint damping, not cancelled by the feed-forward: damping * rate / kp.
    lag = table.joints["main"].damping * rate[0] / table.joints["main"].kp / DEG
    assert err[:, 0].max() < 1.1 * lag
    assert lag < 2e-3
    # Pitch held at 0 feels the centrifugal torque on the IMU's 50 g (products of inertia): 6e-5 deg.
    assert err[:, 1].max() < 1e-4


# ----------------------------------------------------------------------------------------- render


def test_readme_and_picture_shipped() -> None:
    readme = (models_dir() / "README.md").read_text()
    assert "python -m testbench.simulation.render_model --out models/turntable.png" in readme
    assert (models_dir() / "turntable.png").stat().st_size > 10_000
    assert mujoco.MjModel.from_xml_path(str(models_dir() / "scene.xml")).nbody == 5


@pytest.mark.skipif(
    ctypes.util.find_library("OSMesa") is None, reason="libOSMesa not installed (apt libosmesa6)"
)
def test_render(tmp_path: Path) -> None:
    out = tmp_path / "pic.png"
    env = dict(os.environ, MUJOCO_GL="osmesa", PYOPENGL_PLATFORM="osmesa")
    cmd = [
        sys.executable,
        "-m",
        "testbench.simulation.render_model",
        "--out",
        str(out),
        *"--width 320 --height 240".split(),
    ]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    import matplotlib.pyplot as plt

    img = plt.imread(out)
    assert img.shape[:2] == (240, 320)
    assert img[..., :3].std() > 0.05  # not a blank frame
