"""Allan deviation of a recording's IMU errors and the IEEE 952 noise-term fit with its uncertainty.

``testbench allan FILE --out DIR`` calls :func:`testbench.evaluation.allan_outputs.allan_summary`
(through :func:`testbench.application.allan_inputs.allan_report`, which reads the file and finds the
IMU model it was made with, if any). The series analysed, per axis, is chosen by ``against``
(:data:`AGAINST`):

- ``"truth"`` -- raw minus the simulated truth, ``gyro - body_rate`` and ``accel - specific_force``:
  only a testbench simulation has a truth. On a static recording that is the sensor's noise and
  bias; on a moving one it also carries the deterministic errors (scale factor, misalignment,
  g-sensitivity, anti-alias lag), which the three-term model below does not describe.
- ``"mean"`` -- raw minus its own mean: what a user's static log allows (allan_variance_ros and
  Kalibr practice). The mean removes gravity and the constant biases (which the Allan deviation
  does not see anyway: it is blind to a constant). The recording must be **static**; this cannot
  be checked without a truth, so the result says it was assumed.
- ``"auto"`` (default) -- ``truth`` when the recording has one (a testbench ``simulate``/``run``
  file), else ``mean`` (a user's recording, which has no truth: :attr:`Recording.truth`,
  :mod:`testbench.recording.ingest`). The choice is in :attr:`AllanResult.against` and every output.

Allan deviation
---------------
Overlapping Allan deviation (``allantools.oadev``, ``data_type="freq"``) at averaging times
``tau = m / f`` for integer ``m`` log-spaced at :data:`TAUS_PER_DECADE` per decade, from one sample
up to ``T / 10`` (at least ten independent averages at the longest tau).

allantools is a run-time dependency of this module only (it is imported lazily, on the first
Allan computation); the rest of the testbench runs without it.

Fit (IEEE Std 952-1997 annex C, three terms)
--------------------------------------------
The Allan variance of white noise ``N`` (angle / velocity random walk), bias instability ``B``
and bias random walk ``K`` (rate / acceleration random walk) add::

    sigma^2(tau) = N^2 / tau + (0.664 B)^2 + K^2 tau / 3                  (1)

(``0.664 = sqrt(2 ln 2 / pi)``, :data:`testbench.simulation.imu_model.BIAS_INSTABILITY_FLOOR`). ``N`` is
the ADEV
read on the -1/2 slope line at tau = 1 s, ``0.664 B`` the flat floor, ``K`` the ADEV read on the
+1/2 slope line at tau = 3 s. (1) is linear in ``p = (N^2, (0.664 B)^2, K^2)``, so the fit is a
**non-negative least-squares fit of (1) over the whole tau range in relative (log-like) units**:
minimise ``sum_i w_i^2 (model_i - avar_i)^2 / s_i^2`` subject to ``p >= 0``, where

- ``s_i`` is the scale of row ``i`` -- first the measured ``avar_i``, then (iteratively
  reweighted, :data:`FIT_ITERATIONS` passes) the current model value, which removes the bias that
  dividing by a noisy measurement introduces; a relative residual is what a log-log fit minimises
  to first order;
- ``w_i = sqrt(n / m_i)``: the relative standard error of an Allan variance estimate falls as one
  over the square root of the number of independent averages ``~ n / m``, so long taus, which
  rest on few averages, count less.

Compared with the slope-line method (tangent lines of slope -1/2, 0, +1/2) the fit uses every tau
where a term contributes, does not need a region in which one term dominates alone, and returns
0 (to rounding) for an absent term instead of a tangent line to some other term's curve.

Uncertainty of the fitted terms
-------------------------------
At ``tau = m / f`` a record of ``n`` samples holds ``J = floor(n / m)`` independent clusters; an
Allan variance from ``J`` clusters is a mean of ``J - 1`` squared differences, so its relative
standard error is ``sqrt(2 / (J - 1))`` (chi-squared with ``J - 1`` degrees of freedom; IEEE 952
annex C, Lesage & Audoin). The overlapping estimator used here has more degrees of freedom, so this
is conservative. The taus of the grid share their data (ten per decade), so their errors are not
independent and the least-squares covariance would overstate what is known. Each term is therefore
credited with the **best single tau**: the Allan variance of term ``t`` at ``tau_i`` is
``p_t c_t(tau_i)`` (``c = 1/tau, 1, tau/3``) and, with the others held, is known to
``sqrt(2 / (J_i - 1)) model(tau_i)``, so ::

    sigma(p_t) = min_i sqrt(2 / (J_i - 1)) model(tau_i) / c_t(tau_i)         (2)

over the fitted taus with ``J_i >= 2``, and the term's 1-sigma is half the width of
``[sqrt(max(p_t - sigma(p_t), 0)), sqrt(p_t + sigma(p_t))]`` (``sigma(p_t) / (2 sqrt(p_t))`` when
it is small; ``sqrt(sigma(p_t)) / 2`` for a term fitted to 0), divided by 0.664 for ``B``
(:func:`sqrt_sigma`). Where the three-term model misses the measured curve by more than (2) allows,
the Birge ratio (3) of :func:`fit_uncertainty` widens it. For white noise alone (2) gives
``sigma(N) / N = 1 / sqrt(2 n)``, the standard error of a standard deviation from ``n`` samples.
:attr:`AllanFit.sigma` holds the three values; the repeat-fit test of ``testbench allan`` (fit,
simulate the fit, fit again) checks agreement within 3 sigma.

Measured (10 seeds x 3 axes, 2000 s at 20 Hz, white-reading simulator, gyro N 3e-4, B 5e-5 over
1 .. 1000 s, K 1e-5; accel N 2e-3, B 3e-4, K 5e-5): the RMS of (fitted - configured) / sigma is
0.97 .. 1.09 for N and B and the gyro K, 1.4 for the accelerometer K; 100 % within 3 sigma
except that K (97 %). The uncertainty is statistical: where the sensor's floor is not flat over the
fitted taus, (1) trades N against B beyond it -- the simulator's Gauss-Markov floor is flat only
from 3 tau_min, and with a floor as strong as the white noise at 0.6 s and tau_min = 2 samples the
fitted N came out 1.6 % (3 sigma) low.

Configured curve
----------------
:func:`model_adev` gives the exact Allan deviation of :mod:`testbench.simulation.imu_model`'s stochastic model
(white noise + the Gauss-Markov sum of :func:`testbench.simulation.imu_model.gauss_markov_terms` + random
walk), so
the plot shows measured, fitted (1) and configured curves together. The Gauss-Markov sum is flat
(0.664 B within 8 %) only for ``3 tau_min <= tau <= tau_max`` of ``bias_instability_tau_s``;
outside that band (1) is not the configured model, and ``B`` can only be identified where the
floor dominates. :func:`compare_to_model` therefore marks a configured term *identifiable* only
when it carries at least half of the configured Allan variance at some tau of the analysis.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from testbench.core.samples import Recording
from testbench.evaluation.allan_timing import (  # re-exported: the timing half of the Allan input
    AS_RECORDED,
    GAP_FACTOR,
    MAX_BRIDGED_FRACTION,
    MAX_GAP_INTERVALS,
    MAX_INTERVAL_SPREAD,
    RESAMPLED,
    RESAMPLED_FIT_MIN_INTERVALS,
    UNIFORM_TOL,
    AllanError,
    check_even_sampling,
    even_series,
    timing_note,
)
from testbench.recording.channels import SOURCE_RECORDING
from testbench.simulation.imu_model import BIAS_INSTABILITY_FLOOR, ImuModel, SensorModel, gauss_markov_terms

FloatArray = NDArray[np.float64]

#: Log-spaced averaging times per decade.
TAUS_PER_DECADE = 10
#: The longest tau is at most the record length divided by this (>= 10 independent averages).
MIN_AVERAGES = 10
#: Reweighting passes of the least-squares fit.
FIT_ITERATIONS = 4
#: Default comparison tolerances (relative) per term, as in tests/test_imu.py's Allan checks.
DEFAULT_RTOL: dict[str, float] = {"N": 0.05, "B": 0.20, "K": 0.10}
#: Multiples of the stated 1-sigma within which a fitted term agrees with a configured one.
COVERAGE = 3.0
#: A configured term is identifiable when it carries at least this share of the Allan variance ...
IDENTIFIABLE_SHARE = 0.5
#: ... at some tau with at least this many averages (``n / m``; ADEV statistical error ~13 %).
RELIABLE_AVERAGES = 30

#: A recording is static when the true rate stays below this (rad/s; MuJoCo leaves ~1e-13) ...
STATIC_RATE_TOL = 1e-9
#: ... and the true specific force varies by less than this (m/s^2).
STATIC_FORCE_TOL = 1e-6

SENSORS = ("gyro", "accel")
AXES = ("x", "y", "z")
UNITS = {"gyro": "rad/s", "accel": "m/s^2"}
TERMS = ("N", "B", "K")
TERM_FIELDS = {"N": "noise_density", "B": "bias_instability", "K": "random_walk"}


#: What the Allan series is taken against (module docstring).
AGAINST = ("auto", "truth", "mean")
#: How each choice reads in the outputs.
AGAINST_LABEL = {
    "truth": "raw minus simulated truth",
    "mean": "raw minus its mean (gravity and constant bias removed; the recording is assumed static)",
}


def _allantools() -> Any:
    try:
        import allantools
    except ImportError:  # pragma: no cover - depends on the environment
        raise AllanError(
            "the Allan deviation needs the 'allantools' package: pip install allantools"
        ) from None
    return allantools


# --------------------------------------------------------------------------------------------------
# Fit
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AllanFit:
    """IEEE 952 three-term fit of one Allan deviation curve (units of the sensed quantity ``u``).

    Attributes
    ----------
    noise_density : float
        ``N`` (u/sqrt(Hz)): ADEV of the white-noise line at tau = 1 s.
    bias_instability : float
        ``B`` (u): the flat floor divided by 0.664.
    random_walk : float
        ``K`` (u/sqrt(s)): ADEV of the random-walk line at tau = 3 s.
    tau_range : (float, float)
        Averaging times the fit used (s).
    min_adev, tau_at_min : float
        The measured curve's minimum and where it is (the slope-method reading of the floor).
    sigma : (float, float, float)
        1-sigma uncertainty of ``N``, ``B``, ``K`` (module docstring, equation (2)).
    """

    noise_density: float
    bias_instability: float
    random_walk: float
    tau_range: tuple[float, float]
    min_adev: float
    tau_at_min: float
    sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def term(self, name: str) -> float:
        """``N``, ``B`` or ``K``."""
        return float(getattr(self, TERM_FIELDS[name]))

    def term_sigma(self, name: str) -> float:
        """1-sigma uncertainty of ``N``, ``B`` or ``K``."""
        return float(self.sigma[TERMS.index(name)])

    @classmethod
    def zero(cls, tau: FloatArray) -> AllanFit:
        """The fit of a curve that is zero everywhere (an error-free sensor): every term 0, exactly."""
        t = (float(tau[0]), float(tau[-1])) if len(tau) else (0.0, 0.0)
        return cls(0.0, 0.0, 0.0, t, 0.0, t[0])

    def adev(self, tau: ArrayLike) -> FloatArray:
        """Model (1) Allan deviation at ``tau``."""
        return ieee_adev(tau, self.noise_density, self.bias_instability, self.random_walk)


def ieee_term_avar(term: str, value: float, tau: ArrayLike) -> FloatArray:
    """Allan variance of one term of (1): ``N^2 / tau``, ``(0.664 B)^2`` or ``K^2 tau / 3``."""
    t = np.asarray(tau, dtype=np.float64)
    if term == "N":
        return value * value / t
    if term == "B":
        return np.full_like(t, (BIAS_INSTABILITY_FLOOR * value) ** 2)
    if term == "K":
        return value * value * t / 3.0
    raise ValueError(f"term must be N, B or K, got {term!r}")


def ieee_adev(tau: ArrayLike, n: float, b: float, k: float) -> FloatArray:
    """``sqrt(N^2 / tau + (0.664 B)^2 + K^2 tau / 3)``, equation (1)."""
    t = np.asarray(tau, dtype=np.float64)
    return np.sqrt(n * n / t + (BIAS_INSTABILITY_FLOOR * b) ** 2 + k * k * t / 3.0)


def fit_allan(
    tau: ArrayLike,
    adev: ArrayLike,
    n_samples: int,
    rate_hz: float,
    tau_range: tuple[float, float] | None = None,
    white_deficit_s: float = 0.0,
) -> AllanFit:
    """Fit (1) to a measured Allan deviation curve (reweighted non-negative least squares).

    Parameters
    ----------
    tau, adev : (M,) array_like
        Averaging times (s) and Allan deviations.
    n_samples : int
        Length of the series (for the weights ``sqrt(n / m)``, ``m = tau * rate``).
    rate_hz : float
        Sample rate.
    tau_range : (float, float), optional
        Only taus in ``[lo, hi]`` are fitted; default all.
    white_deficit_s : float, optional
        ``d`` of a resampled series (:func:`even_series`): its white noise term is
        ``N^2 (1/tau - d/tau^2)`` instead of ``N^2 / tau`` (the interpolation's known loss); the
        fitted ``N`` is the sensor's. 0 (default): a series as recorded, (1) as it stands.

    Returns
    -------
    AllanFit
    """
    t = np.asarray(tau, dtype=np.float64)
    a = np.asarray(adev, dtype=np.float64)
    sel = np.isfinite(a) & (a > 0.0) & (t > 0.0)
    if tau_range is not None:
        sel &= (t >= tau_range[0]) & (t <= tau_range[1])
    t, a = t[sel], a[sel]
    if t.size < 3:
        raise AllanError(f"need at least 3 averaging times to fit N, B, K, got {t.size}")
    avar = a * a
    basis = _basis(t, white_deficit_s)
    w = np.sqrt(n_samples / (t * rate_hz))
    scale = avar.copy()
    p = np.zeros(3)
    for _ in range(FIT_ITERATIONS):
        rows = (w / scale)[:, None]
        p, _ = nnls(basis * rows, avar * rows[:, 0])
        model = basis @ p
        if not np.all(model > 0.0):
            break
        scale = model
    i_min = int(np.argmin(a))
    sig_p = fit_uncertainty(
        t, basis @ p, n_samples, rate_hz, measured_avar=avar, p=p, white_deficit_s=white_deficit_s
    )
    sig = [sqrt_sigma(pk, sk) for pk, sk in zip(p, sig_p, strict=True)]
    return AllanFit(
        noise_density=math.sqrt(p[0]),
        bias_instability=math.sqrt(p[1]) / BIAS_INSTABILITY_FLOOR,
        random_walk=math.sqrt(p[2]),
        tau_range=(float(t[0]), float(t[-1])),
        min_adev=float(a[i_min]),
        tau_at_min=float(t[i_min]),
        sigma=(sig[0], sig[1] / BIAS_INSTABILITY_FLOOR, sig[2]),
    )


def _basis(t: FloatArray, white_deficit_s: float = 0.0) -> FloatArray:
    """The columns of (1) at ``t``: ``1/tau - d/tau^2`` (``d`` = ``white_deficit_s``), 1, ``tau/3``."""
    return np.column_stack([1.0 / t - white_deficit_s / (t * t), np.ones_like(t), t / 3.0])


def sqrt_sigma(p: float, sigma_p: float) -> float:
    """1-sigma of ``sqrt(p)`` from that of ``p``: half the width of ``[sqrt(max(p - s, 0)), sqrt(p + s)]``.

    ``sigma_p / (2 sqrt(p))`` when ``sigma_p << p``; ``sqrt(sigma_p) / 2`` for ``p = 0`` (the bound).
    """
    if not math.isfinite(sigma_p):
        return math.inf
    return 0.5 * (math.sqrt(p + sigma_p) - math.sqrt(max(p - sigma_p, 0.0)))


def fit_uncertainty(
    tau: ArrayLike,
    model_avar: ArrayLike,
    n_samples: int,
    rate_hz: float,
    measured_avar: ArrayLike | None = None,
    p: ArrayLike | None = None,
    white_deficit_s: float = 0.0,
) -> FloatArray:
    """1-sigma of ``p = (N^2, (0.664 B)^2, K^2)``: equation (2) of the module docstring.

    ``J_i = floor(n / m_i)`` independent clusters at ``tau_i = m_i / rate``; taus with fewer than 2
    carry no information. With ``measured_avar`` and the fitted ``p`` each term's value is
    multiplied by its Birge ratio ``max(1, sqrt(mean(z_i^2)))``, ``z_i = (measured_i - model_i) /
    (model_i sqrt(2 / (J_i - 1)))``, over the taus where that term carries at least half of the
    model (all taus if none) (3): where the three-term model misses the measured curve by more
    than its statistical error (noise that is not exactly white + flicker + random walk), the term
    is known less well by that factor. Returns ``inf`` for a term no tau determines.
    ``white_deficit_s``: as :func:`fit_allan`'s.
    """
    t = np.asarray(tau, dtype=np.float64)
    model = np.asarray(model_avar, dtype=np.float64)
    m = np.maximum(np.round(t * rate_hz), 1.0)
    clusters = np.floor(n_samples / m)
    ok = (clusters >= 2) & (model > 0.0)
    if not np.any(ok):
        return np.full(3, np.inf)
    rel = np.sqrt(2.0 / (clusters[ok] - 1.0))
    basis = _basis(t[ok], white_deficit_s)
    sigma = np.min((rel * model[ok])[:, None] / basis, axis=0)
    if measured_avar is not None and p is not None:
        z2 = ((np.asarray(measured_avar, dtype=np.float64)[ok] - model[ok]) / (model[ok] * rel)) ** 2
        share = basis * np.asarray(p, dtype=np.float64)[None, :] / model[ok][:, None]
        for k in range(3):
            where = share[:, k] >= IDENTIFIABLE_SHARE
            sigma[k] *= max(1.0, math.sqrt(float(np.mean(z2[where] if np.any(where) else z2))))
    return sigma


# --------------------------------------------------------------------------------------------------
# Configured (exact) model
# --------------------------------------------------------------------------------------------------


def _gm_avar(x: FloatArray) -> FloatArray:
    """Allan variance of a unit-variance first-order Gauss-Markov process at ``tau / T = x``."""
    x = np.asarray(x, dtype=np.float64)
    xs = np.maximum(x, 1e-3)
    exact = 2.0 / xs * (1.0 - (3.0 - 4.0 * np.exp(-xs) + np.exp(-2.0 * xs)) / (2.0 * xs))
    series = 2.0 * x / 3.0 - x**2 / 2.0 + 7.0 * x**3 / 30.0  # small x: avoids the cancellation
    return np.where(x < 1e-3, series, exact)


def model_avar_terms(sensor: SensorModel, tau: ArrayLike) -> dict[str, FloatArray]:
    """Exact Allan variance of each stochastic term of ``sensor`` at ``tau``, shape (M, 3) each.

    ``N``: ``N^2 / tau``; ``B``: the Gauss-Markov sum of
    :func:`testbench.simulation.imu_model.gauss_markov_terms`;
    ``K``: ``K^2 tau / 3``. Deterministic terms (constant biases) have zero Allan variance;
    quantisation and saturation are not modelled.
    """
    t = np.asarray(tau, dtype=np.float64)[:, None]
    n = np.asarray(sensor.noise_density)
    k = np.asarray(sensor.random_walk)
    gm = np.zeros((t.shape[0], 3))
    if any(sensor.bias_instability):
        taus, sig = gauss_markov_terms(sensor.bias_instability, sensor.bias_instability_tau_s)
        for T, s in zip(taus, sig, strict=True):
            gm += s[None, :] ** 2 * _gm_avar(t / T)
    return {"N": n**2 / t, "B": gm, "K": k**2 * t / 3.0}


def model_adev(sensor: SensorModel, tau: ArrayLike) -> FloatArray:
    """Exact Allan deviation (M, 3) of the configured stochastic model of ``sensor``."""
    terms = model_avar_terms(sensor, tau)
    return np.sqrt(terms["N"] + terms["B"] + terms["K"])


# --------------------------------------------------------------------------------------------------
# Analysis
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class AllanCurve:
    """Measured Allan deviation of one sensor axis and its fit."""

    sensor: str
    axis: str
    tau: FloatArray
    adev: FloatArray
    adev_err: FloatArray
    fit: AllanFit

    @property
    def unit(self) -> str:
        return UNITS[self.sensor]


@dataclass(frozen=True)
class AllanResult:
    """Allan analysis of gyro and accelerometer errors, three axes each.

    Attributes
    ----------
    rate_hz : float
        Sample rate.
    n_samples : int
        Series length.
    curves : dict of (sensor, axis) to AllanCurve
        ``("gyro", "x")`` ... ``("accel", "z")``.
    source : str
        Where the data came from (file name or a label).
    static : bool
        Whether the truth rate was zero throughout (else the errors include deterministic terms);
        assumed (True) when there is no truth.
    notes : tuple of str
        What the reader should know (not static, a sensor without noise, ...).
    against : str
        ``"truth"`` or ``"mean"``: what the series is (:data:`AGAINST_LABEL`).
    timing : dict
        How the time stamps were made an even series (:func:`even_series`; empty for a series
        given as it is).
    """

    rate_hz: float
    n_samples: int
    curves: dict[tuple[str, str], AllanCurve]
    source: str = ""
    static: bool = True
    notes: tuple[str, ...] = field(default=())
    against: str = "truth"
    timing: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.rate_hz

    def fitted(self, sensor: str, term: str) -> FloatArray:
        """Fitted ``N``, ``B`` or ``K`` of ``sensor`` per axis, shape (3,)."""
        return np.array([self.curves[(sensor, a)].fit.term(term) for a in AXES])


def default_taus(n_samples: int, rate_hz: float, per_decade: int = TAUS_PER_DECADE) -> FloatArray:
    """Log-spaced averaging times ``m / rate`` (integer ``m``, unique) from 1 sample to ``T / 10``."""
    m_max = n_samples // MIN_AVERAGES
    if m_max < 1:
        raise AllanError(f"{n_samples} samples are too few for an Allan deviation")
    decades = math.log10(m_max) if m_max > 1 else 0.0
    m = np.unique(np.round(np.logspace(0.0, decades, max(2, int(decades * per_decade) + 1))).astype(np.int64))
    return m / float(rate_hz)


def _oadev(x: FloatArray, rate_hz: float, taus: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    at = _allantools()
    t, ad, err, _ = at.oadev(x, rate=rate_hz, data_type="freq", taus=taus)
    return (np.asarray(v, dtype=np.float64) for v in (t, ad, err))  # type: ignore[return-value]


def allan_from_series(
    gyro_error: ArrayLike,
    accel_error: ArrayLike,
    rate_hz: float,
    *,
    taus: ArrayLike | None = None,
    fit_range: tuple[float, float] | None = None,
    source: str = "",
    static: bool = True,
    against: str = "truth",
    white_deficit_s: float = 0.0,
) -> AllanResult:
    """Allan deviation and fit of error series (N, 3) of the gyro and the accelerometer.

    Parameters
    ----------
    gyro_error, accel_error : (N, 3) array_like
        Measured minus true, rad/s and m/s^2 (a constant offset does not matter).
    rate_hz : float
        Sample rate (Hz).
    taus : array_like, optional
        Averaging times (s); default :func:`default_taus`.
    fit_range : (float, float), optional
        Taus used by the fit; default all.
    source, static, against
        Stored in the result.
    white_deficit_s : float, optional
        A resampled series' white-noise loss (:func:`fit_allan`, :func:`even_series`); 0: as recorded.

    Raises
    ------
    AllanError
        When every axis of both sensors is constant (an error-free, ``ideal`` IMU: nothing to fit).
        A single sensor without noise gets zero terms and a note.
    """
    g = np.asarray(gyro_error, dtype=np.float64)
    a = np.asarray(accel_error, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
        raise ValueError(f"gyro_error and accel_error must both be (N, 3), got {g.shape} and {a.shape}")
    if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
        raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
    n = g.shape[0]
    tau_grid = default_taus(n, rate_hz) if taus is None else np.asarray(taus, dtype=np.float64)
    quiet = [
        (sensor, axis)
        for sensor, data in (("gyro", g), ("accel", a))
        for i, axis in enumerate(AXES)
        if not np.any(data[:, i] != data[0, i])
    ]
    if len(quiet) == 6:
        what = "the raw IMU output equals the truth" if against == "truth" else "the IMU output is constant"
        raise AllanError(
            f"{source or 'recording'}: {what} on every axis (an ideal IMU, e.g. --imu ideal): "
            "no noise to fit; record with a noisy IMU (e.g. the default preset paper-3dm-e10a)"
        )
    curves: dict[tuple[str, str], AllanCurve] = {}
    for sensor, data in (("gyro", g), ("accel", a)):
        for i, axis in enumerate(AXES):
            t, ad, err = _oadev(data[:, i], rate_hz, tau_grid)
            if (sensor, axis) in quiet:
                ad, err = np.zeros_like(t), np.zeros_like(t)
                fit = AllanFit.zero(t)
            else:
                fit = fit_allan(t, ad, n, rate_hz, fit_range, white_deficit_s)
            curves[(sensor, axis)] = AllanCurve(sensor, axis, t, ad, err, fit)
    notes: list[str] = []
    if not static:
        notes.append(
            "recording is not static: the errors include deterministic terms (scale factor, "
            "misalignment, g-sensitivity, filter lag) that the N/B/K model does not describe"
        )
    if quiet:
        notes.append(f"no noise at all on {', '.join(f'{s}.{x}' for s, x in quiet)}: terms 0 there")
    return AllanResult(
        float(rate_hz), n, curves, source=source, static=static, notes=tuple(notes), against=against
    )


def has_truth(rec: Recording) -> bool:
    """Whether ``rec``'s truth arrays are a simulated truth (a user's recording has none)."""
    return rec.has_truth and rec.metadata.get("source") != SOURCE_RECORDING


def allan_from_recording(
    rec: Recording,
    *,
    taus: ArrayLike | None = None,
    fit_range: tuple[float, float] | None = None,
    source: str | None = None,
    against: str = "auto",
) -> AllanResult:
    """Allan analysis of a recording's raw IMU against its truth or its mean (module docstring).

    Uneven stamps (jitter, short gaps) are resampled to the median rate (:func:`even_series`,
    its limits; the method and the stamps' jitter in :attr:`AllanResult.timing` and a note, the
    fit from :data:`RESAMPLED_FIT_MIN_INTERVALS` up with the interpolation's loss modelled).
    Against the truth ``static`` is set when the true body rate stays below
    :data:`STATIC_RATE_TOL` and the true specific force varies by less than
    :data:`STATIC_FORCE_TOL`; against the mean it is assumed. ``source`` (default: the
    recording's experiment name) labels the result.
    """
    if against not in AGAINST:
        raise AllanError(f"--against: expected one of {', '.join(AGAINST)}, got {against!r}")
    label = str(rec.metadata.get("experiment", "")) if source is None else source
    if len(rec) < 2 * MIN_AVERAGES:
        raise AllanError(f"{label or 'recording'} has {len(rec)} samples: too short for an Allan deviation")
    truth = has_truth(rec)
    if against == "truth" and not truth:
        raise AllanError(f"{label or 'recording'}: --against truth needs a simulated truth, this has none")
    mode = ("truth" if truth else "mean") if against == "auto" else against
    if mode == "truth":
        static = bool(np.max(np.abs(rec.body_rate)) < STATIC_RATE_TOL) and bool(
            np.max(np.ptp(rec.specific_force, axis=0)) < STATIC_FORCE_TOL
        )
        g, a = rec.gyro - rec.body_rate, rec.accel - rec.specific_force
    else:
        static = True
        g, a = rec.gyro - rec.gyro.mean(axis=0), rec.accel - rec.accel.mean(axis=0)
    rate, (g, a), timing = even_series(rec.time_ns, (g, a), label or "recording")
    deficit = 0.0
    if timing["method"] == RESAMPLED:  # the interpolation's loss is in the fit (even_series)
        deficit = timing["white_deficit_s"]
        lo = RESAMPLED_FIT_MIN_INTERVALS / rate
        fit_range = (lo, math.inf) if fit_range is None else (max(fit_range[0], lo), fit_range[1])
        timing["fit_tau_min_s"] = fit_range[0]
    if mode == "mean":
        from testbench.evaluation.allan_static import check_static

        check_static(g, a, rate, label or "recording")
    result = allan_from_series(
        g,
        a,
        rate,
        taus=taus,
        fit_range=fit_range,
        source=label,
        static=static,
        against=mode,
        white_deficit_s=deficit,
    )
    notes = result.notes if timing["method"] == AS_RECORDED else (*result.notes, timing_note(timing))
    return dataclasses.replace(result, notes=notes, timing=timing)


# --------------------------------------------------------------------------------------------------
# Comparison with the configured model
# --------------------------------------------------------------------------------------------------


def compare_to_model(
    result: AllanResult, model: ImuModel, rtol: Mapping[str, float] | None = None
) -> dict[str, Any]:
    """Fitted versus configured ``N``, ``B``, ``K`` per sensor and axis, with a pass/fail verdict.

    Only *reliable* taus count here: those with at least :data:`RELIABLE_AVERAGES` averages
    (``tau <= T / 30``), where the Allan deviation's statistical error is below ~13 %.
    For each term: ``configured``, ``fitted``, ``ratio`` (fitted / configured, ``None`` when
    configured is 0), ``identifiable`` (the configured term carries >= 50 % of the configured Allan
    variance at some reliable tau) and ``ok``:

    - identifiable term: ``|fitted / configured - 1| <= rtol[term]``, or within :data:`COVERAGE`
      times the fit's stated 1-sigma (a short record cannot do better than its statistics);
    - configured 0: the fitted term carries less than 50 % of the measured Allan variance at every
      reliable tau (nothing is detected where none was configured -- the same share that makes a
      configured term identifiable);
    - configured but not identifiable: not judged (``ok`` is ``None``).

    The tolerances are fixed (default :data:`DEFAULT_RTOL`), not scaled with the record length: a
    bias instability whose floor emerges only near ``T / 30`` is judged on few averages, and a
    1 h record can miss the 20 % bound for ``B`` by chance (see the report numbers).

    Returns
    -------
    dict
        ``{"ok": bool, "failures": [str], "gyro": {"x": {"N": {...}, "B": {...}, "K": {...}}, ...},
        "accel": {...}}`` (JSON-ready).
    """
    tol = dict(DEFAULT_RTOL)
    tol.update(rtol or {})
    out: dict[str, Any] = {"ok": True, "failures": [], "rtol": tol}
    for sensor in SENSORS:
        sm: SensorModel = getattr(model, sensor)
        out[sensor] = {}
        for i, axis in enumerate(AXES):
            c = result.curves[(sensor, axis)]
            reliable = c.tau * result.rate_hz * RELIABLE_AVERAGES <= result.n_samples
            tau = c.tau[(c.tau >= c.fit.tau_range[0]) & (c.tau <= c.fit.tau_range[1]) & reliable]
            terms = model_avar_terms(sm, tau)
            total = terms["N"] + terms["B"] + terms["K"]
            entry: dict[str, Any] = {}
            for term in TERMS:
                conf = float(getattr(sm, TERM_FIELDS[term])[i])
                fit = c.fit.term(term)
                share = float(np.max(terms[term][:, i] / np.where(total[:, i] > 0, total[:, i], np.inf)))
                identifiable = conf > 0.0 and share >= IDENTIFIABLE_SHARE
                if conf == 0.0:
                    fitted_avar = ieee_term_avar(term, fit, tau)
                    measured = np.interp(tau, c.tau, c.adev)
                    ok: bool | None = bool(np.all(fitted_avar < IDENTIFIABLE_SHARE * measured**2))
                elif identifiable:  # within the tolerance, or within 3 of the fit's stated 1-sigma
                    ok = abs(fit - conf) <= max(tol[term] * conf, COVERAGE * c.fit.term_sigma(term))
                else:
                    ok = None
                entry[term] = {
                    "configured": conf,
                    "fitted": fit,
                    "sigma": c.fit.term_sigma(term),
                    "ratio": fit / conf if conf > 0.0 else None,
                    "identifiable": identifiable,
                    "ok": ok,
                }
                if ok is False:
                    out["ok"] = False
                    what = f"ratio {fit / conf:.3f}" if conf > 0 else "configured 0"
                    out["failures"].append(f"{sensor}.{axis}.{term}: fitted {fit:.4g} vs {conf:.4g} ({what})")
            out[sensor][axis] = entry
    return out


__all__ = [
    "AGAINST",
    "AGAINST_LABEL",
    "AS_RECORDED",
    "AllanCurve",
    "AllanError",
    "AllanFit",
    "AllanResult",
    "DEFAULT_RTOL",
    "GAP_FACTOR",
    "MAX_BRIDGED_FRACTION",
    "MAX_GAP_INTERVALS",
    "MAX_INTERVAL_SPREAD",
    "RESAMPLED",
    "RESAMPLED_FIT_MIN_INTERVALS",
    "UNIFORM_TOL",
    "allan_from_recording",
    "allan_from_series",
    "check_even_sampling",
    "compare_to_model",
    "default_taus",
    "even_series",
    "fit_allan",
    "fit_uncertainty",
    "has_truth",
    "ieee_adev",
    "ieee_term_avar",
    "model_adev",
    "model_avar_terms",
    "timing_note",
]
