"""Compiled (numba, ``cache=True``, no ``fastmath``) re-implementation of x-io Fusion's AHRS update
as imufusion 1.3.3 runs it: ``FusionAhrsUpdateNoMagnetometer`` (Fusion/FusionAhrs.c of the 1.3.3
sdist) one sample after the other, the quaternion read back after each (``get_quaternion``).

It is a line-by-line transcription of the C in **single precision**, as the C computes it:

- every ``float`` is a float32 (inputs cast from float64 by NumPy's round-to-nearest, as
  imufusion's ``PyArray_FROM_OTF(..., NPY_FLOAT, NPY_ARRAY_FORCECAST)``); constants are
  ``np.float32`` (``0.5f``, ``1.0f``, ``-1.0f``, ``(float) M_PI / 180.0f``), so no operation is
  promoted to double; the C has no double promotion on this path (``M_PI`` is cast to ``float``
  before the division, every literal carries ``f``);
- the Python build defines ``FUSION_USE_NORMAL_SQRT`` (the sdist's setup.py), so the vector and
  quaternion normalisations are ``v * (1.0f / sqrtf(|v|^2))`` -- not Fusion's fast inverse square
  root -- with ``|v|^2`` summed left to right (``FusionVectorSum(FusionVectorHadamard(v, v))``);
- the wheel's object code has no fused multiply-add (x86-64 baseline, no ``vfmadd``) and LLVM
  contracts nothing without ``fastmath``: each ``a * b + c`` rounds twice in both;
- ``atan2f``, ``sinf`` and ``cosf`` (the startup's heading hold, ``FusionAhrsSetHeading``) are
  glibc's in both: numba lowers float32 ``math.atan2`` / ``sin`` / ``cos`` to the same libm calls
  (the wheel calls ``sincosf``, which glibc computes with the ``sinf`` / ``cosf`` algorithm);
- ``powf(x, 2)`` in the settings is compiled to ``x * x`` (the wheel imports no ``powf``);
- the ``+ FUSION_VECTOR_ZERO`` heading feedback (no magnetometer) is added as in the C (it turns a
  ``-0.0`` into ``+0.0``).

The filter state carried from one chunk to the next (:func:`initial_state`, a float64 (8,) array
holding float32 and int32 values exactly) is what ``FusionAhrs`` keeps between updates and reads
again: the quaternion, the startup flag and ramped gain, the acceleration recovery trigger and
threshold. The rest of the C struct is recomputed before use each sample (the accelerometer
residual, the ignored flags) or only reported (overrange recovery flag). So feeding consecutive
chunks equals one call. The settings' derived constants are :func:`fusion_settings`
(``FusionAhrsSetSettings``). tests/test_fusion_kernel.py checks the kernel against imufusion's
``Ahrs`` to its float32 rounding spread (bit for bit with the x86-64 wheel measured, a property of
that build; tests/README.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import NDArray

_F0 = np.float32(0.0)
_HALF = np.float32(0.5)
_ONE = np.float32(1.0)
_MINUS_ONE = np.float32(-1.0)
#: ``(float) M_PI / 180.0f`` (FusionDegreesToRadians' factor).
_DEG_TO_RAD = np.float32(np.float32(math.pi) / np.float32(180.0))
#: ``FusionDegreesToRadians(0.5f)``: the gyroscope's half-rate factor.
_HALF_DEG_TO_RAD = np.float32(_HALF * _DEG_TO_RAD)
#: ``INITIAL_STARTUP_GAIN`` and ``STARTUP_PERIOD`` (s) of FusionAhrs.c.
_INITIAL_STARTUP_GAIN = np.float32(10.0)
_STARTUP_PERIOD = np.float32(3.0)
_OVERRANGE_FRACTION = np.float32(0.98)
_FLT_MAX = np.float32(np.finfo(np.float32).max)

#: Layout of the state array: quaternion w, x, y, z; startup gain; startup flag; acceleration
#: recovery trigger; acceleration recovery threshold.
STATE_SIZE = 8


@njit(cache=True)
def fusion_settings(sample_rate, gain, gyroscope_range, acceleration_rejection, rejection_timeout):  # type: ignore[no-untyped-def]
    """``FusionAhrsSetSettings`` (float32 arguments): ``(sample_period, startup_gain_rate,
    overrange_enabled, overrange_threshold, acceleration_rejection, rejection_timeout)``.

    ``acceleration_rejection`` is ``(0.5 sin(angle))^2`` (``FLT_MAX`` when off, or when ``gain`` or
    the timeout is zero); ``rejection_timeout`` is in samples, ``(int32_t) (rate * timeout)``.
    """
    sample_period = _ONE / sample_rate
    startup_gain_rate = ((_INITIAL_STARTUP_GAIN - gain) / _STARTUP_PERIOD) * sample_period
    overrange_enabled = gyroscope_range > _F0
    overrange_threshold = _OVERRANGE_FRACTION * gyroscope_range
    if acceleration_rejection == _F0:
        rejection = _FLT_MAX
    else:
        s = _HALF * math.sin(acceleration_rejection * _DEG_TO_RAD)
        rejection = s * s  # powf(s, 2), compiled to s * s
    timeout = int(sample_rate * rejection_timeout)
    if gain == _F0 or rejection_timeout == _F0:
        rejection = _FLT_MAX
    return sample_period, startup_gain_rate, overrange_enabled, overrange_threshold, rejection, timeout


def initial_state(q0: NDArray[np.float64], rejection_timeout: int) -> NDArray[np.float64]:
    """The state after ``Ahrs()``, ``set_settings`` and ``set_quaternion(q0)``: startup on, gain 10,
    trigger 0, threshold ``rejection_timeout``; ``q0`` rounded to float32 (imufusion's cast)."""
    state = np.zeros(STATE_SIZE)
    state[:4] = np.asarray(q0, dtype=np.float64).astype(np.float32)
    state[4] = _INITIAL_STARTUP_GAIN
    state[5] = 1.0
    state[6] = 0.0
    state[7] = float(rejection_timeout)
    return state


@njit(cache=True)
def fusion_imu(  # type: ignore[no-untyped-def]
    gyr,
    acc,
    state,
    periods,
    gain,
    startup_gain_rate,
    overrange_enabled,
    overrange_threshold,
    acceleration_rejection,
    rejection_timeout,
    q_out,
    start,
):
    """``FusionAhrsUpdateNoMagnetometer(gyr[k], acc[k])`` then ``q_out[k] = quaternion`` for
    ``k = start .. n-1``; ``gyr`` in deg/s and ``acc`` in g, both float32 (n, 3); ``state``
    (:data:`STATE_SIZE`,) updated in place; the settings from :func:`fusion_settings`.

    ``periods`` (float32) is the sample period: one value (the settings' ``samplePeriod``, uniform
    sampling) or one per sample, ``FusionAhrsSetSamplePeriod(ahrs, periods[k])`` before each update
    (imufusion's ``Ahrs.set_sample_period``; it sets only the period: the startup ramp and the
    rejection timeout keep counting samples of the settings' rate, as in the C)."""
    # the settings are float32 values (a float64 argument, e.g. fusion_settings' result back from
    # Python, holds them exactly): cast so that no operation below runs in double
    gain = np.float32(gain)
    per_sample = periods.shape[0] != 1
    sample_period = np.float32(periods[0])
    startup_gain_rate, overrange_threshold = np.float32(startup_gain_rate), np.float32(overrange_threshold)
    acceleration_rejection = np.float32(acceleration_rejection)
    qw, qx, qy, qz = np.float32(state[0]), np.float32(state[1]), np.float32(state[2]), np.float32(state[3])
    startup_gain = np.float32(state[4])
    startup = state[5] != 0.0
    trigger = int(state[6])
    threshold = int(state[7])
    for k in range(start, gyr.shape[0]):
        if per_sample:
            sample_period = np.float32(periods[k])
        gx, gy, gz = gyr[k, 0], gyr[k, 1], gyr[k, 2]
        ax, ay, az = acc[k, 0], acc[k, 1], acc[k, 2]
        # Overrange: SoftRestart keeps the quaternion, restarts the rest
        if overrange_enabled and not (
            abs(gx) <= overrange_threshold
            and abs(gy) <= overrange_threshold
            and abs(gz) <= overrange_threshold
        ):
            startup = True
            startup_gain = _INITIAL_STARTUP_GAIN
            trigger = 0
            threshold = rejection_timeout
        # Startup: ramp the gain down
        if startup:
            startup_gain = startup_gain - startup_gain_rate
            if startup_gain > gain:
                gain_k = startup_gain
            else:
                startup = False
                gain_k = gain
        else:
            gain_k = gain
        hgx, hgy, hgz = gx * _HALF_DEG_TO_RAD, gy * _HALF_DEG_TO_RAD, gz * _HALF_DEG_TO_RAD
        # HalfGravity (NWU / ENU): third column of the transposed rotation matrix, scaled by 0.5
        vx = qx * qz - qw * qy
        vy = qy * qz + qw * qx
        vz = qw * qw - _HALF + qz * qz
        # HalfInclinationFeedback
        fx, fy, fz = _F0, _F0, _F0
        if not (ax == _F0 and ay == _F0 and az == _F0):
            inv = _ONE / math.sqrt(ax * ax + ay * ay + az * az)
            sx, sy, sz = ax * inv, ay * inv, az * inv
            cx = sy * vz - sz * vy  # Residual(sensor, reference)
            cy = sz * vx - sx * vz
            cz = sx * vy - sy * vx
            if sx * vx + sy * vy + sz * vz > _F0:
                rx, ry, rz = cx, cy, cz
            elif cx == _F0 and cy == _F0 and cz == _F0:
                rx, ry, rz = _F0, _F0, _F0
            else:
                inv = _ONE / math.sqrt(cx * cx + cy * cy + cz * cz)
                rx, ry, rz = cx * inv, cy * inv, cz * inv
            ignored = True
            if startup or (rx * rx + ry * ry + rz * rz <= acceleration_rejection):
                ignored = False
                trigger -= 9
            else:
                trigger += 1
            if trigger > threshold:  # acceleration recovery
                threshold = 0
                ignored = False
            else:
                threshold = rejection_timeout
            if trigger < 0:  # Clamp(trigger, 0, rejectionTimeout)
                trigger = 0
            elif trigger > rejection_timeout:
                trigger = rejection_timeout
            if not ignored:
                fx, fy, fz = rx, ry, rz
        # + HalfHeadingFeedback (zero without a magnetometer)
        fx, fy, fz = fx + _F0, fy + _F0, fz + _F0
        wx = (hgx + fx * gain_k) * sample_period
        wy = (hgy + fy * gain_k) * sample_period
        wz = (hgz + fz * gain_k) * sample_period
        # q + q (x) [0, w], then FusionQuaternionNormalise
        dw = -qx * wx - qy * wy - qz * wz
        dx = qw * wx + qy * wz - qz * wy
        dy = qw * wy - qx * wz + qz * wx
        dz = qw * wz + qx * wy - qy * wx
        qw, qx, qy, qz = qw + dw, qx + dx, qy + dy, qz + dz
        inv = _ONE / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw * inv, qx * inv, qy * inv, qz * inv
        if startup:  # FusionAhrsSetHeading(ahrs, 0.0f)
            yaw = math.atan2(qw * qz + qx * qy, _HALF - qy * qy - qz * qz)
            half = _HALF * (yaw - _F0 * _DEG_TO_RAD)
            aw, az_ = math.cos(half), _MINUS_ONE * math.sin(half)
            ax_, ay_ = _F0, _F0
            pw = aw * qw - ax_ * qx - ay_ * qy - az_ * qz
            px = aw * qx + ax_ * qw + ay_ * qz - az_ * qy
            py = aw * qy - ax_ * qz + ay_ * qw + az_ * qx
            pz = aw * qz + ax_ * qy - ay_ * qx + az_ * qw
            qw, qx, qy, qz = pw, px, py, pz
        q_out[k, 0] = qw
        q_out[k, 1] = qx
        q_out[k, 2] = qy
        q_out[k, 3] = qz
    state[0], state[1], state[2], state[3] = qw, qx, qy, qz
    state[4] = startup_gain
    state[5] = 1.0 if startup else 0.0
    state[6] = trigger
    state[7] = threshold
