"""IMU presets: ``ideal``, ``paper-3dm-e10a`` (the paper's sensor with its own output chain, calibrated
to Table 2), ``paper-3dm-e10a-white`` (the same calibration read as white noise at 20 Hz) and
``mpu-6050``.

Every number below carries its source or says that it is an assumption. Units are SI (rad/s,
m/s^2); the conversions from datasheet units are written out.

What the paper gives (Chen et al. 2019)
---------------------------------------
Section 5.1 levels the table, warms it up for 2 h, then logs 430 s at 20 Hz and reports the raw
static gyro RMSE against the true (zero) rate, Table 2 raw column: x 0.00106, y 0.00153,
z 0.00132 rad/s. Section 5.2 swings the main axis +-20 deg at 5 deg/s (a sinusoid of peak rate
5 deg/s here, RMS 3.54 deg/s = 0.0617 rad/s) about the sensor's x axis; Table 4 raw column:
x 0.15818, y 0.00208, z 0.00223 rad/s. Table 1 gives only "gyro bias stability 0.03 deg/s" and
"accel bias stability 0.03 g" (the latter unusable as printed, design.md 4.8). Nothing about the
part's internal sampling, filter, bandwidth or alignment.

``paper-3dm-e10a`` -- a 20 Hz AHRS with its own output chain
------------------------------------------------------------
A MEMS AHRS samples its sensors far faster than it reports, low-passes digitally and decimates,
so its output error is correlated from sample to sample (not white at 20 Hz). Assumptions:

1. *Output chain* (:attr:`~testbench.simulation.imu_model.SensorModel.internal_rate_hz`): internal
   sampling at 1 kHz, digital low-pass = 2nd-order Butterworth at 5 Hz (``scipy.signal.butter(2,
   5, fs=1000)``, -3 dB at 5 Hz, -12.3 dB at the 10 Hz Nyquist of the 20 Hz output, group delay
   45 ms at DC), decimation 50:1 to 20 Hz. Source of the class: the MPU-6050 (register map
   RM-MPU-6000A, SMPLRT_DIV / CONFIG) samples its gyro at 1 kHz whenever its digital low-pass is
   on, and offers a 5 Hz setting, the one below the 10 Hz Nyquist of a 20 Hz output (its 10 Hz
   setting sits on it). The 3DM-E10A's own filter is not published: 5 Hz = f_out / 4 is an
   assumption. With it the static gyro error has lag-1 autocorrelation 0.44 at 20 Hz (white
   reading: 0.00).
2. *White noise N* takes what the biases leave of Table 2, per axis (item 5).
3. *Turn-on bias*: the residual of a zero-rate capture after the 2 h warm-up (the 3DM family's
   "capture gyro bias" command averages the still gyro for 1 .. 30 s): a 10 s capture leaves the
   white-noise mean ``N / sqrt(10 s)`` 1-sigma, about 1e-4 rad/s (0.006 deg/s), drawn per run:
   9.4 % of the Table 2 RMSE in amplitude (0.9 % of RMSE^2), inside the bound the white reading
   derives from RW-RLS (its item 1). Table 1's 0.03 deg/s is read as a data-sheet limit, as there.
4. *In-run bias*: bias instability B = 0.003 deg/s over 1 .. 100 s (3 Gauss-Markov terms), as in
   the white reading (item 2 there).
5. *Calibration*: ``E[RMSE^2] = N^2 (f_int sum h^2 + 1 / T_c) + sum_i s_i^2`` with ``h`` the
   filter's impulse response at f_int (``f_int sum h^2 = 11.1 Hz``, against 20 Hz for white noise
   at 20 Hz), ``T_c`` = 10 s and ``s_i = B sqrt(ln 10 / pi)``; solved for N per axis
   (:func:`calibrated_chain_noise_density`): N = 3.158e-4, 4.565e-4, 3.936e-4 rad/s/sqrt(Hz). The
   Allan deviation at tau >= 1 s still reads N (the filter passes the low frequencies).
6. *Misalignment and cross-axis coupling* of the gyro triad, drawn per run: the paper's raw
   RMSE on its non-swing axes grows from static to swing, by ``sqrt(T4^2 - T2^2)`` = 1.41e-3
   (y) and 1.80e-3 (z) rad/s, i.e. 2.28 % and 2.91 % of the RMS swing rate -- a coupling of the
   swing into the other axes; RMS over the two, c = 2.62 %. Cross-axis sensitivity (non-orthogonality)
   sigma 2/3 % per element (the +-2 % of MEMS gyros of this class, e.g. the MPU-6050, read as
   3 sigma like the ``mpu-6050`` preset) and a misalignment of the gyro triad relative to the
   IMU site frame of sigma ``sqrt(c^2 - (2/3 %)^2)`` = 1.45 deg per angle, so the expected coupling
   into each axis is c (:func:`paper_swing_coupling`). The accelerometer is the AHRS's level
   reference and the site frame is its frame: no misalignment or drawn cross-axis there (Table 1's
   +-0.1 deg static accuracy bounds it).

Accelerometer (nothing usable in the paper; consumer grade): same chain (1 kHz, 5 Hz, 2nd order);
noise density 150 ug/sqrt(Hz) (cf. 400 ug/sqrt(Hz) of the MPU-6050 below; 500 ug per 20 Hz
sample through the chain, 671 ug in the white reading); turn-on bias 3 mg 1-sigma per axis (a
3 mg horizontal bias tilts the accelerometer level by 0.17 deg, the size of the complementary
filter's static mean errors in Table 3); bias instability 0.03 mg over 1 .. 100 s (reading the
printed "0.03 g" as a misprint of 0.03 mg -- an assumption, not a source).

``paper-3dm-e10a-white`` -- the white-noise reading (the ``paper-3dm-e10a`` of before issue 10)
---------------------------------------------------------------------------------------------
Bit for bit the earlier preset: white noise added *after* decimation, so the error is white at
20 Hz; no turn-on bias, no misalignment. Assumptions (gyro):

1. *No turn-on bias / fixed offset in the raw RMSE.* Evidence from the paper itself: random-weighted
   RLS lowers the RMSE to 54 % of raw (0.00057 vs 0.00106 rad/s on x). A smoother cannot remove a
   constant offset against the truth, so any offset is at most the RW-RLS residual, and the raw
   RMSE is noise dominated. Physically: after the 2 h warm-up the AHRS's own zero-rate capture
   removed the offset. ``turn_on_bias_sigma = bias_mean = 0``.
2. *Bias instability B = 0.003 deg/s* (10.8 deg/h) with correlation times 1 .. 100 s (3 Gauss-Markov
   terms). Table 1's 0.03 deg/s is read as a conservative data-sheet limit (Chinese GJB practice
   quotes bias stability as the 1-sigma of 10 s averages; our white noise alone gives 0.004 to
   0.006 deg/s for 10 s averages, inside that limit). B = 0.03 deg/s would make the bias processes
   alone 7.8e-4 rad/s RMS, 0.5 to 0.73 x the Table 2 figures, and -- being nearly constant over
   430 s -- a seed-to-seed RMSE spread of tens of percent. One tenth of it keeps them at
   7.8e-5 rad/s, 5 to 7.3 % of the RMSE in amplitude (<= 0.54 % of RMSE^2).
3. *White noise takes the rest*, per axis: with stationary processes the expected mean square of
   the static output against truth is ``E[RMSE^2] = N^2 f_out + sum_i s_i^2`` (white variance plus
   the Gauss-Markov variances ``s_i = B sqrt(ln 10 / pi)``, see
   :func:`testbench.simulation.imu_model.gauss_markov_terms`), so ``N = sqrt(RMSE_T2^2 - sum_i s_i^2) /
   sqrt(f_out)``
   with f_out = 20 Hz. This gives N = 2.364e-4, 3.417e-4, 2.946e-4 rad/s/sqrt(Hz)
   (0.0135, 0.0196, 0.0169 deg/s/sqrt(Hz) -- consumer-MEMS grade).
   Calibrated at 20 Hz: at another output rate the per-sample RMSE scales with sqrt(f_out).
4. No random walk, scale/cross-axis errors, g-sensitivity, range or quantisation: none is given and
   none affects a static level test (a 16-bit quantiser at +-300 deg/s would add only 4.6e-5 rad/s
   LSB/sqrt(12)). Anti-alias 2nd-order Butterworth at 8 Hz (below the 10 Hz Nyquist of 20 Hz) on
   the signal only.

Accelerometer: as above, but its white noise too is added at 20 Hz after the 8 Hz filter.

``mpu-6050`` -- TDK InvenSense MPU-6000/MPU-6050 Product Specification PS-MPU-6000A-00 rev 3.4
--------------------------------------------------------------------------------------------
Datasheet figures used (section 6.1 gyroscope, 6.2 accelerometer, typical at 25 deg C):

- gyro full scale +-250 deg/s (FS_SEL=0), sensitivity 131 LSB/(deg/s) -> LSB 1/131 deg/s;
  rate noise spectral density 0.005 deg/s/sqrt(Hz); initial ZRO tolerance +-20 deg/s;
  ZRO variation over temperature +-20 deg/s (-40 .. +85 deg C); sensitivity scale factor tolerance
  +-3 %; scale factor variation over temperature +-2 %; cross-axis sensitivity +-2 %;
  linear acceleration sensitivity 0.1 deg/s/g; low-pass filter programmable 5 .. 256 Hz.
- accel full scale +-2 g (AFS_SEL=0), 16384 LSB/g; power spectral density 400 ug/sqrt(Hz);
  zero-g initial calibration tolerance +-50 mg (x, y), +-80 mg (z); zero-g change vs temperature
  +-35 mg (x, y), +-60 mg (z) over 0 .. 70 deg C; sensitivity change vs temperature +-0.02 %/deg C;
  initial calibration (scale) tolerance +-3 %; cross-axis sensitivity +-2 %; low-pass 5 .. 260 Hz.

Mapping decisions: a "+-" tolerance is read as a 3-sigma bound (turn-on bias sigma = tol / 3);
temperature coefficients = (tolerance over the range / span) / 3; scale factor and cross-axis are
fixed values of one representative unit inside the tolerance (not drawn per run). The datasheet
gives no bias instability or random walk: B_gyro = 0.002 deg/s (7.2 deg/h) and B_accel = 0.05 mg
over 1 .. 1000 s are assumptions typical of this part class; random walk 0. The anti-alias filter is
the 5 Hz setting of the programmable low-pass (modelled as a 2nd-order Butterworth, which has a
different delay from InvenSense's filter).
"""

from __future__ import annotations

import math
from dataclasses import replace

from filters.conventions import STANDARD_GRAVITY
from testbench.core.errors import ConfigError
from testbench.simulation.imu_model import ImuModel, SensorModel, gauss_markov_terms

DEG = math.pi / 180.0
MG = 1e-3 * STANDARD_GRAVITY
UG = 1e-6 * STANDARD_GRAVITY

#: Paper Table 2, raw column: static gyro RMSE against truth (rad/s), x, y, z.
PAPER_TABLE2_RAW_RMSE = (0.00106, 0.00153, 0.00132)
#: Paper output rate and static record length (section 5.1).
PAPER_OUTPUT_RATE_HZ = 20.0
PAPER_STATIC_DURATION_S = 430.0

#: Paper Table 4, raw column: swing gyro RMSE (rad/s), the paper's sensor axes x (swing), y, z.
PAPER_TABLE4_RAW_RMSE = (0.15818, 0.00208, 0.00223)
#: Peak rate of the swing (section 5.2), read as a sinusoid: RMS = peak / sqrt(2).
PAPER_SWING_PEAK_RATE_DEG_S = 5.0

_PAPER_GYRO_B = 0.003 * DEG
_PAPER_GYRO_TAU = (1.0, 100.0)
#: Internal sampling rate and digital low-pass of the chain preset (assumptions, module doc item 1).
PAPER_INTERNAL_RATE_HZ = 1000.0
PAPER_CHAIN_BANDWIDTH_HZ = 5.0
PAPER_CHAIN_FILTER_ORDER = 2
#: Length of the zero-rate capture whose residual is the turn-on bias (s; module doc item 3).
PAPER_BIAS_CAPTURE_S = 10.0
#: 1-sigma cross-axis sensitivity of the gyro (the +-2 % of this MEMS class as 3 sigma).
PAPER_GYRO_CROSS_AXIS_SIGMA = 0.02 / 3.0


def calibrated_noise_density(
    rmse: tuple[float, float, float],
    bias_instability: float,
    tau_range_s: tuple[float, float],
    output_rate_hz: float,
) -> tuple[float, float, float]:
    """White-noise density that makes the expected static RMSE equal ``rmse`` per axis.

    ``E[RMSE^2] = N^2 f_out + sum_i s_i^2`` for zero-mean stationary bias processes, hence
    ``N = sqrt(rmse^2 - sum_i s_i^2) / sqrt(f_out)``.
    """
    _, sig = gauss_markov_terms((bias_instability,) * 3, tau_range_s)
    var_gm = float((sig[:, 0] ** 2).sum())
    out = []
    for r in rmse:
        white = r * r - var_gm
        if white <= 0.0:
            raise ValueError("bias instability alone exceeds the target RMSE")
        out.append(math.sqrt(white / output_rate_hz))
    return tuple(out)  # type: ignore[return-value]


def calibrated_chain_noise_density(
    rmse: tuple[float, float, float], sensor: SensorModel, output_rate_hz: float, capture_s: float
) -> tuple[float, float, float]:
    """White-noise density for a sensor whose noise passes its output chain, per axis.

    With the turn-on bias the residual of a ``capture_s`` zero-rate capture (``N / sqrt(T_c)``)
    and zero-mean stationary bias processes, ``E[RMSE^2] = N^2 (c_w + 1 / T_c) + sum_i s_i^2``,
    where ``c_w = white_sigma(f_out)^2 / N^2 = f_int sum h^2``; hence
    ``N = sqrt((rmse^2 - sum_i s_i^2) / (c_w + 1 / T_c))``. ``sensor`` gives the chain and ``B``.
    """
    unit = replace(sensor, noise_density=(1.0, 1.0, 1.0)).white_sigma(output_rate_hz) ** 2
    _, sig = gauss_markov_terms(sensor.bias_instability, sensor.bias_instability_tau_s)
    var_gm = (sig**2).sum(axis=0)
    out = []
    for r, c_w, v in zip(rmse, unit, var_gm, strict=True):
        white = r * r - float(v)
        if white <= 0.0:
            raise ValueError("bias instability alone exceeds the target RMSE")
        out.append(math.sqrt(white / (float(c_w) + 1.0 / capture_s)))
    return tuple(out)  # type: ignore[return-value]


def paper_swing_coupling() -> float:
    """RMS coupling of the swing into the paper's non-swing axes (fraction of the swing rate).

    ``c = sqrt(mean_{y,z}(T4^2 - T2^2)) / rms(swing rate)``: the growth of the raw RMSE from the
    static (Table 2) to the swing test (Table 4) on the paper's y and z rows, added in quadrature.
    """
    growth2 = [
        t4 * t4 - t2 * t2 for t2, t4 in zip(PAPER_TABLE2_RAW_RMSE[1:], PAPER_TABLE4_RAW_RMSE[1:], strict=True)
    ]
    rms_rate = PAPER_SWING_PEAK_RATE_DEG_S * DEG / math.sqrt(2.0)
    return math.sqrt(sum(growth2) / len(growth2)) / rms_rate


def _ideal() -> ImuModel:
    return ImuModel(name="ideal", gyro=SensorModel(), accel=SensorModel(), output_rate_hz=20.0)


def _paper_white() -> ImuModel:
    gyro = SensorModel(
        noise_density=calibrated_noise_density(
            PAPER_TABLE2_RAW_RMSE, _PAPER_GYRO_B, _PAPER_GYRO_TAU, PAPER_OUTPUT_RATE_HZ
        ),
        bias_instability=(_PAPER_GYRO_B,) * 3,
        bias_instability_tau_s=_PAPER_GYRO_TAU,
        bandwidth_hz=8.0,
    )
    accel = SensorModel(
        noise_density=(150.0 * UG,) * 3,
        turn_on_bias_sigma=(3.0 * MG,) * 3,
        bias_instability=(0.03 * MG,) * 3,
        bias_instability_tau_s=(1.0, 100.0),
        bandwidth_hz=8.0,
    )
    return ImuModel(name="paper-3dm-e10a-white", gyro=gyro, accel=accel, output_rate_hz=PAPER_OUTPUT_RATE_HZ)


def _paper() -> ImuModel:
    return paper_preset_at_bandwidth(PAPER_CHAIN_BANDWIDTH_HZ)


def paper_preset_at_bandwidth(bandwidth_hz: float) -> ImuModel:
    """The ``paper-3dm-e10a`` preset with its output chain's low-pass at ``bandwidth_hz``, the gyro
    noise density recalibrated so the static raw RMSE still matches Table 2 (only the correlation of
    the error changes): the readings study's bandwidth-sensitivity rows. ``bandwidth_hz = 5`` is the
    shipped preset (the assumed f_out / 4), bit for bit."""
    chain = {
        "internal_rate_hz": PAPER_INTERNAL_RATE_HZ,
        "bandwidth_hz": float(bandwidth_hz),
        "filter_order": PAPER_CHAIN_FILTER_ORDER,
    }
    template = SensorModel(
        bias_instability=(_PAPER_GYRO_B,) * 3, bias_instability_tau_s=_PAPER_GYRO_TAU, **chain
    )
    n = calibrated_chain_noise_density(
        PAPER_TABLE2_RAW_RMSE, template, PAPER_OUTPUT_RATE_HZ, PAPER_BIAS_CAPTURE_S
    )
    c = paper_swing_coupling()
    misalign_deg = math.sqrt(c * c - PAPER_GYRO_CROSS_AXIS_SIGMA**2) / DEG
    gyro = replace(
        template,
        noise_density=n,
        turn_on_bias_sigma=tuple(v / math.sqrt(PAPER_BIAS_CAPTURE_S) for v in n),
        misalignment_sigma_deg=(misalign_deg,) * 3,
        cross_axis_sigma=(PAPER_GYRO_CROSS_AXIS_SIGMA,) * 3,
    )
    accel = SensorModel(
        noise_density=(150.0 * UG,) * 3,
        turn_on_bias_sigma=(3.0 * MG,) * 3,
        bias_instability=(0.03 * MG,) * 3,
        bias_instability_tau_s=(1.0, 100.0),
        **chain,
    )
    name = (
        "paper-3dm-e10a" if bandwidth_hz == PAPER_CHAIN_BANDWIDTH_HZ else f"paper-3dm-e10a@{bandwidth_hz:g}Hz"
    )
    return ImuModel(name=name, gyro=gyro, accel=accel, output_rate_hz=PAPER_OUTPUT_RATE_HZ)


def _mpu6050() -> ImuModel:
    g = STANDARD_GRAVITY
    gyro = SensorModel(
        noise_density=(0.005 * DEG,) * 3,  # 0.005 deg/s/sqrt(Hz)
        bias_instability=(0.002 * DEG,) * 3,  # assumption (not in the datasheet)
        bias_instability_tau_s=(1.0, 1000.0),
        turn_on_bias_sigma=(20.0 / 3.0 * DEG,) * 3,  # initial ZRO +-20 deg/s as 3 sigma
        scale_factor_ppm=(10000.0, -10000.0, 5000.0),  # one unit inside +-3 %
        cross_axis=((0.0, 0.01, -0.005), (-0.008, 0.0, 0.006), (0.004, -0.007, 0.0)),  # inside +-2 %
        g_sensitivity=tuple(
            tuple((0.1 * DEG / g) if i == j else 0.0 for j in range(3)) for i in range(3)
        ),  # 0.1 deg/s/g
        range=(250.0 * DEG,) * 3,
        resolution=(DEG / 131.0,) * 3,
        bandwidth_hz=5.0,
        temp_bias_coeff=(20.0 / 125.0 / 3.0 * DEG,) * 3,  # +-20 deg/s over 125 K, as 3 sigma
        temp_scale_ppm_per_k=(20000.0 / 125.0 / 3.0,) * 3,  # +-2 % over 125 K, as 3 sigma
    )
    accel = SensorModel(
        noise_density=(400.0 * UG,) * 3,  # 400 ug/sqrt(Hz)
        bias_instability=(0.05 * MG,) * 3,  # assumption (not in the datasheet)
        bias_instability_tau_s=(1.0, 1000.0),
        turn_on_bias_sigma=(50.0 / 3.0 * MG, 50.0 / 3.0 * MG, 80.0 / 3.0 * MG),  # zero-g tolerance / 3
        scale_factor_ppm=(-8000.0, 6000.0, 10000.0),  # one unit inside +-3 %
        cross_axis=((0.0, -0.006, 0.008), (0.005, 0.0, -0.004), (-0.007, 0.009, 0.0)),  # inside +-2 %
        range=(2.0 * g,) * 3,
        resolution=(g / 16384.0,) * 3,
        bandwidth_hz=5.0,
        temp_bias_coeff=(35.0 / 70.0 / 3.0 * MG, 35.0 / 70.0 / 3.0 * MG, 60.0 / 70.0 / 3.0 * MG),
        temp_scale_ppm_per_k=(200.0 / 3.0,) * 3,  # +-0.02 %/K as 3 sigma
    )
    return ImuModel(name="mpu-6050", gyro=gyro, accel=accel, output_rate_hz=20.0)


_BUILDERS = {
    "ideal": _ideal,
    "paper-3dm-e10a": _paper,
    "paper-3dm-e10a-white": _paper_white,
    "mpu-6050": _mpu6050,
}

#: Names accepted by :func:`get_preset` (and the command line's ``--imu``).
PRESETS: tuple[str, ...] = tuple(_BUILDERS)


def get_preset(name: str, key: str = "imu.preset") -> ImuModel:
    """The named preset; :class:`ConfigError` (at ``key``) for an unknown name."""
    if not isinstance(name, str) or name not in _BUILDERS:
        raise ConfigError(key, f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
    return _BUILDERS[name]()
