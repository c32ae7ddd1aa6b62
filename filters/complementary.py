"""Quaternion PI complementary filters (paper section 3): fixed-gain CF and adaptive CF.

Both filters are the Mahony explicit complementary filter in quaternion form and share one compiled
step (:func:`filters._kernels.pi_step`) and one batch loop; they differ only in how ``kp`` is set.

Per sample ``k`` (``dt_k`` = step ending at sample ``k``), predictor-corrector form:

1. prior: ``q- = q_{k-1} ⊗ exp([0, (w_gyro - b) dt / 2])`` (eq. (4)-(5), exact exponential map;
   the ``integration`` reading below chooses the rate over the step);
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

Integration rule (``integration``, a reading: the paper's eq. (4)-(5) do not say which rate is held
over a 50 ms step). ``w_k`` is the rate of sample ``k``, ``w_{k-1}`` of the sample before; the step
from ``t_{k-1}`` to ``t_k`` is

- ``"end_rate"`` (default, what the paper's per-sample update does): ``exp([0, (w_k - b) dt / 2])``,
  the rate at the end of the interval held over all of it -- first order: for a rate ramping at
  ``w'`` about a fixed axis each step over-rotates by ``w' dt^2 / 2``, so after a rate change
  ``dw`` the integrated angle is off by ``dw dt / 2`` (it runs half a sample ahead) until the
  correction removes it;
- ``"midpoint"``: one exponential of the mean rate, ``exp([0, ((w_{k-1} + w_k)/2 - b) dt / 2])``
  -- the rate at the middle of the interval under linear interpolation of the samples; exact for any
  rate that ramps linearly about a fixed axis, and it has no commutation (coning) term;
- ``"trapezoid"``: the trapezoid rule's weights, each end's rate held for half the interval in time
  order, ``exp([0, (w_{k-1} - b) dt / 4]) ⊗ exp([0, (w_k - b) dt / 4])``. For ``w_{k-1}`` parallel
  to ``w_k`` the two exponentials commute and their angles add, so it equals ``"midpoint"`` (exact
  for a fixed-axis ramp); otherwise the product carries the commutator ``(dt^2 / 8) w_{k-1} x w_k``
  of rotation vector (BCH) where the true increment of a linearly varying rate has ``dt^2 / 12``
  and ``"midpoint"`` none: on coning motion ``"trapezoid"``'s per-step error is half
  ``"midpoint"``'s (``tests/test_filters_integration.py`` checks both against scipy).

Both second-order rules need the previous sample's rate; a step without one (the first after the
initialisation, a gap ``dt > max_dt``, after an unusable gyro sample or a held bad ``dt``) uses
``"end_rate"``. The bias ``b`` is the estimate before this sample's PI update, for both ends.

Bias bound (``bias_limit``, anti-windup; default None: unbounded, as the paper). The PI integral is
*clamped* per axis: after each update ``b_i <- clip(b_i, -limit_i, limit_i)``, a projection of the
estimate onto the box of plausible biases. Clamping rather than conditional integration (skipping
an update that would leave the box): the state never leaves the box, the estimate sits exactly on
the bound while the error keeps pushing outwards and starts back the first sample the error
changes sign, and no integral is stored beyond the bound to unwind later -- the standard parameter
projection of adaptive control. The bound is a statement about the sensor (a multiple of its
turn-on bias spread), not a tuning of the loop.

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
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from filters import _kernels
from filters._checks import (
    as_quaternion,
    as_vector3,
    batch_inputs,
    choice,
    flag,
    per_axis,
    positive,
    restore,
    sample_inputs,
    snapshot,
)
from filters.conventions import STANDARD_GRAVITY, FloatArray, quat_to_euler
from filters.gains import (
    BETA_DEFAULT,
    BETA_READINGS,
    H_DEFAULT,
    KI_DEFAULT,
    KP_MAX,
    OMEGA_AM,
    PAPER_CF_KI,
    PAPER_CF_KP,
    RULE2_DEFAULT,
    RULE2_READINGS,
    PILoop,
    accel_beta,
    adaptive_gain,
    pi_loop,
    rule2_index,
)
from filters.policy import MAX_DT_DEFAULT, MIN_ACCEL_G, InputPolicy, resolve_policy

__all__ = [
    "OMEGA_AM",
    "KP_MAX",
    "KI_DEFAULT",
    "H_DEFAULT",
    "PAPER_CF_KP",
    "PAPER_CF_KI",
    "BETA_READINGS",
    "RULE2_READINGS",
    "accel_beta",
    "PILoop",
    "pi_loop",
    "adaptive_gain",
    "AttitudeResult",
    "Flag",
    "INTEGRATION_READINGS",
    "INTEGRATION_DEFAULT",
    "PIComplementaryFilter",
    "ComplementaryFilter",
    "AdaptiveComplementaryFilter",
    "InputPolicy",
    "MIN_ACCEL_G",
    "MAX_DT_DEFAULT",
]

MOTION_STATIC = _kernels.MOTION_STATIC
MOTION_LOW = _kernels.MOTION_LOW
MOTION_HIGH = _kernels.MOTION_HIGH
MOTION_NONE = _kernels.MOTION_NONE

#: Readings of the prediction's integration rule (module docstring), in ``_kernels.INTEGRATION_*`` order.
INTEGRATION_READINGS = ("end_rate", "trapezoid", "midpoint")
INTEGRATION_DEFAULT = "end_rate"


def integration_index(integration: str) -> int:
    """Kernel code of an ``integration`` reading (``ValueError``/``TypeError`` for an unknown one)."""
    return INTEGRATION_READINGS.index(choice(integration, "integration", INTEGRATION_READINGS))


def bias_limits(bias_limit: float | ArrayLike | None) -> FloatArray:
    """``bias_limit`` (rad/s, a scalar or one per axis, each > 0; None = unbounded) as the kernel's
    three limits (``inf`` where unbounded)."""
    if bias_limit is None:
        return np.full(3, math.inf)
    lim = per_axis(bias_limit, "bias_limit")
    if not np.all(lim > 0.0):  # NaN fails too; inf is allowed (that axis unbounded)
        raise ValueError(f"bias_limit must be > 0 (rad/s) per axis, got {lim.tolist()}")
    return lim


# Slices of the state vector (``_kernels.ST_*`` layout).
_Q = slice(_kernels.ST_Q, _kernels.ST_Q + 4)
_BIAS = slice(_kernels.ST_BIAS, _kernels.ST_BIAS + 3)
_ERR = slice(_kernels.ST_ERR, _kernels.ST_ERR + 3)
_Q_PRIOR = slice(_kernels.ST_Q_PRIOR, _kernels.ST_Q_PRIOR + 4)
_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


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
    #: a gyro denoiser's recursion diverged at this sample (:class:`filters.RLSDenoiser`, per axis)
    DENOISER_DIVERGED = _kernels.FLAG_DENOISER_DIVERGED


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


class PIComplementaryFilter:
    """Shared machinery of :class:`ComplementaryFilter` and :class:`AdaptiveComplementaryFilter`.

    State, per-sample :meth:`update`, batch :meth:`run` and :meth:`reset` over the one compiled step
    (:func:`filters._kernels.pi_step`). Public so that code accepting "either complementary filter"
    (e.g. :class:`filters.Pipeline`) can say so; construct one of the two subclasses.
    """

    _adaptive: bool = False

    def __init__(
        self,
        kp: float,
        ki: float,
        *,
        gravity: float,
        initial_quaternion: ArrayLike | None,
        initial_bias: ArrayLike | None,
        input_policy: InputPolicy,
        beta: float = 0.0,
        h: float = H_DEFAULT,
        freeze_integral_when_rejected: bool = True,
        rule2: str = RULE2_DEFAULT,
        integration: str = INTEGRATION_DEFAULT,
        bias_limit: float | ArrayLike | None = None,
        correct: bool = True,
    ) -> None:
        self._kp = positive(kp, "kp", allow_zero=True)
        self._ki = positive(ki, "ki", allow_zero=True)
        self._gravity = positive(gravity, "gravity")
        self._beta = float(beta)
        self._h = float(h)
        self._freeze = flag(freeze_integral_when_rejected, "freeze_integral_when_rejected")
        self._rule2 = rule2_index(rule2)
        self._policy = input_policy
        self._q_init = (
            None if initial_quaternion is None else as_quaternion(initial_quaternion, "initial_quaternion")
        )
        self._b_init = np.zeros(3) if initial_bias is None else as_vector3(initial_bias, "initial_bias")
        self._integration = integration_index(integration)
        self._bias_limit = bias_limits(bias_limit)
        if np.any(np.abs(self._b_init) > self._bias_limit):
            raise ValueError(
                f"initial_bias {self._b_init.tolist()} exceeds bias_limit {self._bias_limit.tolist()} (rad/s)"
            )
        cfg = np.zeros(_kernels.PI_CFG_SIZE)
        cfg[_kernels.CFG_KP] = self._kp
        cfg[_kernels.CFG_KI] = self._ki
        cfg[_kernels.CFG_GRAVITY] = self._gravity
        cfg[_kernels.CFG_BETA] = self._beta
        cfg[_kernels.CFG_H] = self._h
        cfg[_kernels.CFG_ADAPTIVE] = float(self._adaptive)
        cfg[_kernels.CFG_FREEZE] = float(self._freeze)
        cfg[_kernels.CFG_RULE2] = float(self._rule2)
        cfg[_kernels.CFG_INTEGRATION] = float(self._integration)
        cfg[_kernels.CFG_BIAS_LIMIT : _kernels.CFG_BIAS_LIMIT + 3] = self._bias_limit
        cfg[_kernels.CFG_NO_CORRECTION] = 0.0 if flag(correct, "correct") else 1.0
        (
            cfg[_kernels.CFG_MIN_ACCEL],
            cfg[_kernels.CFG_ACCEL_RANGE],
            cfg[_kernels.CFG_GYRO_RANGE],
            cfg[_kernels.CFG_MAX_DT],
        ) = input_policy.kernel_limits(self._gravity)
        cfg[_kernels.CFG_HOLD_BAD_DT] = float(input_policy.hold_bad_dt)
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
        self._state[_Q] = _IDENTITY  # identity placeholder until initialised
        self._state[_Q_PRIOR] = _IDENTITY
        self._state[_BIAS] = self._b_init
        self.kp = math.nan  #: gain used at the last sample
        self.alpha = math.nan  #: eq. (10) at the last sample (g)
        self.motion_class = MOTION_NONE  #: motion class of the last sample
        self._flags = 0

    _SNAPSHOT = ("_state", "kp", "alpha", "motion_class", "_flags")

    def _snapshot(self) -> dict[str, Any]:
        """Everything a step changes (for :class:`filters.Pipeline`'s all-or-nothing calls)."""
        return snapshot(self, self._SNAPSHOT)

    def _restore(self, saved: dict[str, Any]) -> None:
        restore(self, saved)

    @property
    def initialised(self) -> bool:
        """Whether the attitude has been initialised (by a usable sample or ``initial_quaternion``)."""
        return bool(self._state[_kernels.ST_INIT] != 0.0)

    @property
    def flags(self) -> Flag:
        """:class:`Flag` bits of the last sample."""
        return Flag(self._flags)

    @property
    def quaternion(self) -> FloatArray:
        """Posterior ``q_b^n`` after the last sample (copy); the identity before initialisation."""
        return self._state[_Q].copy()

    @property
    def bias(self) -> FloatArray:
        """Gyro bias estimate ``b = -ki integral(e)`` (rad/s), subtracted from the gyro (copy)."""
        return self._state[_BIAS].copy()

    @property
    def error(self) -> FloatArray:
        """Correction error ``e`` of the last sample (measured x predicted gravity direction)."""
        return self._state[_ERR].copy()

    @property
    def prior_quaternion(self) -> FloatArray:
        """Gyro-only prediction of the last step (``q_{k-1} ⊗ exp([0, (w_k - b_{k-1}) dt_k / 2])`` with
        the default ``integration``), before the accelerometer correction (equals :attr:`quaternion`
        after initialisation)."""
        return self._state[_Q_PRIOR].copy()

    @property
    def euler(self) -> FloatArray:
        """``[roll, pitch, heading]`` (rad) of the posterior."""
        return quat_to_euler(self._state[_Q])

    @property
    def parameters(self) -> dict[str, float]:
        """Gains and constants of the filter."""
        return {"kp": self._kp, "ki": self._ki, "gravity": self._gravity}

    @property
    def integration(self) -> str:
        """The integration rule of the prediction: ``end_rate``, ``trapezoid`` or ``midpoint``."""
        return INTEGRATION_READINGS[self._integration]

    @property
    def bias_limit(self) -> FloatArray | None:
        """Per-axis bound on the bias estimate (rad/s, anti-windup clamp), None when unbounded."""
        return None if np.all(np.isinf(self._bias_limit)) else self._bias_limit.copy()

    @property
    def input_policy(self) -> InputPolicy:
        """The hostile-input policy (:class:`filters.InputPolicy`)."""
        return self._policy

    @property
    def limits(self) -> dict[str, float | str | None]:
        """Hostile-input settings (the fields of :attr:`input_policy`; None = not checked)."""
        return self._policy.as_dict()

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
        TypeError
            ``gyro``/``accel`` not real arrays, ``dt`` not a real number (``"0.05"``, ``True``).
        ValueError
            Malformed ``gyro``/``accel``, or a bad ``dt`` with ``on_bad_dt="raise"``.

        A refused call leaves the state unchanged (all checks come before the step).
        """
        g, a, h = sample_inputs(gyro, accel, dt, allow_bad_dt=self._policy.hold_bad_dt)
        return self._step(g, a, h)

    def _step(self, g: Any, a: Any, h: float) -> FloatArray:
        """:meth:`update` after its checks (``g``, ``a``: 3 floats each; ``h`` a float)."""
        self.kp, self.alpha, self.motion_class, self._flags = _kernels.pi_step(
            self._state, g[0], g[1], g[2], a[0], a[1], a[2], h, self._cfg
        )
        return self._state[_Q].copy()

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
        g, a, d = batch_inputs(gyro, accel, dt, allow_bad_dt=self._policy.hold_bad_dt)
        n = g.shape[0]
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


class ComplementaryFilter(PIComplementaryFilter):
    """Fixed-gain quaternion PI complementary filter (paper section 3.1, eq. (8)-(9); Mahony form).

    Parameters
    ----------
    kp : float, default ``KP_MAX`` (= 0.707 * 2.35 rad/s)
        Proportional gain (rad/s).
    ki : float, default ``KI_DEFAULT`` (= (KP_MAX/2)^2 = 0.690 s^-2)
        Integral gain; ``ki = 0`` disables bias estimation.
    gravity : float, default 9.80665
        Local gravity (m/s^2); only used for the ``alpha`` diagnostic and ``min_accel_g`` here.
    initial_quaternion : array_like (4,), optional
        ``q_b^n`` at the first sample; default: roll and pitch from the first accelerometer sample
        (:func:`filters.conventions.tilt_from_accel`), heading 0.
    initial_bias : array_like (3,), optional
        Initial gyro bias estimate (rad/s), default zero.
    integration : {"end_rate", "trapezoid", "midpoint"}, default "end_rate"
        Rate held over each step (a reading; module docstring).
    bias_limit : float or array_like (3,), optional
        Anti-windup clamp ``|b_i| <= bias_limit_i`` (rad/s) of the bias integral; default None
        (unbounded, as the paper). ``initial_bias`` must lie within it.
    input_policy : InputPolicy, optional
        Hostile-input handling (free-fall threshold, sensor ranges, gap threshold, bad ``dt``);
        default ``InputPolicy()``. See :class:`filters.InputPolicy`.
    **policy_fields
        The fields of :class:`InputPolicy` (``min_accel_g``, ``accel_range``, ``gyro_range``,
        ``max_dt``, ``on_bad_dt``) accepted as keywords too; they override ``input_policy``'s.

    Notes
    -----
    Hostile input never yields NaN or a non-unit quaternion; per-sample behaviour is in
    ``AttitudeResult.flags`` (:class:`Flag`) and the "Hostile input" section of :mod:`filters`.
    Until a usable sample arrives (``initial_quaternion`` given, or an accelerometer sample that is
    finite, unsaturated and above the free-fall threshold) the output is the identity, flagged
    :attr:`Flag.UNINITIALISED`.

    The default gains are the ACF's rule-1 gains, so that CF and ACF differ only by the adaptation.
    The "paper CF" -- a slow fixed-gain CF not tied to the ACF's ``kp_max`` -- is
    :meth:`paper_cf`.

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
        integration: str = INTEGRATION_DEFAULT,
        bias_limit: float | ArrayLike | None = None,
        input_policy: InputPolicy | None = None,
        **policy_fields: Any,
    ) -> None:
        super().__init__(
            kp, ki, gravity=gravity, initial_quaternion=initial_quaternion, initial_bias=initial_bias,
            input_policy=resolve_policy(input_policy, policy_fields, type(self).__name__),
            freeze_integral_when_rejected=False, integration=integration, bias_limit=bias_limit,
        )  # fmt: skip

    @classmethod
    def paper_cf(cls, kp: float = PAPER_CF_KP, ki: float = PAPER_CF_KI, **kwargs: Any) -> ComplementaryFilter:
        """The "paper CF": a slow fixed-gain CF (``kp = 0.015 rad/s``, ``ki = 0``) independent of ``KP_MAX``.

        The paper's Tables 3 and 5 show a CF that converges slowly and keeps a large mean error where
        the ACF does not ("the traditional CF converges slowly", section 5); a CF with the ACF's rule-1
        gain (this class' default) converges in about a second. A crossover of ~0.015 rad/s (time
        constant ~ 1 min) with no bias integral reproduces that behaviour (issue 10: kp 0.01-0.02,
        ki ~ 0). The gains are our assumption, not printed. ``kwargs`` go to the constructor (e.g.
        ``initial_quaternion=[1, 0, 0, 0]`` to start at identity as the paper's plots suggest).
        """
        return cls(kp, ki, **kwargs)

    @property
    def loop(self) -> PILoop:
        """Natural frequency, damping and crossover of eq. (8)-(9) for ``kp``, ``ki``."""
        return pi_loop(self._kp, self._ki)

    @property
    def readings(self) -> dict[str, str]:
        """The readings this filter uses (the integration rule)."""
        return {"integration": self.integration}

    def __repr__(self) -> str:
        return f"ComplementaryFilter(kp={self._kp!r}, ki={self._ki!r}, gravity={self._gravity!r})"


class AdaptiveComplementaryFilter(PIComplementaryFilter):
    """Adaptive complementary filter (paper section 3.2): ``kp`` per sample from rules 1-3, ki fixed.

    ``alpha = | |a|/g - 1 |`` (eq. (10), g), ``beta`` (eq. (11), :func:`accel_beta`; default
    ``sum_i (sigma_i/g)^2`` in g^2) and ``h`` (g) select the gain with :func:`adaptive_gain`
    (default rule-2 reading: the linear taper ``kp_max (h - alpha)/(h - beta)``, erratum 4.4). In
    class 2 the accelerometer is rejected: ``kp = 0`` and, by default, the bias integral is frozen as
    well (eq. (8) with ``kp = 0`` would be the undamped ``ki / (s^2 + ki)``, and the rejected
    accelerometer would corrupt the bias).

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
    beta_reading : {"variance_g2", "std_g", "k_sigma_norm"}, default "variance_g2"
        Reading of eq. (11), see :func:`accel_beta`.
    beta_k : float, default 3.0
        ``k`` of the ``"k_sigma_norm"`` reading.
    accel_bias : float or array_like (3,), default 0
        Accelerometer bias (m/s^2) added to beta as :func:`accel_beta` says; 0 = no bias term.
    rule2 : {"taper", "taper_h", "printed"}, default "taper"
        Reading of rule 2, see :func:`adaptive_gain`.
    integration, bias_limit : see :class:`ComplementaryFilter` (the module docstring).
    input_policy, **policy_fields
        Hostile-input handling: see :class:`ComplementaryFilter` and :class:`filters.InputPolicy`.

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
        beta_reading: str = BETA_DEFAULT,
        beta_k: float = 3.0,
        accel_bias: float | ArrayLike = 0.0,
        rule2: str = RULE2_DEFAULT,
        integration: str = INTEGRATION_DEFAULT,
        bias_limit: float | ArrayLike | None = None,
        input_policy: InputPolicy | None = None,
        **policy_fields: Any,
    ) -> None:
        sigma = per_axis(accel_noise_std, "accel_noise_std")
        g = positive(gravity, "gravity")
        beta = accel_beta(sigma, g, reading=beta_reading, k=beta_k, accel_bias=accel_bias)
        h = positive(h, "h")
        if not beta < h:
            raise ValueError(f"beta = {beta} ({beta_reading} reading of eq. (11)) must be below h = {h} g")
        self._sigma = sigma
        self._beta_reading = beta_reading
        super().__init__(
            kp_max, ki, gravity=g, initial_quaternion=initial_quaternion, initial_bias=initial_bias,
            input_policy=resolve_policy(input_policy, policy_fields, type(self).__name__),
            beta=beta, h=h, freeze_integral_when_rejected=freeze_integral_when_rejected, rule2=rule2,
            integration=integration, bias_limit=bias_limit,
        )  # fmt: skip

    @property
    def beta(self) -> float:
        """eq. (11) under :attr:`readings` ``["beta_reading"]`` (default ``sum (sigma_i / g)^2``, g^2)."""
        return self._beta

    @property
    def h(self) -> float:
        """Low/high acceleration threshold (g)."""
        return self._h

    @property
    def kp_max(self) -> float:
        return self._kp

    @property
    def readings(self) -> dict[str, str]:
        """The readings of the paper's ambiguous equations this filter uses."""
        return {
            "beta_reading": self._beta_reading, "rule2": RULE2_READINGS[self._rule2],
            "integration": self.integration,
        }  # fmt: skip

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
