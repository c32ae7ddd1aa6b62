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
``dt[k]`` and corrects with ``accel[k]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike

from filters import _kernels
from filters._checks import as_dt, as_quaternion, as_samples, as_vector3, positive
from filters.conventions import STANDARD_GRAVITY, FloatArray, euler_to_quat, quat_to_euler, tilt_from_accel

__all__ = [
    "OMEGA_AM",
    "KP_MAX",
    "KI_DEFAULT",
    "H_DEFAULT",
    "PILoop",
    "pi_loop",
    "adaptive_gain",
    "AttitudeResult",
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
        Proportional gain used at each sample (NaN at an initialisation sample).
    alpha : ndarray (N,)
        ``| |a|/g - 1 |`` of each sample, eq. (10) (g).
    motion_class : ndarray (N,) int8
        0 static/uniform, 1 low acceleration, 2 high acceleration (ACF); -1 for the fixed-gain CF
        and at an initialisation sample.
    """

    quaternion: FloatArray
    bias: FloatArray
    error: FloatArray
    kp: FloatArray
    alpha: FloatArray
    motion_class: np.ndarray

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
    ) -> None:
        self._kp = positive(kp, "kp", allow_zero=True)
        self._ki = positive(ki, "ki", allow_zero=True)
        self._gravity = positive(gravity, "gravity")
        self._beta = float(beta)
        self._h = float(h)
        self._freeze = bool(freeze_integral_when_rejected)
        self._q_init = (
            None if initial_quaternion is None else as_quaternion(initial_quaternion, "initial_quaternion")
        )
        self._b_init = np.zeros(3) if initial_bias is None else as_vector3(initial_bias, "initial_bias")
        self._state = np.zeros(_kernels.PI_STATE_SIZE)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget all samples: the next sample initialises the attitude again."""
        self._state[:] = 0.0
        self._state[4:7] = self._b_init
        self._initialised = False
        self.kp = math.nan  #: gain used at the last sample
        self.alpha = math.nan  #: eq. (10) at the last sample (g)
        self.motion_class = MOTION_NONE  #: motion class of the last sample

    @property
    def initialised(self) -> bool:
        """Whether the attitude has been initialised (after the first sample)."""
        return self._initialised

    @property
    def quaternion(self) -> FloatArray:
        """Posterior ``q_b^n`` after the last sample (copy)."""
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

    def _initialise(self, accel_row: FloatArray) -> None:
        if self._q_init is not None:
            q = self._q_init
        else:
            a = np.asarray(accel_row, dtype=np.float64)
            if not (np.all(np.isfinite(a)) and np.linalg.norm(a) > 0.0):
                raise ValueError("cannot initialise from an accelerometer sample of zero or non-finite norm")
            roll, pitch = tilt_from_accel(a)
            q = euler_to_quat([roll, pitch, 0.0])
        self._state[:4] = q
        self._state[10:14] = q
        self._initialised = True

    # ------------------------------------------------------------------ per sample
    def update(self, gyro: ArrayLike, accel: ArrayLike, dt: float) -> FloatArray:
        """Process one sample; returns the posterior ``q_b^n`` (4,).

        Parameters
        ----------
        gyro : array_like (3,)
            Body rate (rad/s).
        accel : array_like (3,)
            Specific force (m/s^2), ``+g`` on body z when level.
        dt : float
            Step ending at this sample (s); ignored for the initialising sample.
        """
        try:
            gx, gy, gz = gyro
            ax, ay, az = accel
        except (TypeError, ValueError):
            raise ValueError("gyro and accel must each have 3 elements") from None
        h = float(dt)
        if not h > 0.0 or h == math.inf:
            raise ValueError(f"dt must be finite and > 0 (seconds), got {dt!r}")
        if not self._initialised:
            self._initialise(np.array([ax, ay, az], dtype=np.float64))
            self.kp, self.alpha, self.motion_class = math.nan, self._alpha_of(ax, ay, az), MOTION_NONE
            return self._state[:4].copy()
        self.kp, self.alpha, self.motion_class = _kernels.pi_step(
            self._state, float(gx), float(gy), float(gz), float(ax), float(ay), float(az), h,
            self._kp, self._ki, self._adaptive, self._gravity, self._beta, self._h, self._freeze,
        )  # fmt: skip
        return self._state[:4].copy()

    def _alpha_of(self, ax: float, ay: float, az: float) -> float:
        return abs(math.sqrt(ax * ax + ay * ay + az * az) / self._gravity - 1.0)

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
            Step ending at each sample (s); a scalar for uniform sampling.

        Returns
        -------
        AttitudeResult
            Continues from the current state (call :meth:`reset` to start over).
        """
        g = as_samples(gyro, "gyro")
        n = g.shape[0]
        a = as_samples(accel, "accel", n)
        d = as_dt(dt, n)
        out_q = np.empty((n, 4))
        out_b = np.empty((n, 3))
        out_e = np.empty((n, 3))
        out_kp = np.empty(n)
        out_alpha = np.empty(n)
        out_cls = np.empty(n, dtype=np.int8)
        start = 0
        if n and not self._initialised:
            self._initialise(a[0])
            out_q[0] = self._state[:4]
            out_b[0] = self._state[4:7]
            out_e[0] = 0.0
            out_kp[0] = math.nan
            out_alpha[0] = self._alpha_of(*a[0])
            out_cls[0] = MOTION_NONE
            start = 1
        if n - start > 0:
            _kernels.pi_loop(
                self._state, g[start:], a[start:], d if d.shape[0] == 1 else d[start:],
                self._kp, self._ki, self._adaptive, self._gravity, self._beta, self._h, self._freeze,
                out_q[start:], out_b[start:], out_e[start:], out_kp[start:], out_alpha[start:],
                out_cls[start:],
            )  # fmt: skip
        self.kp = float(out_kp[-1]) if n else self.kp
        self.alpha = float(out_alpha[-1]) if n else self.alpha
        self.motion_class = int(out_cls[-1]) if n else self.motion_class
        return AttitudeResult(out_q, out_b, out_e, out_kp, out_alpha, out_cls)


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
    ) -> None:
        super().__init__(
            kp, ki, gravity=gravity, initial_quaternion=initial_quaternion, initial_bias=initial_bias,
            freeze_integral_when_rejected=False,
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
