"""Error statistics per motion class: where in the motion each estimator is good or bad.

The class definition (one, for every estimator)
-----------------------------------------------
A sample's class is rules 1-3 of the paper's section 3.2 applied to the **truth**: eq. (10) on the
true specific force, ``alpha_true = | |f_true|/g - 1 |`` (g), against the thresholds ``beta``
(eq. (11), under the reading the reference ACF is configured with) and ``h`` of the run's reference
ACF (role ``acf``; else the first ACF; else ``beta = 0`` and the default ``h = 0.3 g``):

- ``static``: ``alpha_true <= beta`` (rule 1: static or uniform motion),
- ``low``: ``beta < alpha_true <= h`` (rule 2),
- ``high``: ``alpha_true > h`` (rule 3).

Why the truth and not the ACF's own (noisy) ``alpha``: the class then says what the motion *was*,
not what one estimator's detector made of it, so every estimator -- the CF, the peers, and a broken
ACF -- is scored on the same samples, and the ACF's own class shares (``motion_class_fraction`` of
:func:`testbench.evaluation.metrics.score_run`) can be set beside it as a measure of its detector.
Consequence: at rest the truth has ``alpha_true = 0`` exactly and is ``static``, while a noisy
accelerometer's ``alpha`` usually exceeds ``beta`` (about 4.5e-7 g^2 for the paper's sensor), so
the ACF itself reports ``low`` there; the two shares differ by design.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.conventions import EULER_NAMES, STANDARD_GRAVITY
from filters.gains import H_DEFAULT, accel_beta
from testbench.core.results import RunResult
from testbench.evaluation.score_kernels import class_stats

#: Motion classes by code 0, 1, 2 (rules 1-3); the same names as the ACF's ``motion_class``.
CLASS_NAMES = ("static", "low", "high")
#: Angles scored per class (heading is unobservable without a magnetometer).
CLASS_ANGLES = tuple(a for a in EULER_NAMES if a != "heading")
#: One-line statement of the definition, carried into metrics.json and the report.
DEFINITION = (
    "rules 1-3 on the truth: alpha_true = | |f_true|/g - 1 | (eq. (10), true specific force) against "
    "the reference ACF's beta (eq. (11)) and h; the same classes for every estimator"
)


def run_gravity(run: RunResult) -> float:
    """``g`` (m/s^2) of the run's simulation config, else the standard gravity."""
    try:
        return float(json.loads(run.recording.metadata["config_json"])["simulation"]["gravity_m_s2"])
    except (KeyError, ValueError, TypeError):
        return STANDARD_GRAVITY


def acf_thresholds(run: RunResult, name: str) -> tuple[float | None, float | None]:
    """``beta`` (eq. (11), under the estimator's reading) and ``h`` (g) of ACF ``name`` from the
    run's settings; ``(None, None)`` when they are not recorded."""
    try:
        spec = json.loads(run.settings["estimators"])[name]
        beta = accel_beta(
            np.asarray(spec["accel_noise_std"], dtype=np.float64),
            run_gravity(run),
            reading=spec.get("beta_reading", "variance_g2"),
            k=float(spec.get("beta_k", 3.0)),
            accel_bias=np.asarray(spec.get("accel_bias", 0.0), dtype=np.float64),
        )
        return float(beta), float(spec["h"])
    except (KeyError, ValueError, TypeError):
        return None, None


def beta_unit(run: RunResult, name: str) -> str:
    """Unit of ACF ``name``'s beta: ``g^2`` under the ``variance_g2`` reading of eq. (11), else ``g``."""
    try:
        reading = json.loads(run.settings["estimators"])[name].get("beta_reading", "variance_g2")
    except (KeyError, ValueError, TypeError, AttributeError):
        reading = "variance_g2"
    return "g^2" if reading == "variance_g2" else "g"


def reference_acf(run: RunResult, acf_role: str | None = None) -> str | None:
    """The ACF whose thresholds define the classes: ``acf_role`` if it is an ACF, else the first."""
    return reference_acf_of({n: e.filter for n, e in run.estimates.items()}, acf_role)


def reference_acf_of(filters: Mapping[str, str], acf_role: str | None = None) -> str | None:
    """:func:`reference_acf` of estimator name -> filter kind (in run order)."""
    acfs = [n for n, kind in filters.items() if kind == "acf"]
    if acf_role in acfs:
        return acf_role
    return acfs[0] if acfs else None


def classify(alpha: ArrayLike, beta: float, h: float) -> NDArray[np.int8]:
    """Rules 1-3 on ``alpha`` (g): 0 where ``alpha <= beta``, 1 where ``beta < alpha <= h``, 2 above."""
    a = np.asarray(alpha, dtype=np.float64)
    return np.where(a <= beta, 0, np.where(a <= h, 1, 2)).astype(np.int8)


def truth_alpha(specific_force: ArrayLike, gravity: float) -> NDArray[np.float64]:
    """eq. (10) on the true specific force: ``| |f|/g - 1 |`` (g) per sample."""
    f = np.asarray(specific_force, dtype=np.float64)
    return np.abs(np.linalg.norm(f, axis=1) / gravity - 1.0)


def truth_classes(run: RunResult, acf_role: str | None = None) -> tuple[NDArray[np.int8], float, float]:
    """Per-sample class of the run (see the module docstring) and the ``beta``, ``h`` used.

    The run's estimates only name the reference ACF; a run without estimates yet (the public API's
    recording) gives the same classes through ``run.settings`` and :func:`truth_classes_of`.
    """
    return truth_classes_of(run, {n: e.filter for n, e in run.estimates.items()}, acf_role)


def truth_classes_of(
    run: RunResult, filters: Mapping[str, str], acf_role: str | None = None
) -> tuple[NDArray[np.int8], float, float]:
    """:func:`truth_classes` with the estimators (name -> filter kind, in run order) given apart."""
    name = reference_acf_of(filters, acf_role)
    beta, h = acf_thresholds(run, name) if name else (None, None)
    beta = 0.0 if beta is None else beta
    h = H_DEFAULT if h is None else h
    alpha = truth_alpha(run.recording.specific_force, run_gravity(run))
    return classify(alpha, beta, h), beta, h


def _json(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def class_scores(
    run: RunResult,
    scored: ArrayLike,
    acf_role: str | None = None,
    *,
    errors_deg: Mapping[str, ArrayLike] | None = None,
    truth: tuple[NDArray[np.int8], float, float] | None = None,
    euler_defined: ArrayLike | None = None,
) -> dict[str, Any]:
    """Per-class roll and pitch error statistics of every estimator, JSON-ready.

    Parameters
    ----------
    run : RunResult
    scored : (N,) bool array_like
        The scored window (warm-up excluded), as in :func:`~testbench.evaluation.metrics.score_run`.
    acf_role : str, optional
        Name of the reference ACF (its ``beta`` and ``h`` set the classes).
    errors_deg : mapping, optional
        Each estimator's ``degrees(run.attitude_error(name))``, already formed by the caller (the
        same values; computed here where missing).
    truth : tuple, optional
        :func:`truth_classes` of ``run`` and ``acf_role``, already formed by the caller.
    euler_defined : (N,) bool array_like, optional
        The samples whose Euler angles are defined
        (:func:`testbench.evaluation.attitude_scores.euler_defined` of the truth): the roll/pitch
        statistics leave the others out (``n_euler`` per class says how many were kept); the class
        shares (``n_samples``, ``fraction``, ``n``) count every scored sample. All when None.

    Returns
    -------
    dict
        ``definition`` (text), ``reference_acf``, ``beta``, ``h`` (g), ``n_samples`` and ``fraction``
        per class (scored samples), and ``estimators``: name -> class -> ``n``, ``n_euler`` and, per
        angle (``roll``, ``pitch``), ``rmse``, ``mean``, ``max_abs`` (deg, over the ``n_euler``
        samples; None when there are none).
    """
    mask = np.asarray(scored, dtype=bool)
    classes, beta, h = truth_classes(run, acf_role) if truth is None else truth
    cls = classes[mask]
    total = int(cls.size)
    counts = {label: int(np.count_nonzero(cls == c)) for c, label in enumerate(CLASS_NAMES)}
    # the Euler statistics over the scored samples away from gimbal lock, grouped by class, each group
    # in time order: one gather per estimator, and each class's rows a slice of it (the same values
    # in the same order as a per-class mask)
    emask = mask if euler_defined is None else mask & np.asarray(euler_defined, dtype=bool)
    ecls = classes[emask]
    eorder = np.argsort(ecls, kind="stable")
    bounds = np.searchsorted(ecls[eorder], np.arange(len(CLASS_NAMES) + 1))
    n_euler = {label: int(bounds[c + 1] - bounds[c]) for c, label in enumerate(CLASS_NAMES)}
    rows = np.flatnonzero(emask)[eorder]
    angles = [(i, angle) for i, angle in enumerate(EULER_NAMES) if angle in CLASS_ANGLES]
    columns = np.array([i for i, _ in angles], dtype=np.int64)
    per_est: dict[str, dict[str, Any]] = {}
    for name in run.estimates:
        given = None if errors_deg is None else errors_deg.get(name)
        err = np.degrees(run.attitude_error(name)) if given is None else np.asarray(given, dtype=np.float64)
        # rmse, mean, max |e| per class and angle: NumPy's bits in one compiled pass
        stats_of = np.empty((len(CLASS_NAMES), len(angles), 3))
        class_stats(np.ascontiguousarray(err), rows, bounds, columns, stats_of)
        entry: dict[str, Any] = {}
        for code, label in enumerate(CLASS_NAMES):
            stats: dict[str, Any] = {"n": counts[label], "n_euler": n_euler[label]}
            for a, (_, angle) in enumerate(angles):
                rmse, mean, max_abs = stats_of[code, a]
                stats[angle] = (
                    {"rmse": _json(rmse), "mean": _json(mean), "max_abs": _json(max_abs)}
                    if n_euler[label]
                    else {"rmse": None, "mean": None, "max_abs": None}
                )
            entry[label] = stats
        per_est[name] = entry
    return {
        "definition": DEFINITION,
        "reference_acf": reference_acf(run, acf_role),
        "beta": _json(beta),
        "h": _json(h),
        "n_samples": counts,
        "fraction": {k: (v / total if total else 0.0) for k, v in counts.items()},
        "estimators": per_est,
    }


__all__ = [
    "CLASS_ANGLES",
    "CLASS_NAMES",
    "DEFINITION",
    "acf_thresholds",
    "beta_unit",
    "class_scores",
    "classify",
    "reference_acf",
    "run_gravity",
    "truth_alpha",
    "truth_classes",
]
