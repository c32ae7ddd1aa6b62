"""The simulation runner: motion profile -> MuJoCo rollout -> truth and ideal sensors -> IMU model.

Timing contract
---------------
Physics runs at ``physics_rate_hz`` with ``mujoco.rollout``. MuJoCo evaluates sensors inside
``mj_step`` *before* integrating, so after step ``i`` the returned ``sensordata`` describes the state
at ``t_i = i / physics_rate`` (the state before that step), while the returned state is the one at
``t_{i+1}``. The runner therefore takes every truth quantity -- site quaternion (``framequat``), body
rate (``gyro``), specific force (``accelerometer``), joint angles and rates -- from the *same*
``sensordata`` row, so truth and ideal sensors belong to one instant by construction
(``tests/test_sim.py`` pins this against ``mj_forward`` on the returned states).

Servo commands
--------------
The actuators are position servos with velocity feedback, ``tau = kp (u - q) - kv qdot``. Sending
``u = q_ref + ((kv + c)/kp) qdot_ref + ((I + dt (kv + c)/2)/kp) qddot_ref`` (``JointSpec.control``:
velocity, damping and inertia feed-forward) turns that into PD tracking, so a moving reference is
followed without the ``kv qdot / kp`` lag. Whatever the servo then does is the truth: the recording
keeps both what the table did and the reference.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import mujoco.rollout
import numpy as np
from numpy.typing import NDArray

from testbench.config import ExperimentConfig
from testbench.imu import simulate_imu
from testbench.model import Turntable, load_turntable
from testbench.motion import JointLimits, check_feasible
from testbench.recording import JOINTS, Recording

FloatArray = NDArray[np.float64]

#: Physics steps per ``mujoco.rollout`` call (bounded memory per call, progress granularity).
ROLLOUT_CHUNK = 50_000

#: Named random streams spawned from the config seed, in a fixed order.
SEED_STREAMS = ("imu", "rwrls", "spare1", "spare2")


def rng_for(seed: int, stream: str) -> np.random.Generator:
    """The generator of one named stream of a run (independent streams from one seed)."""
    children = np.random.SeedSequence(seed).spawn(len(SEED_STREAMS))
    return np.random.default_rng(children[SEED_STREAMS.index(stream)])


@dataclass
class PhysicsTrace:
    """Truth and ideal sensors at the physics rate (one row per physics instant ``i / rate``)."""

    time: FloatArray  # (M,)
    quaternion: FloatArray  # (M, 4) q_b^n of the IMU site
    body_rate: FloatArray  # (M, 3) ideal gyro
    specific_force: FloatArray  # (M, 3) ideal accelerometer
    joint_angle: FloatArray  # (M, 2)
    joint_rate: FloatArray  # (M, 2)
    reference: FloatArray  # (M, 2)


def joint_limits(table: Turntable) -> dict[str, JointLimits]:
    """Range, rate and acceleration limits of each axis, from the MJCF."""
    return {
        name: JointLimits(name, spec.range_rad, spec.max_rate_rad_s, spec.max_accel_rad_s2)
        for name, spec in table.joints.items()
    }


def reference_trajectory(
    config: ExperimentConfig, table: Turntable, n_physics: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Sample every joint's profile on the physics grid and check it is feasible.

    Returns
    -------
    t : (M,) times (s); angle, rate, accel : (M, 2) reference per joint (columns ``JOINTS``).
    """
    t = np.arange(n_physics, dtype=np.float64) / config.physics_rate_hz
    limits = joint_limits(table)
    cols = []
    for j in JOINTS:
        q, qd, qdd = config.motion[j].evaluate(t)
        check_feasible(limits[j], q, qd, qdd, f"motion.{j}")
        cols.append((q, qd, qdd))
    angle, rate, accel = (np.stack([c[k] for c in cols], axis=1) for k in range(3))
    return t, angle, rate, accel


def servo_controls(table: Turntable, angle: FloatArray, rate: FloatArray, accel: FloatArray) -> FloatArray:
    """Actuator controls per joint: the feed-forward servo command of :meth:`JointSpec.control`."""
    return np.stack(
        [table.joints[j].control(angle[:, k], rate[:, k], accel[:, k]) for k, j in enumerate(JOINTS)], axis=1
    )


def run_physics(
    table: Turntable,
    angle: FloatArray,
    rate: FloatArray,
    accel: FloatArray,
    progress: Callable[[int, int], None] | None = None,
) -> PhysicsTrace:
    """Roll the turntable out under the reference and return truth at every physics instant.

    The initial joint state is the reference's angle and rate at t = 0. Rollout runs in chunks of
    :data:`ROLLOUT_CHUNK` steps, each starting from the full physics state the previous one ended in.
    """
    model = table.model
    data = mujoco.MjData(model)
    n = angle.shape[0]
    qadr = [model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS]
    vadr = [model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in JOINTS]
    data.qpos[qadr] = angle[0]
    data.qvel[vadr] = rate[0]
    mujoco.mj_forward(model, data)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)

    ctrl_all = servo_controls(table, angle, rate, accel)
    actuator_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, j) for j in JOINTS]
    control = np.zeros((n, model.nu))
    control[:, actuator_ids] = ctrl_all
    sensordata = np.empty((n, model.nsensordata))
    for start in range(0, n, ROLLOUT_CHUNK):
        stop = min(start + ROLLOUT_CHUNK, n)
        st, sd = mujoco.rollout.rollout(model, data, state, control[None, start:stop])
        sensordata[start:stop] = sd[0]
        state = st[0, -1]
        if progress is not None:
            progress(stop, n)

    s = table.sensor_slices
    joint_angle = np.stack([sensordata[:, s[f"{j}_pos"]][:, 0] for j in JOINTS], axis=1)
    joint_rate = np.stack([sensordata[:, s[f"{j}_vel"]][:, 0] for j in JOINTS], axis=1)
    return PhysicsTrace(
        time=np.arange(n, dtype=np.float64) * model.opt.timestep,
        quaternion=np.ascontiguousarray(sensordata[:, s["imu_quat"]]),
        body_rate=np.ascontiguousarray(sensordata[:, s["imu_gyro"]]),
        specific_force=np.ascontiguousarray(sensordata[:, s["imu_accel"]]),
        joint_angle=joint_angle,
        joint_rate=joint_rate,
        reference=angle,
    )


def load_model_for(config: ExperimentConfig) -> Turntable:
    """The turntable of ``config`` at its physics rate and gravity."""
    table = load_turntable(config.model_path, timestep=1.0 / config.physics_rate_hz)
    table.model.opt.gravity[:] = (0.0, 0.0, -config.gravity)
    return table


def run_metadata(config: ExperimentConfig) -> dict[str, str]:
    """What a recording carries to re-create itself: effective config, seed, versions."""
    import mcap
    import scipy

    import testbench

    return {
        "experiment": config.name,
        "description": config.description,
        "seed": str(config.seed),
        "config_json": config.to_json(),
        "imu_preset": config.imu.name,
        "duration_s": repr(config.duration_s),
        "physics_rate_hz": repr(config.physics_rate_hz),
        "output_rate_hz": repr(config.output_rate_hz),
        "versions": json.dumps(
            {
                "testbench": testbench.__version__,
                "mujoco": mujoco.__version__,
                "numpy": np.__version__,
                "scipy": scipy.__version__,
                "mcap": getattr(mcap, "__version__", "unknown"),
                "python": platform.python_version(),
            },
            sort_keys=True,
        ),
    }


def run_attachments(config: ExperimentConfig, table: Turntable) -> dict[str, bytes]:
    """Files a recording carries: the MJCF, the effective config (JSON) and the TOML as written."""
    files = {
        table.path.name: table.xml.encode("utf-8"),
        "config.json": config.to_json().encode("utf-8"),
    }
    if config.source_text:
        files[f"{config.name}.toml"] = config.source_text.encode("utf-8")
    return files


def simulate(
    config: ExperimentConfig,
    *,
    table: Turntable | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Recording:
    """Run one experiment's simulation and IMU model; return truth and measurements at the output rate.

    Parameters
    ----------
    config : ExperimentConfig
        The validated experiment.
    table : Turntable, optional
        A pre-loaded model (else loaded from ``config.model_path``).
    progress : callable, optional
        Called as ``progress(done_steps, total_steps)`` after each rollout chunk.
    """
    if table is None:
        table = load_model_for(config)
    dec = config.decimation
    n_out = config.n_output
    n_physics = (n_out - 1) * dec + 1
    _, angle, rate, accel = reference_trajectory(config, table, n_physics)
    trace = run_physics(table, angle, rate, accel, progress)
    imu = simulate_imu(
        config.imu,
        trace.body_rate,
        trace.specific_force,
        config.physics_rate_hz,
        rng_for(config.seed, "imu"),
        quaternion=trace.quaternion,
    )
    idx = imu.sample_index
    time_ns = np.round(idx.astype(np.float64) * (1e9 / config.physics_rate_hz)).astype(np.int64)
    return Recording(
        time_ns=time_ns,
        quaternion=trace.quaternion[idx],
        body_rate=trace.body_rate[idx],
        specific_force=trace.specific_force[idx],
        joint_angle=trace.joint_angle[idx],
        joint_rate=trace.joint_rate[idx],
        joint_reference=trace.reference[idx],
        gyro=imu.gyro,
        accel=imu.accel,
        metadata=run_metadata(config),
        attachments=run_attachments(config, table),
    )
