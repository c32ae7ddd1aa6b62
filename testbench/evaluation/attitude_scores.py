"""Frame-free attitude scores: tilt and heading error, roll/pitch only where they are defined.

These are the scores of the public API (:func:`testbench.score`) and of every estimator's
``scores`` entry in ``metrics.json`` (the same function on the same arrays, so the two are equal).

Definitions (each angle in degrees; ``C`` is ``C_b^n`` of :mod:`filters.conventions`):

- **tilt error**: the angle between the estimated and the true direction of gravity in the body
  frame, ``angle(C_est^T e_z, C_true^T e_z)`` (``atan2(|a x b|, a . b)``). It does not depend on
  heading or on any Euler sequence and is defined at every attitude (at 90 deg pitch too).
- **heading error**: the rotation about the navigation frame's vertical of the nav-frame error
  ``E = C_est C_true^T`` (its swing-twist twist angle about ``e_z``: ``2 atan2(e_z, e_w)`` of
  ``e = q_est q_true^*``, wrapped to [-180, 180)), positive counter-clockwise seen from above. Its
  least-squares slope over the scored window is the heading drift (deg/s).
- **roll / pitch error** (paper eq. (7) Euler angles, ``euler_error``): scored only on the samples
  whose true pitch is more than :data:`EULER_SINGULARITY_MARGIN_DEG` from the sequence's
  singularity (:func:`euler_defined`: ``|pitch| < 75 deg``; at 90 deg pitch roll and heading are
  one angle). In the ZXY sequence only the middle angle, pitch, has a singularity: roll and heading
  span the full circle, so no roll mask is needed. ``roll_pitch_samples`` says how many samples
  were scored. NaN when there are none.
- **per motion class**: tilt RMSE over the scored samples of each truth class (static / low /
  high, rules 1-3 on the true specific force, :mod:`testbench.evaluation.class_scores`).

Statistics are over the scored window ``t >= t0 + warmup_s``: RMSE, max of the absolute value and
mean (of the tilt, which is >= 0; of the signed heading error).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.conventions import (
    euler_error,
    quat_conjugate,
    quat_multiply,
    quat_to_dcm,
    quat_to_euler,
    wrap_angle,
)

FloatArray = NDArray[np.float64]

#: Euler errors are masked within this of the sequence's singularity (pitch +-90 deg), in deg.
EULER_SINGULARITY_MARGIN_DEG = 15.0
#: Roll and pitch are scored only where the true |pitch| is below this (deg): 90 - the margin.
EULER_DEFINED_PITCH_DEG = 90.0 - EULER_SINGULARITY_MARGIN_DEG
#: Motion class names by code (rules 1-3).
CLASS_NAMES = ("static", "low", "high")


def euler_defined(true_euler: ArrayLike) -> NDArray[np.bool_]:
    """Samples whose Euler angles (``(N, 3)`` rad, :data:`filters.conventions.EULER_NAMES` order)
    are more than :data:`EULER_SINGULARITY_MARGIN_DEG` from gimbal lock (``|pitch| < 75 deg``)."""
    e = np.asarray(true_euler, dtype=np.float64)
    return np.abs(np.degrees(e[..., 1])) < EULER_DEFINED_PITCH_DEG


def gravity_direction(q: ArrayLike) -> FloatArray:
    """The unit up direction in the body frame, ``C_n^b e_z`` (the third row of ``C_b^n``), (N, 3)."""
    return np.ascontiguousarray(quat_to_dcm(np.asarray(q, dtype=np.float64))[..., 2, :])


def tilt_error(q_est: ArrayLike, q_true: ArrayLike) -> FloatArray:
    """Angle (rad) between the estimated and the true gravity direction in the body frame, (N,)."""
    a = gravity_direction(q_est)
    b = gravity_direction(q_true)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("...i,...i->...", a, b))


def heading_error(q_est: ArrayLike, q_true: ArrayLike) -> FloatArray:
    """Rotation (rad, [-pi, pi)) about the nav vertical of ``E = C_est C_true^T``, (N,)."""
    e = quat_multiply(np.asarray(q_est, dtype=np.float64), quat_conjugate(q_true))
    return wrap_angle(2.0 * np.arctan2(e[..., 3], e[..., 0]))


def heading_drift_rate(time: ArrayLike, heading_error_deg: ArrayLike) -> float:
    """Least-squares slope (deg/s) of a heading error track.

    Without a magnetometer heading is unobservable, so a complementary filter's heading error is
    the integral of its residual gyro error: the slope is the effective z-rate bias it kept.
    """
    t = np.asarray(time, dtype=np.float64)
    e = np.asarray(heading_error_deg, dtype=np.float64)
    if t.size < 2:
        return float("nan")
    tc = t - t.mean()
    den = float(np.dot(tc, tc))
    return float(np.dot(tc, e - e.mean()) / den) if den > 0.0 else float("nan")


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def _max_abs(x: FloatArray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


@dataclass(frozen=True)
class Scores:
    """One estimate scored against the truth (module docstring); every angle in degrees.

    The names are stable (tests assert on them); :meth:`as_dict` flattens them (the per-class
    entries as ``tilt_rmse_deg.<class>`` and ``samples.<class>``).
    """

    n_samples: int
    warmup_s: float
    tilt_rmse_deg: float
    tilt_max_deg: float
    tilt_mean_deg: float
    heading_rmse_deg: float
    heading_max_deg: float
    heading_mean_deg: float
    heading_drift_deg_per_s: float
    roll_rmse_deg: float
    pitch_rmse_deg: float
    roll_pitch_samples: int
    class_samples: Mapping[str, int] = field(default_factory=dict)
    class_tilt_rmse_deg: Mapping[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, float | int]:
        """Every score by its stable name (floats may be NaN: nothing to score)."""
        out: dict[str, Any] = {
            k: getattr(self, k)
            for k in self.__dataclass_fields__
            if k not in ("class_samples", "class_tilt_rmse_deg")
        }
        for c in CLASS_NAMES:
            out[f"samples.{c}"] = int(self.class_samples.get(c, 0))
            out[f"tilt_rmse_deg.{c}"] = float(self.class_tilt_rmse_deg.get(c, float("nan")))
        return out

    def json_dict(self) -> dict[str, float | int | None]:
        """:meth:`as_dict` with NaN as None (``metrics.json``)."""
        return {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in self.as_dict().items()
        }


def attitude_scores(
    time: ArrayLike,
    q_est: ArrayLike,
    q_true: ArrayLike,
    *,
    warmup_s: float,
    classes: ArrayLike | None = None,
    true_euler: ArrayLike | None = None,
    est_euler: ArrayLike | None = None,
) -> Scores:
    """Score ``q_est`` against ``q_true`` (both (N, 4) ``q_b^n``) over ``t >= t0 + warmup_s``.

    ``classes`` (N,) int: each sample's truth motion class (0/1/2; other values count in none);
    ``true_euler`` / ``est_euler``: the Euler angles if already computed (the same bits as
    :func:`filters.conventions.quat_to_euler` of the quaternions).
    """
    t = np.asarray(time, dtype=np.float64)
    qe = np.asarray(q_est, dtype=np.float64)
    qt = np.asarray(q_true, dtype=np.float64)
    if qe.shape != qt.shape or qe.ndim != 2 or qe.shape[1] != 4 or len(t) != len(qe):
        raise ValueError(f"estimate {qe.shape}, truth {qt.shape} and time ({len(t)},) do not match")
    scored = t >= t[0] + warmup_s if t.size else np.zeros(0, dtype=bool)
    if not np.any(scored):
        raise ValueError(f"a warm-up of {warmup_s:g} s leaves no samples to score")
    tilt = np.degrees(tilt_error(qe[scored], qt[scored]))
    heading = np.degrees(heading_error(qe[scored], qt[scored]))
    te = quat_to_euler(qt) if true_euler is None else np.asarray(true_euler, dtype=np.float64)
    ee = quat_to_euler(qe) if est_euler is None else np.asarray(est_euler, dtype=np.float64)
    defined = scored & euler_defined(te)
    rp = np.degrees(euler_error(ee[defined, :2], te[defined, :2]))
    class_samples: dict[str, int] = {}
    class_tilt: dict[str, float] = {}
    if classes is not None:
        cls = np.asarray(classes)[scored]
        for code, label in enumerate(CLASS_NAMES):
            sel = cls == code
            class_samples[label] = int(np.count_nonzero(sel))
            class_tilt[label] = _rms(tilt[sel])
    return Scores(
        n_samples=int(np.count_nonzero(scored)),
        warmup_s=float(warmup_s),
        tilt_rmse_deg=_rms(tilt),
        tilt_max_deg=_max_abs(tilt),
        tilt_mean_deg=float(np.mean(tilt)),
        heading_rmse_deg=_rms(heading),
        heading_max_deg=_max_abs(heading),
        heading_mean_deg=float(np.mean(heading)),
        heading_drift_deg_per_s=heading_drift_rate(t[scored], np.unwrap(heading, period=360.0)),
        roll_rmse_deg=_rms(rp[:, 0]),
        pitch_rmse_deg=_rms(rp[:, 1]),
        roll_pitch_samples=int(np.count_nonzero(defined)),
        class_samples=class_samples,
        class_tilt_rmse_deg=class_tilt,
    )
