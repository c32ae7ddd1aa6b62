"""A driven, compliant IMU mount: vibration and shocks that the MuJoCo model itself produces.

``[mounting.shaker]`` (``experiments/README.md``) puts the IMU body on a slide joint ``shaker`` along
``axis`` (platform frame, default the table top's normal z) with a spring and a damper -- a compliant
mount of natural frequency ``f0`` and damping ratio ``zeta`` for the IMU's mass ``m``
(``k = m (2 pi f0)^2``, ``c = 2 zeta sqrt(k m)``, MJCF joint ``stiffness`` and ``damping``) -- and a
force actuator ``shaker`` (an electrodynamic exciter, ``<motor>``, clamped at ``force_limit_n``) between
platform and IMU. The runner sends the actuator the force :meth:`ShakerMount.force` at each physics step;
MuJoCo integrates the mount, and the truth (orientation and the specific force at site ``imu``) is what
its sensors read on the simulated body. Nothing is added to the accelerometer afterwards.

Drive signal
------------
Vibration is commanded as a mount displacement ``x(t)`` with analytic derivatives and turned into force
by the mount's own inverse dynamics ``F = m x'' + c x' + k x``, with the discrete step's half-step
correction of the damper (``m - dt c / 2`` for the MJCF's explicit Euler step: :meth:`ShakerMount.force`)
(open loop: the turntable's motion, gravity
along the axis -- a static sag ``g / (2 pi f0)^2`` -- and the shocks' ringing come on top, as on a real
mount). Each vibration excitation is faded in and out over ``ramp_s`` by a raised-cosine window.

``sweep``
    Logarithmic sine sweep from ``f_start_hz`` to ``f_stop_hz`` between ``start_s`` and ``stop_s`` with
    constant acceleration amplitude ``accel_g``: ``phi = w0 (exp(k tau) - 1)/k``, ``w = w0 exp(k tau)``,
    ``x = -(A / w^2) sin(phi)`` (so ``x'' = A sin(phi)`` up to terms in ``k/w``).
``random``
    Band-limited random vibration with a flat acceleration spectral density over ``band_hz``: ``lines``
    sines equally spaced in the band, each of amplitude ``rms_g g sqrt(2/lines)`` (total RMS ``rms_g``),
    phases uniform from the excitation's own ``seed`` (a physics parameter: the run seed draws only the IMU
    errors, so every seed of a sweep shares one physics).
``shock``
    Half-sine force pulses ``F = m A sin(pi (t - t_i)/T)`` for ``t_i <= t < t_i + T`` (``peak_g``,
    ``duration_s``, at ``times_s``): a blow on the mount, which then rings down at ``f0`` -- the classical
    half-sine shock of MIL-STD-810 method 516 as a force.

Integration: the MJCF's explicit Euler step (``models/turntable.xml``) advances the mount with exactly the
acceleration its accelerometer reads, so the sensed vibration is the simulated one (under ``implicitfast``
it read ``2 zeta w0 dt`` = 1.6 % high for the 25 Hz, zeta 0.05 mount). Stability of the explicit step needs
``(w0 dt)^2 + 4 zeta w0 dt < 4`` (and ``2 zeta w0 dt < 2``); the loader refuses a mount or timestep outside
it. The shipped 25 Hz mount at 1 kHz: ``w0 dt = 0.157``, ``2 zeta w0 dt = 0.016``.

Accelerations in these keys are in units of standard gravity (``filters.conventions.STANDARD_GRAVITY``).
The ``/tf`` tree and the scene show the mount at rest (its displacement is a fraction of a millimetre).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from filters.conventions import STANDARD_GRAVITY
from testbench.core.errors import ConfigError
from testbench.core.validate import REQUIRED, integer, number, string, take_keys

FloatArray = NDArray[np.float64]
Triple = tuple[FloatArray, FloatArray, FloatArray]

#: Names of the slide joint and the actuator the shaker adds to the model.
SHAKER_JOINT = "shaker"
SHAKER_ACTUATOR = "shaker"

EXCITATION_KINDS = ("sweep", "random", "shock")


def _window(t: FloatArray, start: float, stop: float, ramp: float) -> Triple:
    """Raised-cosine fade-in/out over ``ramp`` at both ends of ``[start, stop]`` and its derivatives."""
    w = np.zeros_like(t)
    wd = np.zeros_like(t)
    wdd = np.zeros_like(t)
    inside = (t >= start) & (t < stop)
    w[inside] = 1.0
    if ramp > 0.0:
        for edge, sgn in ((start, 1.0), (stop, -1.0)):
            u = sgn * (t - edge) / ramp  # 0 at the edge, 1 a ramp inside
            m = inside & (u < 1.0)
            a = np.pi * u[m]
            w[m] = 0.5 * (1.0 - np.cos(a))
            wd[m] = sgn * 0.5 * np.pi / ramp * np.sin(a)
            wdd[m] = 0.5 * (np.pi / ramp) ** 2 * np.cos(a)
    return w, wd, wdd


@dataclass(frozen=True)
class Sweep:
    """Logarithmic sine sweep of constant acceleration amplitude (m/s^2)."""

    start_s: float
    stop_s: float
    f_start_hz: float
    f_stop_hz: float
    accel: float
    ramp_s: float

    def displacement(self, t: FloatArray) -> Triple:
        tau = np.clip(t - self.start_s, 0.0, self.stop_s - self.start_s)
        w0 = 2.0 * np.pi * self.f_start_hz
        k = np.log(self.f_stop_hz / self.f_start_hz) / (self.stop_s - self.start_s)
        w = w0 * np.exp(k * tau)
        phi = w0 * tau if k == 0.0 else w0 * np.expm1(k * tau) / k
        s, c = np.sin(phi), np.cos(phi)
        b = -self.accel / (w * w)
        bd, bdd = -2.0 * k * b, 4.0 * k * k * b
        x = b * s
        xd = bd * s + b * w * c
        xdd = bdd * s + 2.0 * bd * w * c + b * k * w * c - b * w * w * s
        return _windowed((x, xd, xdd), _window(t, self.start_s, self.stop_s, self.ramp_s))


@dataclass(frozen=True)
class RandomVibration:
    """Band-limited random vibration: equal-amplitude sines with seeded phases (flat acceleration PSD)."""

    start_s: float
    stop_s: float
    band_hz: tuple[float, float]
    rms: float
    lines: int
    seed: int
    ramp_s: float

    def displacement(self, t: FloatArray) -> Triple:
        f = np.linspace(self.band_hz[0], self.band_hz[1], self.lines)
        phase = np.random.default_rng(self.seed).uniform(0.0, 2.0 * np.pi, self.lines)
        amp = self.rms * np.sqrt(2.0 / self.lines)
        x, xd, xdd = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        for fi, pi in zip(f, phase, strict=True):
            w = 2.0 * np.pi * fi
            arg = w * t + pi
            s, c = np.sin(arg), np.cos(arg)
            x -= amp / (w * w) * s
            xd -= amp / w * c
            xdd += amp * s
        return _windowed((x, xd, xdd), _window(t, self.start_s, self.stop_s, self.ramp_s))


@dataclass(frozen=True)
class Shocks:
    """Half-sine force pulses (peak acceleration ``peak`` m/s^2 of the free mass, ``duration_s`` long)."""

    times_s: tuple[float, ...]
    peak: float
    duration_s: float

    def pulse(self, t: FloatArray) -> FloatArray:
        out = np.zeros_like(t)
        for t0 in self.times_s:
            m = (t >= t0) & (t < t0 + self.duration_s)
            out[m] += self.peak * np.sin(np.pi * (t[m] - t0) / self.duration_s)
        return out


def _windowed(sig: Triple, win: Triple) -> Triple:
    (x, xd, xdd), (w, wd, wdd) = sig, win
    return w * x, wd * x + w * xd, wdd * x + 2.0 * wd * xd + w * xdd


@dataclass(frozen=True)
class ShakerMount:
    """The compliant mount and its drive (see the module docstring)."""

    natural_frequency_hz: float
    damping_ratio: float
    force_limit_n: float
    axis: tuple[float, float, float]
    excitations: tuple[Any, ...]
    mass: float = 0.0  # the IMU body's mass, set by :meth:`apply`
    #: Discretisation mass (kg) added to ``mass`` in :meth:`force`, set by the model loader for its
    #: integrator and timestep: ``-dt c / 2`` for the shipped explicit Euler step (the damper acts on the
    #: start-of-step velocity, half a step behind the command; ``testbench.simulation.model.step_inertia``).
    step_mass: float = 0.0

    @property
    def stiffness(self) -> float:
        """``k = m (2 pi f0)^2`` (N/m)."""
        return self.mass * (2.0 * np.pi * self.natural_frequency_hz) ** 2

    @property
    def damping(self) -> float:
        """``c = 2 zeta sqrt(k m)`` (N s/m)."""
        return 2.0 * self.damping_ratio * np.sqrt(self.stiffness * self.mass)

    def command(self, t: FloatArray) -> Triple:
        """Commanded mount displacement (m) and its two derivatives, summed over the vibrations."""
        t = np.asarray(t, dtype=np.float64)
        x, xd, xdd = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
        for e in self.excitations:
            if not isinstance(e, Shocks):
                a, b, c = e.displacement(t)
                x, xd, xdd = x + a, xd + b, xdd + c
        return x, xd, xdd

    def force(self, t: FloatArray) -> FloatArray:
        """Actuator force (N) at times ``t``: inverse mount dynamics of :meth:`command` plus the shocks.

        ``F = (m + step_mass) x'' + c x' + k x``: with ``step_mass = -dt c / 2`` the discrete mount follows
        ``x(t_k)`` to second order in ``dt`` (the derivation of ``JointSpec.control``).
        """
        t = np.asarray(t, dtype=np.float64)
        x, xd, xdd = self.command(t)
        f = (self.mass + self.step_mass) * xdd + self.damping * xd + self.stiffness * x
        for e in self.excitations:
            if isinstance(e, Shocks):
                f = f + self.mass * e.pulse(t)
        return f

    def apply(self, spec: mujoco.MjSpec, imu: Any, q_imu: FloatArray) -> ShakerMount:
        """Add the slide joint, its spring-damper and the force actuator to ``spec`` (IMU body ``imu``).

        Returns this mount bound to the IMU body's mass (what the runner drives).
        """
        self = replace(self, mass=float(imu.mass))
        axis_platform = np.asarray(self.axis, dtype=np.float64)
        axis_body = np.zeros(3)
        q_inv = np.zeros(4)
        mujoco.mju_negQuat(q_inv, np.asarray(q_imu, dtype=np.float64))
        mujoco.mju_rotVecQuat(axis_body, axis_platform, q_inv)
        joint = imu.add_joint()
        joint.name = SHAKER_JOINT
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = axis_body
        joint.stiffness = [self.stiffness, 0.0, 0.0]  # MuJoCo 4: linear term first
        joint.damping = [self.damping, 0.0, 0.0]
        joint.limited = False
        act = spec.add_actuator()
        act.name = SHAKER_ACTUATOR
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.target = SHAKER_JOINT
        act.set_to_motor()
        act.forcelimited = True
        act.forcerange = [-self.force_limit_n, self.force_limit_n]
        act.ctrllimited = False
        for key in spec.keys:  # the home pose gains the mount at rest and the actuator at 0
            key.qpos = [*key.qpos, 0.0]
            key.qvel = [*key.qvel, 0.0]
            key.ctrl = [*key.ctrl, 0.0]
        return self


def _times(value: Any, path: str) -> tuple[float, ...]:
    if not isinstance(value, list) or not value:
        raise ConfigError(path, "expected a non-empty list of times (s)")
    return tuple(number(v, f"{path}[{i}]", nonnegative=True) for i, v in enumerate(value))


def _window_keys(v: Mapping[str, Any], path: str) -> tuple[float, float, float]:
    start = number(v["start_s"], f"{path}.start_s", nonnegative=True)
    stop = number(v["stop_s"], f"{path}.stop_s", positive=True)
    if stop <= start:
        raise ConfigError(f"{path}.stop_s", f"must be after start_s = {start:g}")
    ramp = number(v["ramp_s"], f"{path}.ramp_s", nonnegative=True)
    if 2.0 * ramp > stop - start:
        raise ConfigError(f"{path}.ramp_s", "fade-in and fade-out do not fit between start_s and stop_s")
    return start, stop, ramp


def excitation_from_config(table: Mapping[str, Any], path: str) -> Any:
    """One ``[[mounting.shaker.excitation]]`` table."""
    if not isinstance(table, Mapping):
        raise ConfigError(path, "expected a table")
    kind = string(table.get("kind", ""), f"{path}.kind")
    rest = {k: v for k, v in table.items() if k != "kind"}
    g = STANDARD_GRAVITY
    if kind == "sweep":
        v = take_keys(
            rest,
            {
                "start_s": REQUIRED,
                "stop_s": REQUIRED,
                "f_start_hz": REQUIRED,
                "f_stop_hz": REQUIRED,
                "accel_g": REQUIRED,
                "ramp_s": 0.5,
            },
            path,
        )
        start, stop, ramp = _window_keys(v, path)
        return Sweep(
            start,
            stop,
            number(v["f_start_hz"], f"{path}.f_start_hz", positive=True),
            number(v["f_stop_hz"], f"{path}.f_stop_hz", positive=True),
            g * number(v["accel_g"], f"{path}.accel_g", nonnegative=True),
            ramp,
        )
    if kind == "random":
        v = take_keys(
            rest,
            {
                "start_s": REQUIRED,
                "stop_s": REQUIRED,
                "band_hz": REQUIRED,
                "rms_g": REQUIRED,
                "lines": 64,
                "seed": 0,
                "ramp_s": 0.5,
            },
            path,
        )
        start, stop, ramp = _window_keys(v, path)
        band = v["band_hz"]
        if not isinstance(band, list) or len(band) != 2:
            raise ConfigError(f"{path}.band_hz", "expected [low, high] in Hz")
        lo, hi = (number(b, f"{path}.band_hz[{i}]", positive=True) for i, b in enumerate(band))
        if hi <= lo:
            raise ConfigError(f"{path}.band_hz", "high must exceed low")
        lines = integer(v["lines"], f"{path}.lines")
        if not 1 <= lines <= 1024:
            raise ConfigError(f"{path}.lines", "expected 1 to 1024 lines")
        return RandomVibration(
            start,
            stop,
            (lo, hi),
            g * number(v["rms_g"], f"{path}.rms_g", nonnegative=True),
            lines,
            integer(v["seed"], f"{path}.seed", nonnegative=True),
            ramp,
        )
    if kind == "shock":
        v = take_keys(rest, {"times_s": REQUIRED, "peak_g": REQUIRED, "duration_s": 0.006}, path)
        return Shocks(
            _times(v["times_s"], f"{path}.times_s"),
            g * number(v["peak_g"], f"{path}.peak_g", nonnegative=True),
            number(v["duration_s"], f"{path}.duration_s", positive=True),
        )
    raise ConfigError(f"{path}.kind", f"unknown excitation {kind!r} (known: {', '.join(EXCITATION_KINDS)})")


#: A shock pulse spans at least this many physics steps (a shorter half-sine is not simulated).
MIN_PULSE_STEPS = 4


def check_nyquist(mount: ShakerMount, physics_rate_hz: float, path: str = "mounting.shaker") -> None:
    """Refuse a drive the physics cannot represent (exit 2 naming the key): a sweep or random band
    reaching above the physics Nyquist frequency (``physics_rate_hz / 2``, where it would alias), a
    mount natural frequency above it, or a shock pulse shorter than :data:`MIN_PULSE_STEPS` steps."""
    nyquist = physics_rate_hz / 2.0
    where = f"(the physics Nyquist frequency at simulation.physics_rate_hz = {physics_rate_hz:g} Hz)"
    if mount.natural_frequency_hz > nyquist:
        raise ConfigError(
            f"{path}.natural_frequency_hz",
            f"{mount.natural_frequency_hz:g} Hz is above {nyquist:g} Hz {where}",
        )
    for i, e in enumerate(mount.excitations):
        key = f"{path}.excitation[{i}]"
        if isinstance(e, Sweep) and max(e.f_start_hz, e.f_stop_hz) > nyquist:
            top = max(e.f_start_hz, e.f_stop_hz)
            raise ConfigError(
                f"{key}.f_stop_hz", f"a drive up to {top:g} Hz aliases above {nyquist:g} Hz {where}"
            )
        if isinstance(e, RandomVibration) and e.band_hz[1] > nyquist:
            raise ConfigError(
                f"{key}.band_hz", f"a band up to {e.band_hz[1]:g} Hz aliases above {nyquist:g} Hz {where}"
            )
        if isinstance(e, Shocks) and e.duration_s * physics_rate_hz < MIN_PULSE_STEPS:
            raise ConfigError(
                f"{key}.duration_s",
                f"a {e.duration_s:g} s pulse spans fewer than {MIN_PULSE_STEPS} physics steps "
                f"at {physics_rate_hz:g} Hz",
            )


def shaker_from_config(table: Mapping[str, Any], path: str = "mounting.shaker") -> ShakerMount:
    """Parse a ``[mounting.shaker]`` table."""
    v = take_keys(
        table,
        {
            "natural_frequency_hz": 30.0,
            "damping_ratio": 0.1,
            "force_limit_n": 20.0,
            "axis": [0.0, 0.0, 1.0],
            "excitation": [],
        },
        path,
    )
    axis = v["axis"]
    if not isinstance(axis, list) or len(axis) != 3:
        raise ConfigError(f"{path}.axis", "expected [x, y, z] in the platform frame")
    a = np.array([number(x, f"{path}.axis[{i}]") for i, x in enumerate(axis)])
    if np.linalg.norm(a) < 1e-9:
        raise ConfigError(f"{path}.axis", "must not be zero")
    a = a / np.linalg.norm(a)
    exc: Sequence[Any] = v["excitation"]
    if not isinstance(exc, list):
        raise ConfigError(f"{path}.excitation", "expected an array of tables ([[...excitation]])")
    return ShakerMount(
        natural_frequency_hz=number(v["natural_frequency_hz"], f"{path}.natural_frequency_hz", positive=True),
        damping_ratio=number(v["damping_ratio"], f"{path}.damping_ratio", positive=True),
        force_limit_n=number(v["force_limit_n"], f"{path}.force_limit_n", positive=True),
        axis=(float(a[0]), float(a[1]), float(a[2])),
        excitations=tuple(excitation_from_config(e, f"{path}.excitation[{i}]") for i, e in enumerate(exc)),
    )
