"""Scripted turntable motion: one reference profile per axis, as analytic angle, rate and acceleration.

Every profile is a small frozen dataclass with ``evaluate(t) -> (angle, rate, accel)`` (rad, rad/s,
rad/s^2) over an array of times. The runner samples it on the physics grid, checks it against the
joint range and the servo's rate and acceleration limits (:func:`check_feasible`) and turns it into
actuator controls.

Reading of the paper's swing (section 5.2, "amplitude 20 deg, swing speed 5 deg/s")
------------------------------------------------------------------------------------
The paper gives an amplitude and a "swing speed" but no waveform. We read it as a sinusoid of
amplitude A = 20 deg whose *peak* rate is 5 deg/s: ``angle = A sin(omega t)``, ``omega = 5/20 rad/s``
(period 25.1 s). The constant-rate alternative (``shape = "constant-rate"``) moves at 5 deg/s between
the turning points and reverses with a bounded acceleration, peaking at exactly +-A.

Every profile starts in motion where its reference is moving at t = 0: the runner sets the initial
joint state to the reference's angle and rate, as if the table had been running before the recording
started, so no profile begins with an impossible velocity jump.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from testbench.core.errors import ConfigError, ProfileError
from testbench.core.validate import REQUIRED, number, string, take_keys
from testbench.simulation.motion_profiles import rate_steps_from_config

FloatArray = NDArray[np.float64]
Evaluation = tuple[FloatArray, FloatArray, FloatArray]


class Profile(Protocol):
    """A reference trajectory of one joint."""

    def evaluate(self, t: FloatArray) -> Evaluation:
        """Angle (rad), rate (rad/s) and acceleration (rad/s^2) at times ``t`` (s)."""
        ...


def _const(t: FloatArray, value: float) -> FloatArray:
    return np.full(np.shape(t), value, dtype=np.float64)


@dataclass(frozen=True)
class Static:
    """Hold one angle."""

    angle: float = 0.0

    def evaluate(self, t: FloatArray) -> Evaluation:
        return _const(t, self.angle), _const(t, 0.0), _const(t, 0.0)


@dataclass(frozen=True)
class Sine:
    """``angle = center + amplitude sin(2 pi f t + phase)``."""

    amplitude: float
    frequency_hz: float
    center: float = 0.0
    phase: float = 0.0

    def evaluate(self, t: FloatArray) -> Evaluation:
        w = 2.0 * np.pi * self.frequency_hz
        arg = w * np.asarray(t, dtype=np.float64) + self.phase
        s, c = np.sin(arg), np.cos(arg)
        return self.center + self.amplitude * s, self.amplitude * w * c, -self.amplitude * w * w * s


def sine_swing(amplitude: float, peak_rate: float, center: float = 0.0) -> Sine:
    """The paper's swing read as a sinusoid: amplitude ``A``, peak rate ``r`` gives ``omega = r / A``."""
    with np.errstate(all="ignore"):  # a non-finite frequency is refused by check_resolution
        frequency = peak_rate / amplitude / (2.0 * np.pi)
    return Sine(amplitude=amplitude, frequency_hz=float(frequency), center=center)


@dataclass(frozen=True)
class ConstantRateSwing:
    """Swing between ``center +- amplitude`` at constant ``rate``, reversing with acceleration ``accel``.

    One reversal decelerates from ``+rate`` to ``-rate`` at ``-accel`` (time ``2 rate/accel``); it
    travels ``rate^2 / (2 accel)`` beyond the end of the constant-rate segment, so that segment ends
    at ``amplitude - rate^2/(2 accel)`` and the turning points are exactly ``+-amplitude``. At
    ``t = 0`` the table is at ``center`` moving at ``+rate``.
    """

    amplitude: float
    rate: float
    accel: float
    center: float = 0.0

    def __post_init__(self) -> None:
        if self.rate**2 / (2.0 * self.accel) > self.amplitude:
            raise ValueError("reversal distance rate^2/(2 accel) exceeds the amplitude")

    def evaluate(self, t: FloatArray) -> Evaluation:
        t = np.asarray(t, dtype=np.float64)
        a, r, acc = self.amplitude, self.rate, self.accel
        d_rev = r * r / (2.0 * acc)
        edge = a - d_rev  # end of the constant-rate segment
        t_lin = 2.0 * edge / r  # one constant segment from -edge to +edge
        t_rev = 2.0 * r / acc
        half = t_lin + t_rev
        # Phase measured from the instant the table passes -edge going up.
        tau = np.mod(t + edge / r, 2.0 * half)
        sign = np.where(tau < half, 1.0, -1.0)
        u = np.where(tau < half, tau, tau - half)
        # Within a half period: constant segment, then a reversal.
        in_lin = u < t_lin
        ur = u - t_lin
        angle = np.where(in_lin, -edge + r * u, edge + r * ur - 0.5 * acc * ur * ur)
        rate = np.where(in_lin, r, r - acc * ur)
        accel = np.where(in_lin, 0.0, -acc)
        return self.center + sign * angle, sign * rate, sign * accel


@dataclass(frozen=True)
class ConstantRate:
    """Rotate at a constant rate from ``start`` (already moving at t = 0)."""

    rate: float
    start: float = 0.0

    def evaluate(self, t: FloatArray) -> Evaluation:
        t = np.asarray(t, dtype=np.float64)
        return self.start + self.rate * t, _const(t, self.rate), _const(t, 0.0)


@dataclass(frozen=True)
class Steps:
    """Piecewise-constant angles with smooth transitions.

    ``angles[i]`` is reached at ``times[i]`` after a transition of ``transition_s`` that starts at
    ``times[i] - transition_s``; the transition is the quintic minimum-jerk blend
    ``s = 10u^3 - 15u^4 + 6u^5`` (zero rate and acceleration at both ends). Before the first step
    the table holds ``initial``.
    """

    times: tuple[float, ...]
    angles: tuple[float, ...]
    initial: float = 0.0
    transition_s: float = 0.5

    def evaluate(self, t: FloatArray) -> Evaluation:
        t = np.asarray(t, dtype=np.float64)
        angle = _const(t, self.initial)
        rate = _const(t, 0.0)
        accel = _const(t, 0.0)
        prev = self.initial
        T = self.transition_s
        for t_end, target in zip(self.times, self.angles, strict=True):
            u = np.clip((t - (t_end - T)) / T, 0.0, 1.0)
            moving = (u > 0.0) & (u < 1.0)
            d = target - prev
            s = u**3 * (10.0 - 15.0 * u + 6.0 * u * u)
            ds = 30.0 * u * u * (1.0 - u) ** 2 / T
            dds = 60.0 * u * (1.0 - 3.0 * u + 2.0 * u * u) / (T * T)
            after = t >= t_end - T
            angle = np.where(after, prev + d * s, angle)
            rate = np.where(moving, d * ds, np.where(after, 0.0, rate))
            accel = np.where(moving, d * dds, np.where(after, 0.0, accel))
            prev = target
        return angle, rate, accel


@dataclass(frozen=True)
class Tabulated:
    """Angles read from a table of (time, angle), interpolated by a C2 cubic spline.

    Rate and acceleration are the spline's derivatives. Before the first time and after the last
    the table holds the end angle (rate and acceleration zero there).
    """

    times: tuple[float, ...]
    angles: tuple[float, ...]

    def evaluate(self, t: FloatArray) -> Evaluation:
        from scipy.interpolate import CubicSpline  # here: scipy.interpolate imports scipy.optimize

        t = np.asarray(t, dtype=np.float64)
        tt = np.asarray(self.times)
        spline = CubicSpline(tt, np.asarray(self.angles), bc_type="clamped")
        inside = (t >= tt[0]) & (t <= tt[-1])
        tc = np.clip(t, tt[0], tt[-1])
        return (
            spline(tc),
            np.where(inside, spline(tc, 1), 0.0),
            np.where(inside, spline(tc, 2), 0.0),
        )


# --------------------------------------------------------------------------------------------------
# Building profiles from config tables


#: Largest CSV profile read (bytes).
MAX_CSV_BYTES = 64 << 20


def _read_csv_profile(file: Path, column: str, path: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    from testbench.core.errors import TestbenchError
    from testbench.core.outputs import read_bounded
    from testbench.core.validate import parse_number

    try:
        data = read_bounded(file, MAX_CSV_BYTES, "CSV")
    except TestbenchError as exc:
        raise ConfigError(f"{path}.file", str(exc)) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}.file", f"CSV {file.name!r} is not UTF-8 text (byte {exc.start})") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if len(lines) < 3:
        raise ConfigError(f"{path}.file", f"CSV {file.name!r} needs a header and at least two rows")
    header = [h.strip() for h in lines[0].split(",")]
    if "time_s" not in header or column not in header:
        raise ConfigError(
            f"{path}.column",
            f"CSV {file.name!r} must have columns 'time_s' and {column!r} (its header has {len(header)} "
            "fields, none of them both)"
            if "time_s" not in header and column not in header
            else f"CSV {file.name!r} must have columns 'time_s' and {column!r} "
            f"(missing: {'time_s' if 'time_s' not in header else column!r})",
        )
    it, ic = header.index("time_s"), header.index(column)
    times, angles = [], []
    for row_no, line in enumerate(lines[1:], start=2):
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != len(header):
            raise ConfigError(
                f"{path}.file", f"CSV {file.name!r} line {row_no}: expected {len(header)} fields"
            )
        try:  # strict syntax: Python's float() would read 1_0 as 10
            tv, av = parse_number(cells[it]), parse_number(cells[ic])
        except ValueError:
            raise ConfigError(f"{path}.file", f"CSV {file.name!r} line {row_no}: not a number") from None
        if not (np.isfinite(tv) and np.isfinite(av)):
            raise ConfigError(f"{path}.file", f"CSV {file.name!r} line {row_no}: NaN or infinite value")
        times.append(tv)
        angles.append(np.radians(av))
    if np.any(np.diff(times) <= 0.0):
        raise ConfigError(f"{path}.file", f"CSV {file.name!r}: time_s must increase strictly")
    return tuple(times), tuple(angles)


PROFILE_NAMES = ("static", "swing", "sine", "step", "rate", "csv", "rate_steps")


def check_resolution(profile: Profile, dt: float, path: str, keys: Sequence[str] = ()) -> None:
    """Refuse a profile that changes faster than the physics can follow: a step transition or a CSV
    time step shorter than one physics step ``dt`` (it would lag by its full height), or a reference
    that is not finite at t = 0 (named by the profile's keys)."""
    if isinstance(profile, Steps) and profile.transition_s < dt:
        raise ConfigError(
            f"{path}.transition_s",
            f"{profile.transition_s:g} s is shorter than one physics step ({dt:g} s)",
        )
    if isinstance(profile, Tabulated) and len(profile.times) > 1:
        step = float(np.min(np.diff(profile.times)))
        if step < dt:
            raise ConfigError(
                f"{path}.file", f"time step {step:.3g} s is shorter than one physics step ({dt:g} s)"
            )
    with np.errstate(all="ignore"):
        values = profile.evaluate(np.array([0.0, dt]))
    if not all(np.all(np.isfinite(v)) for v in values):
        named = [k for k in keys if k != "profile"]
        if not named and is_dataclass(profile):
            named = [f.name for f in fields(profile)]
        raise ProfileError(
            path,
            f"profile computes to NaN or infinity (a value of {', '.join(named) or 'its keys'} "
            "is too small or too large)",
        )


def profile_from_config(table: Mapping[str, Any], path: str, base_dir: Path | None = None) -> Profile:
    """Build the profile described by one ``[motion.<joint>]`` table.

    Parameters
    ----------
    table : mapping
        The TOML table; ``profile`` names the kind (see ``experiments/README.md`` for the keys).
    path : str
        Dotted key path of the table, used in error messages (``motion.main``).
    base_dir : Path, optional
        Directory that relative CSV paths are read from (the config file's directory).
    """
    if not isinstance(table, Mapping):
        raise ConfigError(path, "expected a table")
    kind = table.get("profile", "static")
    if kind not in PROFILE_NAMES:
        raise ConfigError(f"{path}.profile", f"unknown profile {kind!r} (known: {', '.join(PROFILE_NAMES)})")
    rest = {k: v for k, v in table.items() if k != "profile"}
    if kind == "rate_steps":  # rate steps and reversals (testbench/simulation/motion_profiles.py)
        return rate_steps_from_config(rest, path)
    if kind == "static":
        v = take_keys(rest, {"angle_deg": 0.0}, path)
        return Static(np.radians(number(v["angle_deg"], f"{path}.angle_deg")))
    if kind == "swing":
        v = take_keys(
            rest,
            {
                "amplitude_deg": 20.0,
                "peak_rate_deg_s": 5.0,
                "shape": "sine",
                "reversal_accel_deg_s2": 10.0,
                "center_deg": 0.0,
            },
            path,
        )
        amp = np.radians(number(v["amplitude_deg"], f"{path}.amplitude_deg", positive=True))
        rate = np.radians(number(v["peak_rate_deg_s"], f"{path}.peak_rate_deg_s", positive=True))
        center = np.radians(number(v["center_deg"], f"{path}.center_deg"))
        if v["shape"] == "sine":
            if "reversal_accel_deg_s2" in rest:
                raise ConfigError(f"{path}.reversal_accel_deg_s2", "only used with shape = 'constant-rate'")
            return sine_swing(amp, rate, center)
        if v["shape"] == "constant-rate":
            acc = np.radians(
                number(v["reversal_accel_deg_s2"], f"{path}.reversal_accel_deg_s2", positive=True)
            )
            if rate * rate / (2.0 * acc) > amp:
                raise ConfigError(
                    f"{path}.reversal_accel_deg_s2",
                    "too small: the reversal would overshoot the amplitude "
                    f"(needs >= {np.degrees(rate * rate / (2 * amp)):.3g} deg/s^2)",
                )
            return ConstantRateSwing(amp, rate, acc, center)
        raise ConfigError(f"{path}.shape", f"unknown shape {v['shape']!r} (known: sine, constant-rate)")
    if kind == "sine":
        v = take_keys(
            rest,
            {"amplitude_deg": REQUIRED, "frequency_hz": REQUIRED, "center_deg": 0.0, "phase_deg": 0.0},
            path,
        )
        return Sine(
            np.radians(number(v["amplitude_deg"], f"{path}.amplitude_deg", nonnegative=True)),
            number(v["frequency_hz"], f"{path}.frequency_hz", positive=True),
            np.radians(number(v["center_deg"], f"{path}.center_deg")),
            np.radians(number(v["phase_deg"], f"{path}.phase_deg")),
        )
    if kind == "rate":
        v = take_keys(rest, {"rate_deg_s": REQUIRED, "start_deg": 0.0}, path)
        return ConstantRate(
            np.radians(number(v["rate_deg_s"], f"{path}.rate_deg_s")),
            np.radians(number(v["start_deg"], f"{path}.start_deg")),
        )
    if kind == "step":
        v = take_keys(
            rest, {"times_s": REQUIRED, "angles_deg": REQUIRED, "initial_deg": 0.0, "transition_s": 0.5}, path
        )
        times, angles = v["times_s"], v["angles_deg"]
        for key, seq in (("times_s", times), ("angles_deg", angles)):
            if not isinstance(seq, list) or not seq:
                raise ConfigError(f"{path}.{key}", "expected a non-empty list of numbers")
        if len(times) != len(angles):
            raise ConfigError(f"{path}.angles_deg", f"has {len(angles)} entries but times_s has {len(times)}")
        tt = [number(x, f"{path}.times_s[{i}]") for i, x in enumerate(times)]
        aa = [np.radians(number(x, f"{path}.angles_deg[{i}]")) for i, x in enumerate(angles)]
        transition = number(v["transition_s"], f"{path}.transition_s", positive=True)
        if tt[0] < transition or np.any(np.diff(tt) < transition):
            raise ConfigError(
                f"{path}.times_s",
                f"steps must be at least transition_s = {transition:g} s apart and after t = 0",
            )
        return Steps(
            tuple(tt), tuple(aa), np.radians(number(v["initial_deg"], f"{path}.initial_deg")), transition
        )
    # csv
    joint = path.rsplit(".", 1)[-1]
    v = take_keys(rest, {"file": REQUIRED, "column": f"{joint}_deg"}, path)
    file = Path(string(v["file"], f"{path}.file"))
    column = string(v["column"], f"{path}.column")
    if not file.is_absolute() and base_dir is not None:
        file = base_dir / file
    times_csv, angles_csv = _read_csv_profile(file, column, path)
    return Tabulated(times_csv, angles_csv)


@dataclass(frozen=True)
class JointLimits:
    """What one turntable axis can do (from the MJCF): range, rate and acceleration limits."""

    name: str
    range_rad: tuple[float, float]
    max_rate_rad_s: float
    max_accel_rad_s2: float


def check_feasible(
    joint: JointLimits, angle: FloatArray, rate: FloatArray, accel: FloatArray, path: str
) -> None:
    """Refuse a sampled reference that leaves the joint range or exceeds the servo's rate or acceleration.

    Raises
    ------
    ProfileError
        Naming the config key path, the limit and the value that broke it.
    """
    lo, hi = joint.range_rad
    for name, values in (("angle", angle), ("rate", rate), ("acceleration", accel)):
        if not np.all(np.isfinite(values)):
            raise ProfileError(
                path,
                f"profile computes a non-finite {name} (NaN or infinity) on axis {joint.name!r}: "
                "a value is too small or too large to evaluate",
            )
    checks = (
        (
            np.min(angle) < lo or np.max(angle) > hi,
            "joint range",
            f"reaches {np.degrees(np.min(angle)):.4g}..{np.degrees(np.max(angle)):.4g} deg, "
            f"range is {np.degrees(lo):.4g}..{np.degrees(hi):.4g} deg",
        ),
        (
            np.max(np.abs(rate)) > joint.max_rate_rad_s,
            "servo rate",
            f"peak rate {np.degrees(np.max(np.abs(rate))):.4g} deg/s exceeds the servo's "
            f"{np.degrees(joint.max_rate_rad_s):.4g} deg/s",
        ),
        (
            np.max(np.abs(accel)) > joint.max_accel_rad_s2,
            "servo acceleration",
            f"peak acceleration {np.degrees(np.max(np.abs(accel))):.4g} deg/s^2 exceeds the servo's "
            f"{np.degrees(joint.max_accel_rad_s2):.4g} deg/s^2",
        ),
    )
    for broken, what, message in checks:
        if broken:
            raise ProfileError(path, f"profile exceeds the {what} of axis {joint.name!r}: {message}")
