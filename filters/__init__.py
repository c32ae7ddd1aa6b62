"""Estimation half of the testbench: the methods of Chen et al. (2019), sections 2-4.

- :mod:`filters.conventions` -- frames, quaternion order, DCM and Euler angles (the only owner);
- :mod:`filters.kinematics` -- quaternion kinematics, eq. (4)-(5);
- :mod:`filters.complementary` -- :class:`ComplementaryFilter` (eq. (8)-(9)) and
  :class:`AdaptiveComplementaryFilter` (eq. (10)-(11), rules 1-3), on one shared base
  :class:`PIComplementaryFilter`;
- :mod:`filters.gains` -- the gain laws: :func:`pi_loop` (eq. (8)-(9)), :func:`adaptive_gain`
  (rules 1-3), :func:`accel_beta` (eq. (11));
- :mod:`filters.policy` -- :class:`InputPolicy`, the hostile-input policy both filters take;
- :mod:`filters.rls` -- :class:`RLSDenoiser` (eq. (12)-(17)) and :class:`RandomWeightedRLSDenoiser`
  (eq. (18)-(21));
- :mod:`filters.pipeline` -- :class:`Pipeline` (denoiser -> attitude filter).

Depends on numpy, scipy and numba only (never on mujoco or testbench), so it runs on logged data.

Readings of the paper's ambiguous equations
-------------------------------------------
Each is a named constructor option; the defaults are the printed forms, except RW-RLS, whose default
is the bias-correction reading (the other one slowly diverges); the docstring named in the last
column says which reading we judge most faithful, and why.

==================  ==========================================  ===========================  ================
equation            option (default first)                      class                        details in
==================  ==========================================  ===========================  ================
eq. (13) output     ``output="a_priori" | "a_posteriori"``      RLSDenoiser (and RW-RLS)     filters.rls
eq. (13) regressor  ``constant_term=False | True``              RLSDenoiser (and RW-RLS)     filters.rls
eq. (16)/(21) e*    ``reading="e_star_bias_correction" |        RandomWeightedRLSDenoiser    filters.rls
                    "e_star_in_update"``
eq. (21) weights    ``error_weights="dirichlet" | "uniform"``   RandomWeightedRLSDenoiser    filters.rls
eq. (11) beta       ``beta_reading="variance_g2" | "std_g" |    AdaptiveComplementaryFilter  accel_beta
                    "k_sigma_norm"``, ``beta_k=3``,
                    ``accel_bias=0``
rule 2              ``rule2="taper" | "taper_h" | "printed"``   AdaptiveComplementaryFilter  adaptive_gain
"paper CF"          ``ComplementaryFilter.paper_cf()``          ComplementaryFilter          paper_cf
                    (kp = 0.015 rad/s, ki = 0)
==================  ==========================================  ===========================  ================

RW-RLS divergence: :attr:`Flag.DENOISER_DIVERGED` per sample (``RLSDenoiser.last_flags``; OR-ed into
a :class:`Pipeline`'s attitude flags), and a :class:`filters.rls.DivergenceWarning` for
``e_star_in_update`` at ``forgetting <= 0.9`` -- see "Divergence" in :mod:`filters.rls`.

Input contract
--------------
Arrays (``gyro``, ``accel``, a ``dt`` array, ``accel_noise_std``, quaternions, weights) must hold
real numbers: a floating or integer dtype, or nested lists of them, read as float64. Scalars
(``dt``, gains, thresholds, sigmas) must be a Python or NumPy ``float`` or ``int`` (ints are
accepted as the real numbers they are: ``dt=1`` is one second), or a 0-d array of one. Counts
(``order``, ``window``, ``n_axes``) must be ints, option names (``rule2``, ``reading``, ...) ``str``
and flags (``constant_term``, ``freeze_integral_when_rejected``) ``bool``. Anything else -- a string
such as ``dt="0.05"`` or ``kp="1.0"``, ``True``, ``None``, a complex number, an object, bool,
complex, string, bytes or datetime array -- is refused with ``TypeError`` naming the argument,
never converted (``float("0.05")`` and ``float(True)`` would "work"). A wrong shape or length, or
a value outside its range, is a ``ValueError`` naming the argument (``dt[3] = -1.0 ...``).

Every call is all or nothing: all checks come before any state moves, so a refused ``update`` or
``run`` leaves the estimator, the denoiser (weights, covariance, regressor, error window, counters,
random generator) and a :class:`Pipeline` exactly as they were; :meth:`Pipeline.run` also rolls both
stages back if its second stage fails (``MemoryError``, ``KeyboardInterrupt``). Pinned, with the
state compared before and after each of several hundred hostile calls, by
``tests/test_filters_strict.py``.

Hostile input
-------------
Real logs contain dropouts, free fall, saturation and broken timestamps. The thresholds below
(``min_accel_g``, ``accel_range``, ``gyro_range``, ``max_dt``, ``on_bad_dt``) are the fields of one
:class:`InputPolicy` that CF and ACF share (``input_policy=``, or the fields as keywords). Every case
below has one defined behaviour, identical in per-sample ``update()`` and batch ``run()`` (bit for bit),
and no estimator ever returns NaN or a non-unit quaternion: the complementary filters' ``quaternion``,
``bias`` and ``error`` are always finite with ``| |q| - 1 |`` at rounding level, the denoisers' output
is finite and their covariance stays finite, symmetric and positive definite. Each sample of a
complementary filter reports what happened in ``AttitudeResult.flags`` (bits of :class:`Flag`).

==========================================  =========================================================
input                                       complementary filters (CF / ACF)
==========================================  =========================================================
gyro NaN/Inf (any axis), or an increment    prediction skipped (attitude held), accelerometer
``(w dt)^2`` that overflows                 correction still applied, bias integral frozen;
                                            ``GYRO_INVALID``
gyro ``|w_i| >= gyro_range`` (optional)     axis clipped to +-range (a lower bound of the true
                                            rate) for the prediction, bias integral frozen;
                                            ``GYRO_SATURATED``
very large rates (e.g. 1e4 rad/s)           exact exponential map: unit quaternion to rounding
accel NaN/Inf, or ``|a| < min_accel_g g``   correction skipped (gyro only), ``kp = 0``; ACF
(default 0.1 g: free fall, zero vector)     motion class 2; ``ACCEL_INVALID | ACCEL_REJECTED``
accel ``|a_i| >= accel_range`` (optional)   as above; ``ACCEL_SATURATED | ACCEL_REJECTED``
no usable sample yet (first samples NaN,    output = identity placeholder, nothing else changes;
zero or saturated accelerometer)            the first usable accelerometer sample (or
                                            ``initial_quaternion``) initialises; ``UNINITIALISED``
                                            then ``REINITIALISED``
``dt <= 0`` or non-finite (repeated or      ``update()``: ``ValueError``; ``run()``: ``ValueError``
non-monotonic timestamps)                   naming the first bad index, state unchanged. With
                                            ``on_bad_dt="hold"``: state held unchanged at that
                                            sample; ``DT_INVALID``. A scalar ``dt`` must be valid.
gap: ``dt > max_dt`` (default 1 s)          propagated over ``dt`` with the exact exponential map
                                            (exact for a constant rate), no PI correction, no bias
                                            update; then, if the accelerometer is usable and
                                            ``alpha <= h``, the tilt is re-aligned to it by the
                                            smallest rotation (heading kept): ``GAP |
                                            REINITIALISED``, else ``GAP | ACCEL_REJECTED``
==========================================  =========================================================

RLS / RW-RLS (per axis): a NaN/Inf entry is skipped -- the output is the prediction ``w^T x`` of the
unchanged state (0 before the axis' first finite sample), ``w``, ``P``, regressor and error window
untouched (RW-RLS still consumes that sample's random draw, so streams stay aligned). Every update
is transactional; a finite sample the update cannot absorb (overflow, or a badly conditioned step
whose ``P`` fails a Cholesky check) re-initialises the axis from that sample. Counters:
``n_skipped``, ``n_resets``. In a :class:`Pipeline`, hostile raw gyro rows (non-finite, or saturated
for the estimator's ``gyro_range``) reach the estimator unfiltered, so it flags and handles them as
it would without a denoiser.

Threads: no kernel uses ``parallel=True`` or any threading, so results do not depend on
``NUMBA_NUM_THREADS`` (pinned by ``tests/test_filters_hostile.py``).
"""

from filters.complementary import (
    H_DEFAULT,
    KI_DEFAULT,
    KP_MAX,
    OMEGA_AM,
    AdaptiveComplementaryFilter,
    AttitudeResult,
    ComplementaryFilter,
    Flag,
    PIComplementaryFilter,
    PILoop,
    adaptive_gain,
    pi_loop,
)
from filters.gains import PAPER_CF_KI, PAPER_CF_KP, accel_beta
from filters.gyro_integrator import GyroIntegrator
from filters.kinematics import exp_step, integrate_gyro, omega_matrix, quat_derivative
from filters.pipeline import Pipeline, PipelineResult
from filters.policy import InputPolicy
from filters.rls import DivergenceWarning, RandomWeightedRLSDenoiser, RLSDenoiser

__all__ = [
    "AdaptiveComplementaryFilter",
    "AttitudeResult",
    "ComplementaryFilter",
    "DivergenceWarning",
    "Flag",
    "GyroIntegrator",
    "H_DEFAULT",
    "InputPolicy",
    "KI_DEFAULT",
    "KP_MAX",
    "OMEGA_AM",
    "PAPER_CF_KI",
    "PAPER_CF_KP",
    "PIComplementaryFilter",
    "PILoop",
    "Pipeline",
    "PipelineResult",
    "RLSDenoiser",
    "RandomWeightedRLSDenoiser",
    "accel_beta",
    "adaptive_gain",
    "exp_step",
    "integrate_gyro",
    "omega_matrix",
    "pi_loop",
    "quat_derivative",
]
