"""Quaternion PI complementary filters (paper section 3): fixed-gain CF and adaptive CF.

Both filters are the Mahony explicit complementary filter in quaternion form and share one compiled
step (:func:`filters._kernels.pi_step`) and one batch loop; they differ only in how ``kp`` is set.

Per sample ``k`` (``dt_k`` = step ending at sample ``k``), predictor-corrector form:

1. prior: ``q- = q_{k-1} ⊗ exp([0, (w_gyro - b) dt / 2])`` (eq. (4)-(5), exact exponential map);
2. ``alpha = | |a|/g - 1 |`` (eq. (10), units of g); ``kp`` fixed (CF) or from rules 1-3 of
   section 3.2 (ACF, :func:`adaptive_gain`);
3. error ``e = a/|a| x v(q-)``: measured x predicted gravity direction, ``v = C_n^b (0, 0, 1)``;
4. PI correction: ``b <- b - ki e dt``; posterior ``q = q- ⊗ exp([0, (kp + ki dt) e dt / 2])``,
   renormalised -- to first order the Mahony rate ``w_gyro - b + kp e`` applied over the step.

The accelerometer at ``t_k`` is thus compared with the attitude predicted *for* ``t_k``. The
explicit form of most libraries (e.g. ahrs ``Mahony``) compares it with ``q_{k-1}`` and so lags by
one sample: on the paper's swing (5 deg/s, 20 Hz) that alone costs 0.25 deg of roll
(``tests/test_filters_complementary.py`` injects it as the ``lagged`` fault).
See :func:`filters._kernels.pi_step`.

Linearised per tilt axis, the loop is eq. (8)-(9): the accelerometer tilt passes through
``F1(s) = (kp s + ki) / (s^2 + kp s + ki)`` and the gyro-integrated tilt through
``F2(s) = s^2 / (s^2 + kp s + ki)``, ``F1 + F2 = 1``. So ``w_n = sqrt(ki)``,
``zeta = kp / (2 sqrt(ki))`` and the crossover (``|F1| = |F2|``) is
``w_c = sqrt((kp^2 + sqrt(kp^4 + 4 ki^2)) / 2)`` -- see :func:`pi_loop`.

Choice of ki (erratum 4.3: the paper fixes ki but never gives it): ``ki = (kp_max / 2)^2`` with
``kp_max = 0.707 * 2.35 = 1.661 rad/s``, i.e. ``ki = 0.690 s^-2``: the loop is critically damped
(``zeta = 1``) at the nominal gain, ``w_n = 0.831 rad/s``, crossover ``w_c = 1.71 rad/s`` (close to
the paper's ``w_am = 2.35 rad/s``), gyro-bias time constant ``1/w_n = 1.2 s``. Lower ki gives a slower,
less noisy bias estimate; ki stays configurable.

Sample timing: the first sample after construction or :meth:`reset` only initialises the state
(roll and pitch from its accelerometer reading, heading 0, or the given ``initial_quaternion`` =
attitude at that sample's time); every later sample ``k`` propagates with ``gyro[k]`` over
``dt[k]`` and corrects with ``accel[k]``. Without ``initial_quaternion``, samples whose
accelerometer cannot give a tilt (NaN/Inf, free fall, saturated) are waited out
(:attr:`Flag.UNINITIALISED`, identity output) -- see "Hostile input" in :mod:`filters`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from filters import _kernels
from filters._checks import as_dt, as_quaternion, as_samples, as_vector3, positive
from filters.conventions import STANDARD_GRAVITY, FloatArray, quat_to_euler

__all__ = [
    "OMEGA_AM",
    "KP_MAX",
    "KI_DEFAULT",
    "H_DEFAULT",
    "PILoop",
    "pi_loop",
    "adaptive_gain",
    "AttitudeResult",
    "Flag",
    "ComplementaryFilter",
    "AdaptiveComplementaryFilter",
]

#: Initial crossover frequency of the paper (section 3.2), rad/s.
OMEGA_AM = 2.35
#: Nominal proportional gain, rule 1: ``kp = 0.707 w_am`` (rad/s).
KP_MAX = 0.707 * OMEGA_AM
#: Integral gain: critically damped loop at ``KP_MAX`` (``zeta = 1``, ``w_n = KP_MAX / 2``), s^-2.
KI_DEFAULT = (KP_MAX / 2.0) ** 2
#: Low-acceleration threshold ``h`` of rules 2-3, in g.
H_DEFAULT = 0.3

MOTION_STATIC = _kernels.MOTION_STATIC
MOTION_LOW = _kernels.MOTION_LOW
MOTION_HIGH = _kernels.MOTION_HIGH
MOTION_NONE = _kernels.MOTION_NONE

#: Default free-fall threshold: accelerometer norms below this fraction of g give no correction.
MIN_ACCEL_G = 0.1
#: Default gap threshold (s): a step longer than this is a gap, not a sample interval.
MAX_DT_DEFAULT = 1.0


class Flag(enum.IntFlag):
    """Per-sample status bits of the complementary filters (``AttitudeResult.flags``, ``.flags``).

    Test with ``(result.flags & Flag.GAP) != 0``; ``Flag(0)`` is a nominal sample. See the
    "Hostile input" section of :mod:`filters` for what the filter does in each case.
    """

    GYRO_INVALID = _kernels.FLAG_GYRO_INVALID  #: gyro NaN/Inf (or overflowing increment): no prediction
    GYRO_SATURATED = _kernels.FLAG_GYRO_SATURATED  #: ``|gyro_i| >= gyro_range``: clipped, bias frozen
    ACCEL_INVALID = _kernels.FLAG_ACCEL_INVALID  #: accel NaN/Inf or ``|a| < min_accel_g g``: no correction
    ACCEL_SATURATED = _kernels.FLAG_ACCEL_SATURATED  #: ``|accel_i| >= accel_range``: no correction
    ACCEL_REJECTED = _kernels.FLAG_ACCEL_REJECTED  #: no accelerometer correction (any reason, rule 3)
    GAP = _kernels.FLAG_GAP  #: ``dt > max_dt``: exact propagation, tilt re-aligned when possible
    REINITIALISED = _kernels.FLAG_REINITIALISED  #: attitude (re)initialised at this sample
    DT_INVALID = _kernels.FLAG_DT_INVALID  #: ``dt <= 0`` or non-finite (``on_bad_dt="hold"``): held
    UNINITIALISED = _kernels.FLAG_UNINITIALISED  #: no usable sample yet: identity placeholder output


@dataclass(frozen=True)
class PILoop:
    """Second-order characteristics of the PI correction loop, eq. (8)-(9)."""

    kp: float
    ki: float
    natural_frequency: float  #: ``w_n = sqrt(ki)`` (rad/s)
    damping: float  #: ``zeta = kp / (2 sqrt(ki))`` (inf when ki = 0)
    crossover: float  #: frequency where ``|F1(jw)| = |F2(jw)|`` (rad/s)


def pi_loop(kp: float, ki: float) -> PILoop:
    """Natural frequency, damping and crossover of ``F1 = (kp s + ki) / (s^2 + kp s + ki)`` (eq. (8)).

    ``|F1(jw)| = |F2(jw)|`` gives ``w^4 - kp^2 w^2 - ki^2 = 0``, hence
    ``w_c^2 = (kp^2 + sqrt(kp^4 + 4 ki^2)) / 2``.
    """
    kp = positive(kp, "kp", allow_zero=True)
    ki = positive(ki, "ki", allow_zero=True)
    wn = math.sqrt(ki)
    zeta = kp / (2.0 * wn) if wn > 0 else math.inf
    wc = math.sqrt(0.5 * (kp * kp + math.sqrt(kp**4 + 4.0 * ki * ki)))
    return PILoop(kp=kp, ki=ki, natural_frequency=wn, damping=zeta, crossover=wc)


def adaptive_gain(
    alpha: ArrayLike, beta: float, h: float = H_DEFAULT, kp_max: float = KP_MAX
) -> tuple[FloatArray, np.ndarray]:
    """Proportional gain and motion class from rules 1-3 of section 3.2 (vectorised reference).

    Rule 1, ``alpha <= beta`` (static / uniform motion): ``kp = kp_max = 0.707 w_am``, class 0.
    Rule 2, ``beta < alpha <= h`` (low acceleration), class 1. The print,
    ``0.707 w_am (1 - 3/(10 alpha))``, is negative on the whole interval (erratum 4.4); we read it as
    the linear taper from ``beta`` to ``h``,

        kp = kp_max (h - alpha) / (h - beta),

    continuous with rule 1 at ``alpha = beta`` (``kp = kp_max``) and with rule 3 at ``alpha = h``
    (``kp = 0``). (design.md's ``kp_max (1 - alpha/h)`` is continuous at h but not at beta.)
    Rule 3, ``alpha > h`` (high acceleration): ``kp = 0``, class 2.

    ``alpha``, ``beta`` and ``h`` are in units of g (``alpha`` in g, ``beta`` in g^2 as eq. (11)
    defines it; the comparison is the paper's).
    """
    a = np.asarray(alpha, dtype=np.float64)
    kp = np.where(a <= beta, kp_max, np.where(a <= h, kp_max * (h - a) / (h - beta), 0.0))
    cls = np.where(a <= beta, MOTION_STATIC, np.where(a <= h, MOTION_LOW, MOTION_HIGH)).astype(np.int8)
    return kp, cls


@dataclass(frozen=True)
class AttitudeResult:
    """Batch output of a complementary filter (one row per input sample).

    Attributes
    ----------
    quaternion : ndarray (N, 4)
        Posterior ``q_b^n``, scalar first.
    bias : ndarray (N, 3)
        Gyro bias estimate ``b = -ki * integral(e)`` (rad/s) after each sample.
    error : ndarray (N, 3)
        Correction error ``e = a/|a| x v`` of each sample (zero where the accelerometer was not used).
    kp : ndarray (N,)
        Proportional gain used at each sample (NaN at an (un)initialised sample, 0 where no
        accelerometer correction was applied).
    alpha : ndarray (N,)
        ``| |a|/g - 1 |`` of each sample, eq. (10) (g); NaN for a NaN accelerometer sample, inf for
        an infinite norm.
    motion_class : ndarray (N,) int8
        0 static/uniform, 1 low acceleration, 2 high acceleration or unusable accelerometer (ACF);
        -1 for the fixed-gain CF, at an initialisation sample and at a held (bad ``dt``) sample.
    flags : ndarray (N,) uint16
        :class:`Flag` bits of each sample (0 = nominal).

    ``quaternion``, ``bias`` and ``error`` are always finite and ``quaternion`` is unit to rounding,
    whatever the input.
    """

    quaternion: FloatArray
    bias: FloatArray
    error: FloatArray
    kp: FloatArray
    alpha: FloatArray
    motion_class: np.ndarray
    flags: np.ndarray

    @cached_property
    def euler(self) -> FloatArray:
        """``[roll, pitch, heading]`` (rad), (N, 3), via :func:`filters.conventions.quat_to_euler`."""
        return quat_to_euler(self.quaternion)

    @property
    def roll(self) -> FloatArray:
        return self.euler[:, 0]

    @property
    def pitch(self) -> FloatArray:
        return self.euler[:, 1]

    @property
    def heading(self) -> FloatArray:
        return self.euler[:, 2]


class _PIComplementaryFilter:
    """Shared machinery of the CF and ACF (state, update, run, reset)."""

    _adaptive: bool = False

    def __init__(
        self,
        kp: float,
        ki: float,
        *,
        gravity: float,
        initial_quaternion: ArrayLike | None,
        initial_bias: ArrayLike | None,
        beta: float = 0.0,
        h: float = H_DEFAULT,
        freeze_integral_when_rejected: bool = True,
        min_accel_g: float = MIN_ACCEL_G,
        accel_range: float | None = None,
        gyro_range: float | None = None,
        max_dt: float | None = MAX_DT_DEFAULT,
        on_bad_dt: Literal["raise", "hold"] = "raise",
    ) -> None:
        self._kp = positive(kp, "kp", allow_zero=True)
        self._ki = positive(ki, "ki", allow_zero=True)
        self._gravity = positive(gravity, "gravity")
        self._beta = float(beta)
        self._h = float(h)
        self._freeze = bool(freeze_integral_when_rejected)
        self._min_accel_g = positive(min_accel_g, "min_accel_g", allow_zero=True)
        self._accel_range = None if accel_range is None else positive(accel_range, "accel_range")
        self._gyro_range = None if gyro_range is None else positive(gyro_range, "gyro_range")
        self._max_dt = None if max_dt is None else positive(max_dt, "max_dt")
        if on_bad_dt not in ("raise", "hold"):
            raise ValueError(f"on_bad_dt must be 'raise' or 'hold', got {on_bad_dt!r}")
        self._on_bad_dt = on_bad_dt
        self._q_init = (
            None if initial_quaternion is None else as_quaternion(initial_quaternion, "initial_quaternion")
        )
        self._b_init = np.zeros(3) if initial_bias is None else as_vector3(initial_bias, "initial_bias")
        cfg = np.zeros(_kernels.PI_CFG_SIZE)
        cfg[_kernels.CFG_KP] = self._kp
        cfg[_kernels.CFG_KI] = self._ki
        cfg[_kernels.CFG_GRAVITY] = self._gravity
        cfg[_kernels.CFG_BETA] = self._beta
        cfg[_kernels.CFG_H] = self._h
        cfg[_kernels.CFG_ADAPTIVE] = float(self._adaptive)
        cfg[_kernels.CFG_FREEZE] = float(self._freeze)
        cfg[_kernels.CFG_MIN_ACCEL] = self._min_accel_g * self._gravity
        cfg[_kernels.CFG_ACCEL_RANGE] = math.inf if self._accel_range is None else self._accel_range
        cfg[_kernels.CFG_GYRO_RANGE] = math.inf if self._gyro_range is None else self._gyro_range
        cfg[_kernels.CFG_MAX_DT] = math.inf if self._max_dt is None else self._max_dt
        cfg[_kernels.CFG_HOLD_BAD_DT] = float(on_bad_dt == "hold")
        if self._q_init is not None:
            cfg[_kernels.CFG_HAS_Q0] = 1.0
            cfg[_kernels.CFG_Q0 : _kernels.CFG_Q0 + 4] = self._q_init
        self._cfg = cfg
        self._state = np.zeros(_kernels.PI_STATE_SIZE)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget all samples: the next usable sample initialises the attitude again."""
        self._state[:] = 0.0
        self._state[0] = 1.0  # identity placeholder until initialised
        self._state[10] = 1.0
        self._state[4:7] = self._b_init
        self.kp = math.nan  #: gain used at the last sample
        self.alpha = math.nan  #: eq. (10) at the last sample (g)
        self.motion_class = MOTION_NONE  #: motion class of the last sample
        self._flags = 0

    @property
    def initialised(self) -> bool:
        """Whether the attitude has been initialised (by a usable sample or ``initial_quaternion``)."""
        return bool(self._state[14] != 0.0)

    @property
    def flags(self) -> Flag:
        """:class:`Flag` bits of the last sample."""
        return Flag(self._flags)

    @property
    def quaternion(self) -> FloatArray:
        """Posterior ``q_b^n`` after the last sample (copy); the identity before initialisation."""
        return self._state[:4].copy()

    @property
    def bias(self) -> FloatArray:
        """Gyro bias estimate ``b = -ki integral(e)`` (rad/s), subtracted from the gyro (copy)."""
        return self._state[4:7].copy()

    @property
    def error(self) -> FloatArray:
        """Correction error ``e`` of the last sample (measured x predicted gravity direction)."""
        return self._state[7:10].copy()

    @property
    def prior_quaternion(self) -> FloatArray:
        """Gyro-only prediction of the last step, ``q_{k-1} ⊗ exp([0, (w_k - b_{k-1}) dt_k / 2])``,
        before the accelerometer correction (equals :attr:`quaternion` after initialisation)."""
        return self._state[10:14].copy()

    @property
    def euler(self) -> FloatArray:
        """``[roll, pitch, heading]`` (rad) of the posterior."""
        return quat_to_euler(self._state[:4])

    @property
    def parameters(self) -> dict[str, float]:
        """Gains and constants of the filter."""
        return {"kp": self._kp, "ki": self._ki, "gravity": self._gravity}

    @property
    def limits(self) -> dict[str, float | str | None]:
        """Hostile-input settings: ``min_accel_g``, ``accel_range``, ``gyro_range``, ``max_dt``,
        ``on_bad_dt`` (None = not checked)."""
        return {
            "min_accel_g": self._min_accel_g, "accel_range": self._accel_range,
            "gyro_range": self._gyro_range, "max_dt": self._max_dt, "on_bad_dt": self._on_bad_dt,
        }  # fmt: skip

    # ------------------------------------------------------------------ per sample
    def update(self, gyro: ArrayLike, accel: ArrayLike, dt: float) -> FloatArray:
        """Process one sample; returns the posterior ``q_b^n`` (4,), always finite and unit.

        Parameters
        ----------
        gyro : array_like (3,)
            Body rate (rad/s). NaN/Inf: prediction skipped (:attr:`Flag.GYRO_INVALID`).
        accel : array_like (3,)
            Specific force (m/s^2), ``+g`` on body z when level. NaN/Inf, free fall or saturated:
            correction skipped.
        dt : float
            Step ending at this sample (s); ignored for the initialising sample. ``dt <= 0`` or
            non-finite raises ``ValueError``, or holds the state with ``on_bad_dt="hold"``.

        Raises
        ------
        ValueError
            Malformed ``gyro``/``accel``, or a bad ``dt`` with ``on_bad_dt="raise"`` (the state is
            then unchanged).
        """
        try:
            gx, gy, gz = gyro
            ax, ay, az = accel
        except (TypeError, ValueError):
            raise ValueError("gyro and accel must each have 3 elements") from None
        h = float(dt)
        if not (h > 0.0 and h < math.inf) and self._on_bad_dt == "raise":
            raise ValueError(
                f"dt must be finite and > 0 (seconds), got {dt!r}; pass on_bad_dt='hold' to hold the state"
            )
        self.kp, self.alpha, self.motion_class, self._flags = _kernels.pi_step(
            self._state, float(gx), float(gy), float(gz), float(ax), float(ay), float(az), h, self._cfg
        )
        return self._state[:4].copy()

    # ------------------------------------------------------------------ batch
    def run(self, gyro: ArrayLike, accel: ArrayLike, dt: float | ArrayLike) -> AttitudeResult:
        """Process a batch of samples (compiled loop); identical to calling :meth:`update` per row.

        Parameters
        ----------
        gyro : array_like (N, 3)
            Body rates (rad/s).
        accel : array_like (N, 3)
            Specific force (m/s^2).
        dt : float or array_like (N,)
            Step ending at each sample (s); a scalar for uniform sampling. A scalar must be finite
            and > 0; bad array entries raise ``ValueError`` naming the first bad index (state
            unchanged), or hold the state at those samples with ``on_bad_dt="hold"``.

        Returns
        -------
        AttitudeResult
            Continues from the current state (call :meth:`reset` to start over).
        """
        g = as_samples(gyro, "gyro")
        n = g.shape[0]
        a = as_samples(accel, "accel", n)
        d = as_dt(dt, n, allow_bad=self._on_bad_dt == "hold")
        out_q = np.empty((n, 4))
        out_b = np.empty((n, 3))
        out_e = np.empty((n, 3))
        out_kp = np.empty(n)
        out_alpha = np.empty(n)
        out_cls = np.empty(n, dtype=np.int8)
        out_flags = np.empty(n, dtype=np.uint16)
        _kernels.pi_loop(
            self._state, g, a, d, self._cfg, out_q, out_b, out_e, out_kp, out_alpha, out_cls, out_flags
        )
        if n:
            self.kp = float(out_kp[-1])
            self.alpha = float(out_alpha[-1])
            self.motion_class = int(out_cls[-1])
            self._flags = int(out_flags[-1])
        return AttitudeResult(out_q, out_b, out_e, out_kp, out_alpha, out_cls, out_flags)


class ComplementaryFilter(_PIComplementaryFilter):
    """Fixed-gain quaternion PI complementary filter (paper section 3.1, eq. (8)-(9); Mahony form).

    Parameters
    ----------
    kp : float, default ``KP_MAX`` (= 0.707 * 2.35 rad/s)
        Proportional gain (rad/s).
    ki : float, default ``KI_DEFAULT`` (= (KP_MAX/2)^2 = 0.690 s^-2)
        Integral gain; ``ki = 0`` disables bias estimation.
    gravity : float, default 9.80665
        Local gravity (m/s^2); only used for the ``alpha`` diagnostic here.
    initial_quaternion : array_like (4,), optional
        ``q_b^n`` at the first sample; default: roll and pitch from the first accelerometer sample
        (:func:`filters.conventions.tilt_from_accel`), heading 0.
    initial_bias : array_like (3,), optional
        Initial gyro bias estimate (rad/s), default zero.
    min_accel_g : float, default 0.1
        Free-fall threshold: an accelerometer sample with ``|a| < min_accel_g * g`` gives no
        correction (:attr:`Flag.ACCEL_INVALID`) and cannot initialise the attitude.
    accel_range : float, optional
        Accelerometer full scale (m/s^2): a sample with any ``|a_i| >= accel_range`` is saturated and
        gives no correction (:attr:`Flag.ACCEL_SATURATED`). Default: not checked.
    gyro_range : float, optional
        Gyro full scale (rad/s): an axis with ``|w_i| >= gyro_range`` is saturated; the sample is
        clipped to the range (a lower bound of the true rate) for the prediction and the bias
        integral is frozen (:attr:`Flag.GYRO_SATURATED`). Default: not checked.
    max_dt : float or None, default 1.0
        Gap threshold (s). A step ``dt > max_dt`` is a gap (:attr:`Flag.GAP`): the attitude is
        propagated with the exact exponential map over ``dt`` (exact for a constant rate), no PI
        correction and no bias update; then, if the accelerometer is usable and ``alpha <= h``,
        the tilt is re-aligned to it by the smallest rotation (heading kept as far as possible,
        :attr:`Flag.REINITIALISED`). ``None``: never a gap.
    on_bad_dt : {"raise", "hold"}, default "raise"
        ``dt <= 0`` or non-finite (e.g. repeated or non-monotonic timestamps): ``"raise"`` gives
        ``ValueError`` (naming the first bad index in :meth:`run`); ``"hold"`` leaves the state
        unchanged at that sample (:attr:`Flag.DT_INVALID`).

    Notes
    -----
    Hostile input never yields NaN or a non-unit quaternion; per-sample behaviour is in
    ``AttitudeResult.flags`` (:class:`Flag`) and the "Hostile input" section of :mod:`filters`.
    Until a usable sample arrives (``initial_quaternion`` given, or an accelerometer sample that is
    finite, unsaturated and above the free-fall threshold) the output is the identity, flagged
    :attr:`Flag.UNINITIALISED`.

    Examples
    --------
    >>> cf = ComplementaryFilter()
    >>> res = cf.run(gyro, accel, dt=0.05)      # doctest: +SKIP
    >>> res.quaternion.shape, res.euler.shape   # doctest: +SKIP
    ((N, 4), (N, 3))
    """

    _adaptive = False

    def __init__(
        self,
        kp: float = KP_MAX,
        ki: float = KI_DEFAULT,
        *,
        gravity: float = STANDARD_GRAVITY,
        initial_quaternion: ArrayLike | None = None,
        initial_bias: ArrayLike | None = None,
        min_accel_g: float = MIN_ACCEL_G,
        accel_range: float | None = None,
        gyro_range: float | None = None,
        max_dt: float | None = MAX_DT_DEFAULT,
        on_bad_dt: Literal["raise", "hold"] = "raise",
    ) -> None:
        super().__init__(
            kp, ki, gravity=gravity, initial_quaternion=initial_quaternion, initial_bias=initial_bias,
            freeze_integral_when_rejected=False, min_accel_g=min_accel_g, accel_range=accel_range,
            gyro_range=gyro_range, max_dt=max_dt, on_bad_dt=on_bad_dt,
        )  # fmt: skip

    @property
    def loop(self) -> PILoop:
        """Natural frequency, damping and crossover of eq. (8)-(9) for ``kp``, ``ki``."""
        return pi_loop(self._kp, self._ki)

    def __repr__(self) -> str:
        return f"ComplementaryFilter(kp={self._kp!r}, ki={self._ki!r}, gravity={self._gravity!r})"


class AdaptiveComplementaryFilter(_PIComplementaryFilter):
    """Adaptive complementary filter (paper section 3.2): ``kp`` per sample from rules 1-3, ki fixed.

    ``alpha = | |a|/g - 1 |`` (eq. (10), g), ``beta = sum_i (sigma_i/g)^2`` (eq. (11), g^2) and
    ``h`` (g) select the gain with :func:`adaptive_gain` (rule 2 read as the linear taper
    ``kp_max (h - alpha)/(h - beta)``, erratum 4.4). In class 2 the accelerometer is rejected:
    ``kp = 0`` and, by default, the bias integral is frozen as well (eq. (8) with ``kp = 0`` would be
    the undamped ``ki / (s^2 + ki)``, and the rejected accelerometer would corrupt the bias).

    Parameters
    ----------
    accel_noise_std : float or array_like (3,)
        White-noise standard deviation ``sigma_x, sigma_y, sigma_z`` of the accelerometer, in
        **m/s^2** (per-sample sigma at the output rate); converted to g for eq. (11).
    kp_max : float, default ``KP_MAX`` (= 0.707 * 2.35 rad/s)
        Gain of rule 1.
    ki : float, default ``KI_DEFAULT`` (= (KP_MAX/2)^2 = 0.690 s^-2)
        Fixed integral gain (critically damped at ``kp_max``).
    h : float, default 0.3
        Low/high acceleration threshold (g); must exceed ``beta``.
    gravity : float, default 9.80665
        Local gravity ``g`` (m/s^2) of eq. (10).
    initial_quaternion, initial_bias : see :class:`ComplementaryFilter`.
    freeze_integral_when_rejected : bool, default True
        Freeze the bias integral in class 2 (see above).
    min_accel_g, accel_range, gyro_range, max_dt, on_bad_dt
        Hostile-input handling: see :class:`ComplementaryFilter`.

    Notes
    -----
    An unusable accelerometer sample (NaN/Inf, free fall, saturated) is counted as class 2
    (``kp = 0``, no correction, integral frozen whatever ``freeze_integral_when_rejected``). Other
    hostile cases as for :class:`ComplementaryFilter`.
    """

    _adaptive = True

    def __init__(
        self,
        accel_noise_std: float | ArrayLike,
        *,
        kp_max: float = KP_MAX,
        ki: float = KI_DEFAULT,
        h: float = H_DEFAULT,
        gravity: float = STANDARD_GRAVITY,
        initial_quaternion: ArrayLike | None = None,
        initial_bias: ArrayLike | None = None,
        freeze_integral_when_rejected: bool = True,
        min_accel_g: float = MIN_ACCEL_G,
        accel_range: float | None = None,
        gyro_range: float | None = None,
        max_dt: float | None = MAX_DT_DEFAULT,
        on_bad_dt: Literal["raise", "hold"] = "raise",
    ) -> None:
        sigma = np.broadcast_to(np.asarray(accel_noise_std, dtype=np.float64), (3,)).copy()
        if not (np.all(np.isfinite(sigma)) and np.all(sigma >= 0.0)):
            raise ValueError(f"accel_noise_std must be finite and >= 0 (m/s^2), got {accel_noise_std!r}")
        g = positive(gravity, "gravity")
        beta = float(np.sum((sigma / g) ** 2))
        h = positive(h, "h")
        if not beta < h:
            raise ValueError(f"beta = sum((sigma/g)^2) = {beta} g^2 must be below h = {h} g")
        self._sigma = sigma
        super().__init__(
            kp_max, ki, gravity=g, initial_quaternion=initial_quaternion, initial_bias=initial_bias,
            beta=beta, h=h, freeze_integral_when_rejected=freeze_integral_when_rejected,
            min_accel_g=min_accel_g, accel_range=accel_range, gyro_range=gyro_range, max_dt=max_dt,
            on_bad_dt=on_bad_dt,
        )  # fmt: skip

    @property
    def beta(self) -> float:
        """eq. (11): ``sum (sigma_i / g)^2`` (g^2)."""
        return self._beta

    @property
    def h(self) -> float:
        """Low/high acceleration threshold (g)."""
        return self._h

    @property
    def kp_max(self) -> float:
        return self._kp

    @property
    def parameters(self) -> dict[str, float]:
        return {
            "kp_max": self._kp, "ki": self._ki, "gravity": self._gravity, "beta": self._beta, "h": self._h,
        }  # fmt: skip

    @property
    def loop(self) -> PILoop:
        """eq. (8)-(9) characteristics at the nominal gain ``kp_max``."""
        return pi_loop(self._kp, self._ki)

    def __repr__(self) -> str:
        return (
            f"AdaptiveComplementaryFilter(accel_noise_std={self._sigma.tolist()!r}, kp_max={self._kp!r}, "
            f"ki={self._ki!r}, h={self._h!r}, gravity={self._gravity!r})"
        )
