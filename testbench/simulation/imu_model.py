"""MEMS IMU error model (design.md section 5): ideal physics-rate gyro/accel in, sensor output out.

The model takes the ideal site-frame angular velocity (rad/s) and specific force (m/s^2) that the
MuJoCo rollout samples at the physics rate ``f_phys`` (default 1000 Hz) and returns what a MEMS IMU
would report at its output rate ``f_out`` (default 20 Hz, as the paper). Presets live in
:mod:`testbench.simulation.imu_presets` (``ideal``, ``paper-3dm-e10a``, ``paper-3dm-e10a-white``,
``mpu-6050``); config tables (a preset plus overrides) become models in
:mod:`testbench.simulation.imu_config`.

Signal chain (per sensor, per axis; every stage is skipped when its parameter is zero/None)
-------------------------------------------------------------------------------------------
At the physics rate, on the true signal ``x`` (and, for the gyro, the true specific force ``f``)::

    x'   = x + C_n^b omega_ie^n                       (gyro, optional Earth rate)
    y    = diag(1 + k_T dT) (I + S + M + M_d) R(theta)^T x' + G f
                                                      (scale factor S = diag(ppm 1e-6), cross-axis
                                                       M with zero diagonal, drawn cross-axis M_d,
                                                       drawn misalignment rotation R(theta),
                                                       temperature scale k_T, g-sensitivity G, 3x3)

then on the *filter grid* -- every physics sample, or, with an internal rate ``f_int``
(``internal_rate_hz``), every ``r = f_phys / f_int``-th one (the part's own sampling)::

    y_g  = y[j r] + w_j                                (w_j white, sigma N sqrt(f_int); only with
                                                       an internal rate: the part's output chain)
    y_f  = Butterworth low-pass(y_g)                   (``bandwidth_hz``, ``filter_order``, causal,
                                                       designed at the grid rate)
    y_d  = y_f delayed by L = round(latency_s f_grid) grid samples

then at the output instants ``k * D`` (``D = f_phys / f_out``, an integer; ``f_int / f_out`` too)::

    b_k   = bias_mean + b_turn_on + c_T dT_k + sum_i s_i,k + r_k     (total additive bias)
    z_k   = y_d[k D] + b_k + n_k                 (n_k white, sigma N sqrt(f_out); only without an
                                                 internal rate)
    out_k = quantise(clip(z_k, -range, +range), LSB)

Decisions
---------
- **Anti-alias / digital low-pass**: causal digital Butterworth of order ``filter_order``
  (default 2) at ``bandwidth_hz``, ``scipy.signal.butter(order, bandwidth_hz, fs=f_grid,
  output='sos')`` (:func:`lowpass_sos`), run with ``sosfilt``; the state is initialised to the
  steady state of the first (noise-free) sample (``sosfilt_zi * y[0]``) so a constant input passes
  without a start transient. ``bandwidth_hz=None`` disables it. A bandwidth above ``f_out / 2`` is
  allowed (real parts alias, too) but must be below half the grid rate.
- **Latency** is applied at grid resolution (``round(latency_s * f_grid)`` samples) to the
  filtered signal; before the first sample the output holds the first sample. Delaying at the
  grid rate and then decimating is the same as decimating and then delaying by ``L r / D`` output
  samples whenever that is an integer; it also allows sub-output-period latencies.
- **Where the white noise is added** -- two readings, chosen per sensor by ``internal_rate_hz``:

  * ``None`` (white reading): at the output rate, after decimation and latency, so
    ``sigma = N sqrt(f_out)`` per output sample regardless of the filter and the output error is
    white at ``f_out`` (lag-1 autocorrelation 0).
  * a number (the part's output chain, as in a real MEMS AHRS): at the internal rate, *before*
    the digital low-pass, so the output error has the filter's correlation: its autocorrelation at
    lag ``k`` output samples is ``sum_j h_j h_{j + k f_int / f_out} / sum_j h_j^2`` and its PSD the
    folded ``N^2 |H|^2`` (``h``, ``H``: impulse and frequency response of the low-pass at
    ``f_int``; :func:`chain_impulse_response`). Per output sample ``sigma = N sqrt(f_int sum h^2)``
    (:meth:`SensorModel.white_sigma`); the Allan deviation at taus well beyond the filter's memory
    still reads ``N`` at tau = 1 s (the filter passes the low frequencies with gain 1). The
    filter's noise state starts stationary (the part has been running).
- **How the chain is computed** (the same law, far fewer draws): the low-pass is linear and acts
  per axis, so the output is the filtered *truth* through the linear map plus the filtered
  *noise*. The truth is filtered once per record and channel (``x``, and ``dT x`` / ``f`` where
  the temperature scale / g-sensitivity are on) and the drawn linear map applied after the filter
  (:meth:`_SensorChain.mix`); the filtered truth does not depend on the seed, so a Monte Carlo over
  seeds on one simulated truth filters it once (``signal_cache``). The internal white noise is
  drawn as its filtered value *at the grid samples the outputs read*, from the exact joint law of
  the filter state and output between two reads (:mod:`testbench.simulation.chain_noise`: ``n_s +
  1`` draws per output sample and axis instead of ``f_int / f_out``), the first from the
  stationary law. Every moment -- variance, autocorrelation, PSD, Allan deviation -- is that of
  filtering the noise sample by sample (tests/test_chain_noise.py, tests/test_imu_chain.py); the
  realisation for a given seed is not (the draws are consumed differently).

  In both readings ``N`` is the one-sided density (Allan deviation ``N`` at tau = 1 s). The bias
  terms (turn-on, bias instability, random walk, temperature) are added at the output rate in
  both: their spectra lie far below any bandwidth the filter may have (Gauss-Markov times >=
  ``tau_min``), and the processes evolve at the output rate with exact discretisation. This is
  also what keeps the white reading cheap: random draws scale with the output length.
- **Misalignment** ``misalignment_sigma_deg``: the triad is rotated relative to the IMU site frame
  by a rotation vector ``theta`` (rad), drawn once per run as ``sigma * pi / 180 * z``; it measures
  the components along its own axes, ``R(theta)^T x`` with ``R`` from Rodrigues' formula
  (:func:`rotation_matrix`). To first order a rate ``w`` about site y reads ``+theta_z w`` on x and
  ``-theta_x w`` on z. **Cross-axis coupling** ``cross_axis_sigma`` (non-orthogonality): the six
  off-diagonal elements ``M_d[i][j] = sigma_i z_ij`` drawn once per run, added to the fixed
  ``cross_axis``. The product ``(I + S + M + M_d) R^T`` is formed once per run.
- **Bias instability** ``B``: a sum of first-order Gauss-Markov processes, one per decade of
  correlation time across ``bias_instability_tau_s = (tau_min, tau_max)``; weights derived in
  :func:`gauss_markov_terms`. Each process starts in its stationary distribution (the sensor has
  been running), discretised exactly: ``s_k = phi s_{k-1} + sigma sqrt(1 - phi^2) w_k``,
  ``phi = exp(-dt / T)``.
- **Random walk** ``K`` of the bias (Kalibr ``*_random_walk``, MATLAB ``RandomWalk``): rate random
  walk for the gyro (rad/s/sqrt(s)), acceleration (bias) random walk for the accelerometer
  (m/s^2/sqrt(s); IEEE's "velocity random walk" is the accelerometer's *white* noise, i.e. ``N``):
  ``r_k = r_{k-1} + K sqrt(dt) w_k`` with ``r_{-1} = 0`` (the turn-on bias carries the offset).
  Its Allan deviation is ``K sqrt(tau / 3)`` (IEEE 952 slope +1/2), i.e. ``K`` at tau = 3 s.
- **Turn-on bias** is drawn once per run: ``b_turn_on = turn_on_bias_sigma * z``, ``z ~ N(0, I)``.
- **Temperature**: ``dT = T - temperature_ref_c`` with ``T(t) = temperature_c +
  temperature_rate_c_per_s * t`` (or a given per-physics-sample temperature array). Linear bias
  coefficient ``temp_bias_coeff`` (unit/K, added at the output instants) and scale coefficient
  ``temp_scale_ppm_per_k`` (applied to the signal at the physics rate).
- **Earth rate** (optional): ``omega_ie^n = Omega (0, cos lat, sin lat)`` in ENU, rotated into the
  body with the true attitude ``q_b^n`` at the physics rate (:func:`filters.conventions.nav_to_body`).
- **Saturation** clips to ``+-range``; **quantisation** rounds to the nearest multiple of the LSB
  (``numpy.round``, half to even), applied last.
- **Ideal output is exact**: with every term zero the output is ``truth[k * D]`` bit for bit; no
  stage does arithmetic on the values when its parameter is zero.

Random numbers
--------------
Every draw comes from the given ``numpy.random.Generator`` in a fixed order, at construction of
:class:`ImuSimulator`: 3 standard normals for the gyro turn-on bias, 3 for the accelerometer, then
six 63-bit seeds (gyro white / bias-instability / random-walk, accel the same) from which one child
generator per stochastic stream is made, then 18 standard normals for the geometry (gyro
misalignment x, y, z, gyro cross-axis in row-major off-diagonal order (0,1), (0,2), (1,0), (1,2),
(2,0), (2,1), then the accelerometer's 3 + 6), drawn whether or not those terms are on. The
internal-rate white noise (burn-in first) comes from the white stream. Each stream draws
sequentially, so

- the same seed gives identical output bit for bit;
- processing the physics samples in consecutive chunks gives the same output as one call;
- switching one term on or off does not change the realisation of the others.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

from filters.conventions import nav_to_body
from testbench.core.errors import ConfigError
from testbench.simulation.butterworth import butter_lowpass_sos, sos_impulse_response, sos_poles
from testbench.simulation.chain_noise import CHAIN_DECAY, ChainNoise, decay_length

# scipy.signal is imported in the functions that filter: importing it imports scipy.stats (about
# 0.5 s), which a process that only validates configs and plans a sweep does not need (issue 13).

FloatArray = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

#: Earth rotation rate (rad/s), WGS-84.
EARTH_RATE = 7.292115e-5

#: Time constants of the chain's low-pass after which its white noise has the IEEE 952 Allan slope.
ALLAN_TIME_CONSTANTS = 20.0

#: Allan-deviation floor of flicker (bias-instability) noise per unit ``B``: sqrt(2 ln 2 / pi).
BIAS_INSTABILITY_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

#: Per-axis fields that must be >= 0.
NONNEGATIVE_VEC_FIELDS = (
    "noise_density",
    "bias_instability",
    "random_walk",
    "turn_on_bias_sigma",
    "misalignment_sigma_deg",
    "cross_axis_sigma",
)
_VEC_FIELDS = ("bias_mean", "scale_factor_ppm", "temp_bias_coeff", "temp_scale_ppm_per_k")

_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_ZERO33: Mat3 = (_ZERO3, _ZERO3, _ZERO3)


# --------------------------------------------------------------------------------------------------
# Models (the field coercions below are the dataclasses' own; config tables: imu_config)
# --------------------------------------------------------------------------------------------------


def finite_float(v: float, key: str) -> float:
    """``v`` as a finite float (numpy scalars accepted, booleans refused); :class:`ConfigError` at ``key``."""
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise ConfigError(key, f"expected a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(key, f"must be finite, got {v}")
    return v


def vec3(value: Any, key: str, *, nonnegative: bool = False) -> Vec3:
    """A per-axis value: a scalar (broadcast) or a sequence of three numbers."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != 3:
            raise ConfigError(key, f"expected a number or 3 numbers (x, y, z), got {len(value)} values")
        out = tuple(finite_float(v, key) for v in value)
    else:
        out = (finite_float(value, key),) * 3
    if nonnegative and any(v < 0.0 for v in out):
        raise ConfigError(key, f"must be >= 0, got {list(out)}")
    return out  # type: ignore[return-value]


def mat3(value: Any, key: str) -> Mat3:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not (isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 3):
        raise ConfigError(key, "expected a 3x3 matrix (3 rows of 3 numbers)")
    rows = []
    for row in value:
        if not (isinstance(row, Sequence) and not isinstance(row, str) and len(row) == 3):
            raise ConfigError(key, "expected a 3x3 matrix (3 rows of 3 numbers)")
        rows.append(tuple(finite_float(v, key) for v in row))
    return tuple(rows)  # type: ignore[return-value]


def _optional_positive_vec3(value: Any, key: str) -> Vec3 | None:
    """``None`` (or all zero) disables the stage; otherwise three positive numbers."""
    if value is None:
        return None
    v = vec3(value, key, nonnegative=True)
    if all(x == 0.0 for x in v):
        return None
    if any(x == 0.0 for x in v):
        raise ConfigError(key, f"must be > 0 on every axis or 0 (= none) on all, got {list(v)}")
    return v


@dataclass(frozen=True)
class SensorModel:
    """Error model of one triad (gyro or accelerometer); every per-axis term is ``(x, y, z)``.

    Scalars given for a per-axis field are broadcast to the three axes. Units are SI of the sensed
    quantity ``u`` (rad/s for the gyro, m/s^2 for the accelerometer). Names follow MATLAB
    ``gyroparams``/``accelparams`` and Kalibr ``imu.yaml`` where those exist.

    Attributes
    ----------
    noise_density : (3,) float
        White-noise density ``N`` (u/sqrt(Hz), one-sided; Kalibr ``*_noise_density``, MATLAB
        ``NoiseDensity``). Per output sample ``sigma = N sqrt(f_out)``; Allan deviation ``N`` at 1 s.
    bias_instability : (3,) float
        ``B`` (u): flat Allan floor ``0.664 B`` over ``bias_instability_tau_s`` (MATLAB
        ``BiasInstability``), made by :func:`gauss_markov_terms`.
    bias_instability_tau_s : (float, float)
        Range ``(tau_min, tau_max)`` of the Gauss-Markov correlation times (s).
    random_walk : (3,) float
        ``K`` (u/sqrt(s) = u sqrt(Hz); Kalibr ``*_random_walk``, MATLAB ``RandomWalk``).
    turn_on_bias_sigma : (3,) float
        1-sigma of the bias drawn once per run (u).
    bias_mean : (3,) float
        Fixed bias offset (u) (Gazebo ``bias_mean``, MATLAB ``ConstantBias``).
    scale_factor_ppm : (3,) float
        Scale-factor error ``S`` (ppm): the diagonal of ``I + S + M``.
    cross_axis : 3x3 float
        Cross-axis sensitivity / misalignment ``M`` (rad, small angle), zero diagonal; output axis
        ``i`` senses ``M[i][j]`` of the input on axis ``j``.
    range : (3,) float or None
        Saturation ``+-range`` (u); ``None`` = unlimited (MATLAB ``MeasurementRange``).
    resolution : (3,) float or None
        Quantisation step, one LSB (u); ``None`` = none (MATLAB ``Resolution``).
    bandwidth_hz : float or None
        Anti-alias low-pass cut-off (-3 dB, Hz); ``None`` = no filter.
    filter_order : int
        Butterworth order of the anti-alias filter.
    latency_s : float
        Output delay (s), rounded to physics samples.
    temp_bias_coeff : (3,) float
        Bias temperature coefficient (u/K) (MATLAB ``TemperatureBias``).
    temp_scale_ppm_per_k : (3,) float
        Scale-factor temperature coefficient (ppm/K) (MATLAB ``TemperatureScaleFactor`` in %/K).
    g_sensitivity : 3x3 float
        Gyro only: bias per specific force (rad/s per m/s^2), ``G @ f`` (MATLAB
        ``AccelerationBias``, here a full matrix). Must be zero for an accelerometer.
    internal_rate_hz : float or None
        The part's internal sampling rate ``f_int`` (Hz). ``None`` (default): the white noise is
        added at the output rate after decimation and the low-pass runs at the physics rate (white
        output error). A number: the part samples at ``f_int``, adds the white noise there
        (``sigma = N sqrt(f_int)``), runs the low-pass ``bandwidth_hz``/``filter_order`` designed
        at ``f_int`` and decimates -- the output error carries the filter's correlation. Must
        divide the physics rate and be a multiple of the output rate (set it to the physics rate
        to sample at the physics rate).
    misalignment_sigma_deg : (3,) float
        1-sigma (deg) of the three angles of the rotation vector ``theta`` (about x, y, z) by
        which the triad is rotated relative to the IMU site frame, drawn once per run. The triad
        measures components along its own axes: ``R(theta)^T x``.
    cross_axis_sigma : (3,) float
        1-sigma (fraction = rad, small angle) of the off-diagonal cross-axis elements
        (non-orthogonality) drawn once per run, per output axis (row); added to ``cross_axis``.
    """

    noise_density: Vec3 = _ZERO3
    bias_instability: Vec3 = _ZERO3
    bias_instability_tau_s: tuple[float, float] = (1.0, 100.0)
    random_walk: Vec3 = _ZERO3
    turn_on_bias_sigma: Vec3 = _ZERO3
    bias_mean: Vec3 = _ZERO3
    scale_factor_ppm: Vec3 = _ZERO3
    cross_axis: Mat3 = _ZERO33
    range: Vec3 | None = None
    resolution: Vec3 | None = None
    bandwidth_hz: float | None = None
    filter_order: int = 2
    latency_s: float = 0.0
    temp_bias_coeff: Vec3 = _ZERO3
    temp_scale_ppm_per_k: Vec3 = _ZERO3
    g_sensitivity: Mat3 = _ZERO33
    internal_rate_hz: float | None = None
    misalignment_sigma_deg: Vec3 = _ZERO3
    cross_axis_sigma: Vec3 = _ZERO3

    def __post_init__(self) -> None:
        s = object.__setattr__
        for name in NONNEGATIVE_VEC_FIELDS:
            s(self, name, vec3(getattr(self, name), name, nonnegative=True))
        for name in _VEC_FIELDS:
            s(self, name, vec3(getattr(self, name), name))
        for name in ("cross_axis", "g_sensitivity"):
            s(self, name, mat3(getattr(self, name), name))
        if any(self.cross_axis[i][i] != 0.0 for i in range(3)):
            raise ConfigError("cross_axis", "the diagonal must be zero (use scale_factor_ppm)")
        tau = self.bias_instability_tau_s
        if not (isinstance(tau, Sequence) and not isinstance(tau, str) and len(tau) == 2):
            raise ConfigError("bias_instability_tau_s", "expected [tau_min, tau_max] in seconds")
        t0, t1 = (finite_float(t, "bias_instability_tau_s") for t in tau)
        if not 0.0 < t0 <= t1:
            raise ConfigError("bias_instability_tau_s", f"need 0 < tau_min <= tau_max, got [{t0}, {t1}]")
        s(self, "bias_instability_tau_s", (t0, t1))
        s(self, "range", _optional_positive_vec3(self.range, "range"))
        s(self, "resolution", _optional_positive_vec3(self.resolution, "resolution"))
        if self.bandwidth_hz is not None:
            bw = finite_float(self.bandwidth_hz, "bandwidth_hz")
            if bw < 0.0:
                raise ConfigError("bandwidth_hz", f"must be > 0 (or 0/None = no filter), got {bw}")
            s(self, "bandwidth_hz", bw if bw > 0.0 else None)
        order = self.filter_order
        if isinstance(order, bool) or not isinstance(order, int | np.integer) or not 1 <= order <= 8:
            raise ConfigError("filter_order", f"expected an integer 1..8, got {order!r}")
        s(self, "filter_order", int(order))
        lat = finite_float(self.latency_s, "latency_s")
        if lat < 0.0:
            raise ConfigError("latency_s", f"must be >= 0, got {lat}")
        s(self, "latency_s", lat)
        if self.internal_rate_hz is not None:
            f_int = finite_float(self.internal_rate_hz, "internal_rate_hz")
            if f_int < 0.0:
                raise ConfigError("internal_rate_hz", f"must be > 0 (or 0/None = none), got {f_int}")
            s(self, "internal_rate_hz", f_int if f_int > 0.0 else None)
        if self.internal_rate_hz is not None and self.bandwidth_hz is not None:
            if self.bandwidth_hz >= 0.5 * self.internal_rate_hz:
                raise ConfigError(
                    "bandwidth_hz",
                    f"{self.bandwidth_hz:g} Hz must be below half the internal rate "
                    f"({self.internal_rate_hz / 2:g} Hz)",
                )

    # -- helpers used by the simulator -------------------------------------------------------------
    def linear_matrix(self) -> FloatArray | None:
        """``I + S + M`` (3x3), or ``None`` when it is the identity."""
        if not any(self.scale_factor_ppm) and not any(any(r) for r in self.cross_axis):
            return None
        return np.eye(3) + np.diag(np.asarray(self.scale_factor_ppm) * 1e-6) + np.asarray(self.cross_axis)

    def white_sigma(self, output_rate_hz: float) -> FloatArray:
        """Per-output-sample standard deviation of the white-noise component (u), e.g. for eq. (11)'s beta.

        ``N sqrt(f_out)`` when the noise is added at the output (``internal_rate_hz`` None);
        ``N sqrt(f_int sum_k h_k^2)`` when it passes the part's chain (``h`` = impulse response of
        the low-pass at ``f_int``, :func:`chain_impulse_response`; decimation keeps the variance).
        """
        n = np.asarray(self.noise_density)
        if self.internal_rate_hz is None:
            return n * math.sqrt(output_rate_hz)
        h = chain_impulse_response(self)
        return n * math.sqrt(self.internal_rate_hz * float(np.dot(h, h)))

    def allan_tau_min_s(self, output_rate_hz: float) -> float:
        """Shortest averaging time (s) from which IEEE 952's ``N^2 / tau`` describes the white noise.

        0 (no bound: from the first output sample) for the white reading and for a chain without
        a filter; for the part's output chain :data:`ALLAN_TIME_CONSTANTS` time constants of the
        low-pass's slowest pole (``-1 / (f_int ln |p|)``; 45 ms for 2nd order at 5 Hz and 1 kHz,
        hence 0.9 s), at least one output sample: below that the filter pulls the Allan deviation
        under ``N / sqrt(tau)`` (at the bound by 2.1 % for a 1st-order and 1.0 % for the 2nd-order
        Butterworth of ``paper-3dm-e10a``, whose deficit at one 20 Hz sample is 44 %).
        """
        if self.internal_rate_hz is None or self.bandwidth_hz is None:
            return 0.0
        poles = sos_poles(lowpass_sos(self.bandwidth_hz, self.filter_order, self.internal_rate_hz))
        tc = -1.0 / (self.internal_rate_hz * math.log(float(np.max(np.abs(poles)))))
        return max(1.0 / output_rate_hz, ALLAN_TIME_CONSTANTS * tc)

    @property
    def is_ideal(self) -> bool:
        """True when the sensor adds no error at all (output = truth at the output instants)."""
        return self == SensorModel()


@dataclass(frozen=True)
class ImuModel:
    """A gyro triad, an accelerometer triad and what they share.

    Attributes
    ----------
    name : str
        Preset name (or a user label).
    gyro, accel : SensorModel
        The two triads. ``accel.g_sensitivity`` must be zero.
    output_rate_hz : float
        Output data rate ``f_out`` (Kalibr ``update_rate``); must divide the physics rate.
    earth_rate : bool
        Add the Earth rotation rate to the gyro (needs the true attitude).
    latitude_deg : float
        Latitude for the Earth rate (default 36.06 deg N: Lanzhou, the paper's lab).
    temperature_c, temperature_rate_c_per_s : float
        Temperature profile ``T(t) = temperature_c + rate * t`` (deg C) when no array is given.
    temperature_ref_c : float
        Temperature at which the temperature terms vanish (deg C).
    """

    name: str = "custom"
    gyro: SensorModel = field(default_factory=SensorModel)
    accel: SensorModel = field(default_factory=SensorModel)
    output_rate_hz: float = 20.0
    earth_rate: bool = False
    latitude_deg: float = 36.06
    temperature_c: float = 25.0
    temperature_rate_c_per_s: float = 0.0
    temperature_ref_c: float = 25.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ConfigError("name", f"expected a string, got {type(self.name).__name__}")
        for part in ("gyro", "accel"):
            if not isinstance(getattr(self, part), SensorModel):
                raise ConfigError(part, "expected a SensorModel")
        if any(any(r) for r in self.accel.g_sensitivity):
            raise ConfigError("accel.g_sensitivity", "g-sensitivity is a gyro term; must be zero here")
        rate = finite_float(self.output_rate_hz, "output_rate_hz")
        if rate <= 0.0:
            raise ConfigError("output_rate_hz", f"must be > 0, got {rate}")
        object.__setattr__(self, "output_rate_hz", rate)
        for part in ("gyro", "accel"):
            f_int = getattr(self, part).internal_rate_hz
            if f_int is not None:
                ratio = f_int / rate
                if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                    raise ConfigError(
                        "output_rate_hz",
                        f"{rate:g} Hz does not divide the {part}'s internal rate {f_int:g} Hz "
                        f"({part}.internal_rate_hz)",
                    )
        if not isinstance(self.earth_rate, bool | np.bool_):
            raise ConfigError("earth_rate", f"expected true/false, got {self.earth_rate!r}")
        lat = finite_float(self.latitude_deg, "latitude_deg")
        if not -90.0 <= lat <= 90.0:
            raise ConfigError("latitude_deg", f"must be in [-90, 90], got {lat}")
        for name in ("temperature_c", "temperature_rate_c_per_s", "temperature_ref_c"):
            object.__setattr__(self, name, finite_float(getattr(self, name), name))

    def allan_tau_min_s(self) -> float:
        """:meth:`SensorModel.allan_tau_min_s` of the two triads, the larger (s)."""
        return max(s.allan_tau_min_s(self.output_rate_hz) for s in (self.gyro, self.accel))

    @property
    def has_temperature_terms(self) -> bool:
        names = ("temp_bias_coeff", "temp_scale_ppm_per_k")
        return any(any(getattr(s, n)) for s in (self.gyro, self.accel) for n in names)


# --------------------------------------------------------------------------------------------------
# Bias instability as a sum of Gauss-Markov processes
# --------------------------------------------------------------------------------------------------


def gauss_markov_terms(
    bias_instability: ArrayLike, tau_range_s: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    """Correlation times and per-axis standard deviations of the Gauss-Markov sum for ``B``.

    Derivation
    ----------
    A first-order Gauss-Markov process with stationary variance ``s^2`` and correlation time ``T``
    has the Allan variance (IEEE 952 / El-Sheimy et al. 2008)

        AVAR(tau) = s^2 g(tau / T),   g(x) = (2 / x) [1 - (3 - 4 e^{-x} + e^{-2x}) / (2 x)],

    a bump peaking at ``g(1.89) = 0.381`` (ADEV 0.618 s): one term gives no flat floor. Take terms
    with log-spaced ``T_i = T_0 r^i`` and *equal* variances ``s^2``. With ``u = log tau``,
    ``sum_i g(tau/T_i)`` is then periodic in ``u`` with period ``ln r``, and its mean over a period is

        (1 / ln r) integral_{-inf}^{inf} g(e^v) dv = (1 / ln r) integral_0^inf g(x) dx / x
                                                   = 2 ln 2 / ln r

    (the integral equals ``2 ln 2``; checked numerically in the tests). For ``r = 10`` the ripple
    around that mean is +-1 % in ADEV. Flicker noise of coefficient ``B`` has the flat Allan variance
    ``(2 ln 2 / pi) B^2`` (ADEV ``0.664 B``). Equating,

        s^2 = B^2 ln r / pi,    s = B sqrt(ln 10 / pi) = 0.856 B   for one term per decade.

    With a finite number of terms the floor is flat to within 8 % for
    ``3 tau_min <= tau <= tau_max`` (2.5 % one decade inside the ends) and falls off as
    ``tau^{+1/2}`` below and ``tau^{-1/2}`` above that range.

    Parameters
    ----------
    bias_instability : array_like, shape (3,)
        ``B`` per axis.
    tau_range_s : (float, float)
        ``(tau_min, tau_max)``; ``n = max(1, round(log10(tau_max / tau_min))) + 1`` terms from
        ``tau_min`` to ``tau_max``, ratio ``r = (tau_max / tau_min)^(1 / (n - 1))`` (10 when the
        range is whole decades). ``tau_min == tau_max`` gives one term with ``r = 10`` weighting.

    Returns
    -------
    taus : ndarray, shape (n,)
        Correlation times (s).
    sigmas : ndarray, shape (n, 3)
        Stationary standard deviation of each term per axis.
    """
    t0, t1 = float(tau_range_s[0]), float(tau_range_s[1])
    decades = math.log10(t1 / t0)
    n = max(1, round(decades)) + 1 if t1 > t0 else 1
    ratio = (t1 / t0) ** (1.0 / (n - 1)) if n > 1 else 10.0
    taus = t0 * ratio ** np.arange(n, dtype=np.float64)
    b = np.asarray(bias_instability, dtype=np.float64)
    sigmas = np.broadcast_to(b * math.sqrt(math.log(ratio) / math.pi), (n, 3)).copy()
    return taus, sigmas


# --------------------------------------------------------------------------------------------------
# The part's output chain and its geometry
# --------------------------------------------------------------------------------------------------


def lowpass_sos(bandwidth_hz: float, order: int, fs_hz: float) -> FloatArray:
    """The anti-alias / digital low-pass: ``scipy.signal.butter(order, bandwidth_hz, fs=fs_hz)`` as SOS
    (:func:`~testbench.simulation.butterworth.butter_lowpass_sos`: the same design without importing
    ``scipy.signal``)."""
    return _lowpass_sos(float(bandwidth_hz), int(order), float(fs_hz)).copy()


@functools.lru_cache(maxsize=64)
def _lowpass_sos(bandwidth_hz: float, order: int, fs_hz: float) -> FloatArray:
    return butter_lowpass_sos(order, bandwidth_hz, fs_hz)


def chain_impulse_response(sensor: SensorModel) -> FloatArray:
    """Impulse response ``h`` of the part's digital low-pass at its internal rate (``[1.0]`` without one).

    Truncated where the slowest pole has decayed to :data:`CHAIN_DECAY` (the neglected tail
    carries about ``1e-24`` of ``sum h^2``). Needs ``sensor.internal_rate_hz``.
    """
    if sensor.internal_rate_hz is None:
        raise ValueError("chain_impulse_response needs internal_rate_hz")
    if sensor.bandwidth_hz is None:
        return np.ones(1)
    return _impulse_response(
        float(sensor.bandwidth_hz), int(sensor.filter_order), float(sensor.internal_rate_hz)
    ).copy()


@functools.lru_cache(maxsize=64)
def _impulse_response(bandwidth_hz: float, order: int, rate_hz: float) -> FloatArray:
    sos = lowpass_sos(bandwidth_hz, order, rate_hz)
    return sos_impulse_response(sos, decay_length(sos))  # sosfilt's, without importing scipy.signal


def rotation_matrix(rotvec: ArrayLike) -> FloatArray:
    """Rotation matrix of a rotation vector ``theta`` (rad), Rodrigues' formula.

    ``R = I + sin(a) K + (1 - cos(a)) K^2`` with ``a = |theta|`` and ``K`` the cross-product matrix
    of ``theta / a``; the identity for ``theta = 0``.
    """
    th = np.asarray(rotvec, dtype=np.float64)
    a = float(np.linalg.norm(th))
    if a == 0.0:
        return np.eye(3)
    kx, ky, kz = th / a
    k = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    return np.eye(3) + math.sin(a) * k + (1.0 - math.cos(a)) * (k @ k)


# --------------------------------------------------------------------------------------------------
# Simulation
# --------------------------------------------------------------------------------------------------


def decimation_factor(physics_rate_hz: float, output_rate_hz: float) -> int:
    """``D = f_phys / f_out`` as an integer; :class:`ConfigError` unless ``f_out`` divides ``f_phys``."""
    if not (physics_rate_hz > 0.0 and math.isfinite(physics_rate_hz)):
        raise ConfigError("simulation.physics_rate_hz", f"must be > 0, got {physics_rate_hz}")
    if not (output_rate_hz > 0.0 and math.isfinite(output_rate_hz)):
        raise ConfigError("imu.output_rate_hz", f"must be > 0, got {output_rate_hz}")
    ratio = physics_rate_hz / output_rate_hz
    d = round(ratio)
    if d < 1 or abs(ratio - d) > 1e-9 * ratio:
        raise ConfigError(
            "imu.output_rate_hz",
            f"{output_rate_hz:g} Hz does not divide the physics rate {physics_rate_hz:g} Hz",
        )
    return int(d)


def imu_sample_index(n_physics: int, physics_rate_hz: float, output_rate_hz: float) -> NDArray[np.int64]:
    """Physics-rate indices of the output samples: ``0, D, 2D, ... < n_physics``.

    Output sample ``k`` is taken at physics index ``k * D``, ``D = f_phys / f_out``. The runner uses
    the same indices to take the truth at the output instants.
    """
    d = decimation_factor(physics_rate_hz, output_rate_hz)
    return np.arange(0, int(n_physics), d, dtype=np.int64)


@dataclass(frozen=True)
class ImuOutput:
    """IMU samples at the output rate.

    Attributes
    ----------
    gyro, accel : (N, 3) float64
        Measured angular rate (rad/s) and specific force (m/s^2).
    sample_index : (N,) int64
        Physics-rate index of each output sample (``k * D``).
    time : (N,) float64
        ``sample_index / physics_rate_hz`` (s).
    gyro_bias, accel_bias : (N, 3) float64
        Diagnostics: the total additive bias in each sample (fixed + turn-on + temperature +
        bias instability + random walk; not the white noise, not scale/cross-axis/g-sensitivity).
    """

    gyro: FloatArray
    accel: FloatArray
    sample_index: NDArray[np.int64]
    time: FloatArray
    gyro_bias: FloatArray
    accel_bias: FloatArray

    def __len__(self) -> int:
        return int(self.sample_index.shape[0])

    @classmethod
    def concatenate(cls, parts: Sequence[ImuOutput]) -> ImuOutput:
        """Join the outputs of consecutive chunks."""
        if not parts:
            raise ValueError("no parts to concatenate")
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)})


class _SensorChain:
    """Carried state of one triad across chunks."""

    def __init__(
        self,
        model: SensorModel,
        physics_rate_hz: float,
        output_rate_hz: float,
        turn_on_z: FloatArray,
        streams: tuple[np.random.Generator, np.random.Generator, np.random.Generator],
        prefix: str,
        geometry_z: FloatArray,
    ) -> None:
        self.m = model
        # drawn geometry: misalignment rotation vector (rad) and cross-axis elements (zero diagonal)
        self.misalignment = np.asarray(model.misalignment_sigma_deg) * (math.pi / 180.0) * geometry_z[:3]
        cross = np.zeros((3, 3))
        cross[~np.eye(3, dtype=bool)] = geometry_z[3:9]  # row-major off-diagonal order
        self.cross_axis_drawn = cross * np.asarray(model.cross_axis_sigma)[:, None]
        self.linear = model.linear_matrix()
        # drawn geometry folded into the fixed linear map, formed once per run (applied by mix)
        if any(model.misalignment_sigma_deg) or any(model.cross_axis_sigma):
            base = np.eye(3) if self.linear is None else self.linear
            self.linear = (base + self.cross_axis_drawn) @ rotation_matrix(self.misalignment).T
        self.gsens = np.asarray(model.g_sensitivity) if any(any(r) for r in model.g_sensitivity) else None
        self.temp_scale = (
            np.asarray(model.temp_scale_ppm_per_k) * 1e-6 if any(model.temp_scale_ppm_per_k) else None
        )
        self.temp_bias = np.asarray(model.temp_bias_coeff) if any(model.temp_bias_coeff) else None
        self.rng_white, self.rng_gm, self.rng_rw = streams
        dt = 1.0 / output_rate_hz
        # constant bias: fixed offset + turn-on draw (None when both are zero: no arithmetic)
        const = None
        if any(model.bias_mean):
            const = np.asarray(model.bias_mean, dtype=np.float64)
        if any(model.turn_on_bias_sigma):
            draw = np.asarray(model.turn_on_bias_sigma) * turn_on_z
            const = draw if const is None else const + draw
        self.const_bias = const
        self.white_sigma = (
            np.asarray(model.noise_density) * math.sqrt(output_rate_hz) if any(model.noise_density) else None
        )
        # bias instability
        self.gm_taus: FloatArray | None = None
        if any(model.bias_instability):
            taus, sig = gauss_markov_terms(model.bias_instability, model.bias_instability_tau_s)
            self.gm_taus, self.gm_sigma = taus, sig
            self.gm_phi = np.exp(-dt / taus)
            self.gm_gain = np.sqrt(-np.expm1(-2.0 * dt / taus))  # sqrt(1 - phi^2)
            self.gm_state = self.rng_gm.standard_normal((taus.size, 3))  # unit-variance, stationary
        # random walk
        self.rw_step = np.asarray(model.random_walk) * math.sqrt(dt) if any(model.random_walk) else None
        self.rw_state = np.zeros(3)
        # internal sampling: the filter runs on a grid of every `step`-th physics sample
        self.step = 1
        grid_rate = physics_rate_hz
        self.white_internal: FloatArray | None = None
        if model.internal_rate_hz is not None:
            ratio = physics_rate_hz / model.internal_rate_hz
            if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ConfigError(
                    f"{prefix}.internal_rate_hz",
                    f"{model.internal_rate_hz:g} Hz does not divide the physics rate {physics_rate_hz:g} Hz",
                )
            self.step = round(ratio)
            grid_rate = model.internal_rate_hz
            self.white_sigma = None  # the white noise enters the chain instead of the output
            if any(model.noise_density):
                self.white_internal = np.asarray(model.noise_density) * math.sqrt(grid_rate)
        # anti-alias / digital low-pass filter
        self.sos: FloatArray | None = None
        self.zi: FloatArray | None = None
        if model.bandwidth_hz is not None:
            if model.bandwidth_hz >= 0.5 * physics_rate_hz:
                raise ConfigError(
                    f"{prefix}.bandwidth_hz",
                    f"{model.bandwidth_hz:g} Hz must be below half the physics rate "
                    f"({physics_rate_hz / 2:g} Hz)",
                )
            self.sos = lowpass_sos(model.bandwidth_hz, model.filter_order, grid_rate)
        self.latency = round(model.latency_s * grid_rate)
        # per signal channel (x, dT x, f): filter state and the last `latency` filtered grid samples
        self.zi: dict[str, FloatArray] = {}
        self.delay_buf: dict[str, FloatArray] = {}
        # the internal white noise, filtered, drawn exactly at the grid samples the outputs read
        self.noise = ChainNoise(self.sos, self.rng_white) if self.white_internal is not None else None
        self.has_bias = any(
            x is not None for x in (self.const_bias, self.temp_bias, self.gm_taus, self.rw_step)
        )

    def mix(self, filtered: dict[str, FloatArray]) -> FloatArray:
        """The linear terms applied to the filtered channels of :meth:`ImuSimulator._signal_channels`.

        ``y_i = sum_j M_ij X_j + k_T,i sum_j M_ij (dT x)_j + sum_j G_ij F_j``: the module docstring's
        ``diag(1 + k_T dT) M x' + G f``, filtered (linear, per axis), with the products written out
        element by element (a fixed summation order, the same bits whatever the chunk length).
        """

        def apply(m: FloatArray | None, v: FloatArray) -> FloatArray:
            if m is None:
                return v
            return v[:, 0:1] * m[:, 0] + v[:, 1:2] * m[:, 1] + v[:, 2:3] * m[:, 2]

        y = apply(self.linear, filtered["x"])
        if "tx" in filtered:
            y = y + apply(self.linear, filtered["tx"]) * self.temp_scale
        if "f" in filtered:
            y = y + apply(self.gsens, filtered["f"])
        return y

    def bias(self, n: int, dtemp_out: FloatArray | None) -> FloatArray | None:
        """Total additive bias at ``n`` consecutive output samples (advances the processes)."""
        if not self.has_bias:
            return None
        b = np.zeros((n, 3))
        if self.const_bias is not None:
            b += self.const_bias
        if self.temp_bias is not None and dtemp_out is not None:
            b += dtemp_out[:, None] * self.temp_bias
        if self.gm_taus is not None:
            w = self.rng_gm.standard_normal((n, self.gm_taus.size, 3))
            _gauss_markov_into(w, self.gm_phi, self.gm_gain, self.gm_sigma, self.gm_state, b)
        if self.rw_step is not None:
            steps = self.rng_rw.standard_normal((n, 3)) * self.rw_step
            r = np.cumsum(np.concatenate([self.rw_state[None, :], steps]), axis=0)[1:]
            if n:
                self.rw_state = r[-1]
            b += r
        return b

    def finish(self, y: FloatArray, bias: FloatArray | None) -> FloatArray:
        """Add bias and white noise, saturate, quantise (output-rate samples)."""
        n = y.shape[0]
        if bias is not None:
            y = y + bias
        if self.white_sigma is not None:
            y = y + self.rng_white.standard_normal((n, 3)) * self.white_sigma
        if self.m.range is not None:
            r = np.asarray(self.m.range)
            y = np.clip(y, -r, r)
        if self.m.resolution is not None:
            q = np.asarray(self.m.resolution)
            y = np.round(y / q) * q
        return y


@njit(cache=True)
def _gauss_markov_into(w, phi, gain, sigma, state, b):  # type: ignore[no-untyped-def]
    """``b += sigma_i u_i`` over the first-order Gauss-Markov terms ``i`` (in order), where
    ``u_i[k] = gain_i w[k, i] + phi_i u_i[k-1]`` from ``u_i[-1] = state_i``; ``state`` advanced.

    Each term is ``scipy.signal.lfilter([gain_i], [1, -phi_i], w[:, i], axis=0, zi=phi_i state_i)``
    written out in its own operation order (direct form II transposed: ``y = x b0 + z``, then
    ``z = x b1 - y a1`` with ``b1 = 0``, ``a1 = -phi_i``), so the same bits without its per-call
    overhead (tests/test_imu_model.py compares the two).
    """
    n = w.shape[0]
    for i in range(phi.size):
        b0, a1 = gain[i], -phi[i]
        for j in range(3):
            z = phi[i] * state[i, j]
            y = 0.0
            for k in range(n):
                x = w[k, i, j]
                y = x * b0 + z
                z = x * 0.0 - y * a1
                b[k, j] = b[k, j] + y * sigma[i, j]
            if n:
                state[i, j] = y


class ImuSimulator:
    """Stateful IMU error model: feed consecutive physics-rate chunks, get output-rate samples.

    Parameters
    ----------
    model : ImuModel
    physics_rate_hz : float
        Rate of the input samples; ``model.output_rate_hz`` must divide it.
    rng : numpy.random.Generator
        Source of every random draw (consumed in a fixed order at construction, see module doc).

    Notes
    -----
    ``process`` on consecutive chunks returns exactly (bit for bit) the same samples as one call on
    the concatenation; :func:`simulate_imu` is the one-shot wrapper.
    """

    def __init__(self, model: ImuModel, physics_rate_hz: float, rng: np.random.Generator) -> None:
        if not isinstance(model, ImuModel):
            raise TypeError(f"model must be an ImuModel, got {type(model).__name__}")
        self.model = model
        self.physics_rate_hz = float(physics_rate_hz)
        self.decimation = decimation_factor(self.physics_rate_hz, model.output_rate_hz)
        # fixed draw order: turn-on biases, then one seed per stream
        z_gyro = rng.standard_normal(3)
        z_accel = rng.standard_normal(3)
        seeds = rng.integers(0, 2**63 - 1, size=6, dtype=np.int64)
        streams = [np.random.default_rng(int(s)) for s in seeds]
        geometry = rng.standard_normal(18)  # drawn always: terms on or off, the order is fixed
        rates = (self.physics_rate_hz, model.output_rate_hz)
        self.gyro = _SensorChain(model.gyro, *rates, z_gyro, tuple(streams[:3]), "imu.gyro", geometry[:9])
        self.accel = _SensorChain(model.accel, *rates, z_accel, tuple(streams[3:]), "imu.accel", geometry[9:])
        self.n_seen = 0  # physics samples processed so far

    def _dtemp(self, start: int, n: int, temperature: ArrayLike | None) -> FloatArray | None:
        """Temperature minus reference at physics samples ``start .. start + n - 1``."""
        m = self.model
        if not m.has_temperature_terms:
            return None
        if temperature is None:
            t = (start + np.arange(n)) / self.physics_rate_hz
            temp = m.temperature_c + m.temperature_rate_c_per_s * t
        else:
            temp = np.broadcast_to(np.asarray(temperature, dtype=np.float64), (n,))
        return temp - m.temperature_ref_c

    def process(
        self,
        gyro_true: ArrayLike,
        accel_true: ArrayLike,
        quaternion: ArrayLike | None = None,
        temperature: ArrayLike | None = None,
        signal_cache: dict[Any, Any] | None = None,
    ) -> ImuOutput:
        """Process the next chunk of physics-rate samples.

        Parameters
        ----------
        gyro_true : (M, 3) array_like
            Ideal angular velocity in the IMU frame (rad/s).
        accel_true : (M, 3) array_like
            Ideal specific force in the IMU frame (m/s^2).
        quaternion : (M, 4) array_like, optional
            True attitude ``q_b^n`` (scalar first); required when ``model.earth_rate``.
        temperature : float or (M,) array_like, optional
            Sensor temperature (deg C); default: the model's profile.
        signal_cache : dict, optional
            Only for one call on a whole record (the first call, and no further ones): the filtered
            truth of each chain (which does not depend on the seed) is taken from it, or computed
            and stored in it, so several seeds measuring the same truth filter it once. The output
            is bit for bit the same with or without it. Pass the same ``temperature`` to every user.

        Returns
        -------
        ImuOutput
            The output samples whose physics index falls in this chunk.
        """
        g = np.asarray(gyro_true, dtype=np.float64)
        a = np.asarray(accel_true, dtype=np.float64)
        if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
            raise ValueError(f"gyro_true and accel_true must both be (M, 3), got {g.shape} and {a.shape}")
        n = g.shape[0]
        start = self.n_seen
        d = self.decimation
        first = (-start) % d
        local = np.arange(first, n, d, dtype=np.int64)  # output instants within the chunk
        q = None
        if self.model.earth_rate:
            if quaternion is None:
                raise ValueError("earth_rate needs the true attitude: pass quaternion (M, 4)")
            q = np.asarray(quaternion, dtype=np.float64)
            if q.shape != (n, 4):
                raise ValueError(f"quaternion must be ({n}, 4), got {q.shape}")
        if temperature is not None and np.ndim(temperature) not in (0, 1):
            raise ValueError("temperature must be a scalar or an (M,) array")
        if temperature is not None and np.ndim(temperature) == 1 and np.shape(temperature)[0] != n:
            raise ValueError(f"temperature must have {n} samples, got {np.shape(temperature)[0]}")
        if n == 0:
            empty = np.zeros((0, 3))
            idx0 = np.zeros(0, np.int64)
            return ImuOutput(empty, empty.copy(), idx0, np.zeros(0), empty.copy(), empty.copy())
        dtemp = self._dtemp(start, n, temperature)

        if signal_cache is not None and start != 0:
            raise ValueError("signal_cache is only for one call on a whole record")
        gyro_y = self._physics_to_output(
            self.gyro,
            g,
            a,
            q,
            dtemp,
            start,
            local,
            earth=self.model.earth_rate,
            label="gyro",
            signal_cache=signal_cache,
        )
        accel_y = self._physics_to_output(
            self.accel,
            a,
            None,
            None,
            dtemp,
            start,
            local,
            earth=False,
            label="accel",
            signal_cache=signal_cache,
        )

        dtemp_out = dtemp[local] if dtemp is not None else None
        gb = self.gyro.bias(local.size, dtemp_out)
        ab = self.accel.bias(local.size, dtemp_out)
        gyro_out = self.gyro.finish(gyro_y, gb)
        accel_out = self.accel.finish(accel_y, ab)
        self.n_seen += n
        idx = local + start
        zeros = np.zeros((local.size, 3))
        return ImuOutput(
            gyro=gyro_out,
            accel=accel_out,
            sample_index=idx,
            time=idx / self.physics_rate_hz,
            gyro_bias=gb if gb is not None else zeros,
            accel_bias=ab if ab is not None else zeros.copy(),
        )

    def _physics_to_output(
        self,
        ch: _SensorChain,
        x: FloatArray,
        f: FloatArray | None,
        q: FloatArray | None,
        dtemp: FloatArray | None,
        start: int,
        local: NDArray[np.int64],
        *,
        earth: bool,
        label: str,
        signal_cache: dict[Any, Any] | None,
    ) -> FloatArray:
        """Deterministic terms, internal sampling and noise, low-pass, latency and decimation of a chunk.

        The filter runs on the grid of physics samples whose global index is a multiple of
        ``ch.step`` (every sample without an internal rate); ``pos`` are the output instants'
        positions on this chunk's grid. The truth goes through the filter and the latency per
        signal channel (:meth:`_signal_channels`); the linear map is applied after it
        (:meth:`_SensorChain.mix`) and the internal white noise is added as its filtered value at the
        samples read (:class:`~testbench.simulation.chain_noise.ChainNoise`, the exact law of
        filtering it sample by sample). ``signal_cache`` keeps the filtered truth of a one-call record
        (see :meth:`ImuSimulator.process`).
        """
        lat = self.model.latitude_deg * math.pi / 180.0
        w_ie_n = EARTH_RATE * np.array([0.0, math.cos(lat), math.sin(lat)])
        if ch.sos is None and not ch.latency and ch.white_internal is None:
            # Deterministic terms act per sample: compute them only at the output instants.
            return ch.mix(self._signal_channels(ch, x, f, q, dtemp, local, w_ie_n, earth))
        if ch.step == 1:
            sel: slice | NDArray[np.int64] = slice(None)
            pos = local
        else:
            first = (-start) % ch.step
            sel = np.arange(first, x.shape[0], ch.step, dtype=np.int64)
            pos = (local - first) // ch.step
        n_grid = x.shape[0] if isinstance(sel, slice) else sel.size
        if n_grid == 0:  # no internal sample in this chunk (hence no output sample)
            return np.zeros((0, 3))
        key = (label, self._signal_signature(ch, earth, dtemp is not None))
        filtered = None if signal_cache is None else signal_cache.get(key)
        if filtered is None:
            channels = self._signal_channels(ch, x, f, q, dtemp, sel, w_ie_n, earth)
            filtered = {name: self._filter_channel(ch, name, c, pos) for name, c in channels.items()}
            if signal_cache is not None:
                signal_cache[key] = filtered
        y = ch.mix(filtered)
        if ch.noise is not None:
            # the grid sample each output reads (before the first one, the first: see latency)
            read = np.maximum((start + local) // ch.step - ch.latency, 0)
            y = y + ch.noise.sample(read) * ch.white_internal
        return y

    def _signal_signature(self, ch: _SensorChain, earth: bool, has_dtemp: bool) -> tuple[Any, ...]:
        """What the seed-independent (filtered truth) part of a chain depends on, besides the truth."""
        m = self.model
        temp = (m.temperature_c, m.temperature_rate_c_per_s, m.temperature_ref_c) if has_dtemp else None
        return (
            self.physics_rate_hz,
            self.decimation,
            None if ch.sos is None else ch.sos.tobytes(),
            ch.step,
            ch.latency,
            m.latitude_deg if earth else None,
            temp if ch.temp_scale is not None else None,
            ch.gsens is not None,
        )

    @staticmethod
    def _signal_channels(
        ch: _SensorChain,
        x: FloatArray,
        f: FloatArray | None,
        q: FloatArray | None,
        dtemp: FloatArray | None,
        sel: slice | NDArray[np.int64],
        w_ie_n: FloatArray,
        earth: bool,
    ) -> dict[str, FloatArray]:
        """The truth signals the chain filters, at the grid samples: ``x`` (plus Earth rate), and
        ``dT x`` (temperature scale) and ``f`` (g-sensitivity) where those terms are on.

        The drawn geometry and the fixed linear map are applied after the filter (:meth:`_SensorChain.mix`):
        the filter is linear and acts per axis, so filtering ``M x`` equals ``M`` times the filtered
        ``x``; the filtered truth then does not depend on the seed and is computed once per truth.
        """
        xs = x[sel]
        if earth:
            xs = xs + nav_to_body(q[sel], w_ie_n)
        out = {"x": xs}
        if ch.temp_scale is not None and dtemp is not None:
            out["tx"] = xs * dtemp[sel][:, None]
        if ch.gsens is not None and f is not None:
            out["f"] = f[sel]
        return out

    @staticmethod
    def _filter_channel(ch: _SensorChain, name: str, c: FloatArray, pos: NDArray[np.int64]) -> FloatArray:
        """Low-pass (state from the first sample's steady state), latency and the output instants."""
        if ch.sos is not None:
            from scipy import signal  # where used: it imports scipy.stats (see the module imports)

            zi = ch.zi.get(name)
            if zi is None:  # steady state of the first sample: no start transient of the signal
                zi = signal.sosfilt_zi(ch.sos)[:, :, None] * c[0][None, None, :]
            c, ch.zi[name] = signal.sosfilt(ch.sos, c, axis=0, zi=zi)
        if ch.latency:
            buf = ch.delay_buf.get(name)
            if buf is None:  # before the first sample the output holds the first sample
                buf = np.repeat(c[:1], ch.latency, axis=0)
            ext = np.concatenate([buf, c])  # ext[i] is grid position (i - L) of this chunk
            ch.delay_buf[name] = ext[-ch.latency :]
            return ext[pos]  # output at grid position p reads p - L, i.e. ext[p]
        return c[pos]


def simulate_imu(
    model: ImuModel,
    gyro_true: ArrayLike,
    accel_true: ArrayLike,
    physics_rate_hz: float,
    rng: np.random.Generator,
    quaternion: ArrayLike | None = None,
    temperature: ArrayLike | None = None,
) -> ImuOutput:
    """One-shot IMU simulation of a whole physics-rate record (see :class:`ImuSimulator`)."""
    return ImuSimulator(model, physics_rate_hz, rng).process(gyro_true, accel_true, quaternion, temperature)


__all__ = [
    "ALLAN_TIME_CONSTANTS",
    "BIAS_INSTABILITY_FLOOR",
    "CHAIN_DECAY",
    "EARTH_RATE",
    "NONNEGATIVE_VEC_FIELDS",
    "ImuModel",
    "ImuOutput",
    "ImuSimulator",
    "SensorModel",
    "chain_impulse_response",
    "decimation_factor",
    "finite_float",
    "gauss_markov_terms",
    "imu_sample_index",
    "lowpass_sos",
    "mat3",
    "rotation_matrix",
    "simulate_imu",
    "vec3",
]
