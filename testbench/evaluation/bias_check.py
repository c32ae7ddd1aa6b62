"""Gyro-bias estimates against the IMU's plausible range: the flag of a bias integral that ran away.

A complementary filter's PI integral (eq. (8)-(9)) is a gyro-bias estimate, and nothing in the paper
bounds it: motion the accelerometer cannot tell from gravity (a lever arm's or a hand's acceleration)
is integrated into "bias" (issue 23: 96 and 65 deg/s on a handheld log whose real bias is about
0.1 deg/s). This module states what a plausible bias is for an IMU and flags every estimator whose
estimate left that range. The same bound, as ``bias_limit = "imu"``, is the anti-windup clamp of
:mod:`filters.complementary`.

The plausible range (:func:`plausible_bias_bound`), per axis::

    bound_i = |bias_mean_i| + PLAUSIBLE_SIGMAS * sqrt(turn_on_bias_sigma_i^2 + bias_instability_i^2)

-- the fixed offset plus :data:`PLAUSIBLE_SIGMAS` (5) standard deviations of what is drawn per run
(turn-on) and what wanders in the run (the bias-instability floor), floored at
:data:`BOUND_FLOOR_DEG_S` so that a model with no bias error (``ideal``) still allows the estimate's
own noise. A Gaussian draw exceeds 5 sigma with probability 6e-7: an estimate beyond it is not the
sensor's bias. For a recording with no IMU model (``testbench process`` without ``--imu``) the bound
is :data:`RECORDING_DEFAULT_BOUND_DEG_S` (5 deg/s: above the turn-on bias of calibrated consumer MEMS
gyros, far below the runaway estimates a bias integral reaches on hand-held motion), stated as such.

The flag looks at the largest ``|b_i|`` over the scored samples of each estimator that has a bias
estimate (an estimator whose bias is zero throughout, such as ``gyro_only``, or not finite, has none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from testbench.simulation.imu_model import ImuModel

#: Standard deviations of the per-run bias spread that bound a plausible estimate.
PLAUSIBLE_SIGMAS = 5.0
#: Smallest bound (deg/s): the estimates' own noise (a CF at the default gains on the paper IMU at rest
#: peaks at 0.05 deg/s) is not a runaway integral; also the bound of a model without bias errors.
BOUND_FLOOR_DEG_S = 0.2
#: Bound of a recording without an IMU model (deg/s), see the module docstring.
RECORDING_DEFAULT_BOUND_DEG_S = 5.0

FloatArray = NDArray[np.float64]


def plausible_bias_bound(imu: ImuModel, sigmas: float = PLAUSIBLE_SIGMAS) -> FloatArray:
    """Per-axis bound (rad/s) on a plausible gyro bias of ``imu`` (module docstring)."""
    g = imu.gyro
    spread = np.hypot(np.asarray(g.turn_on_bias_sigma, dtype=np.float64), np.asarray(g.bias_instability))
    bound = np.abs(np.asarray(g.bias_mean, dtype=np.float64)) + sigmas * spread
    return np.maximum(bound, math.radians(BOUND_FLOOR_DEG_S))


def preset_bound_text(preset: str | None, sigmas: float = PLAUSIBLE_SIGMAS) -> str:
    """How the bound was formed, for the report."""
    name = f"`{preset}`" if preset else "the run's IMU model"
    return (
        f"|bias_mean| + {sigmas:g} x sqrt(turn-on sigma^2 + bias instability^2) of {name}'s gyro, "
        f"at least {BOUND_FLOOR_DEG_S:g} deg/s"
    )


def default_bound_text() -> str:
    return (
        f"the stated default {RECORDING_DEFAULT_BOUND_DEG_S:g} deg/s per axis (no IMU model given: "
        "pass --imu PRESET for the preset's own range)"
    )


def check_biases(biases: Mapping[str, ArrayLike], bound: ArrayLike, rows: Any, source: str) -> dict[str, Any]:
    """The flag of every estimator's bias estimate, JSON-ready.

    Parameters
    ----------
    biases : mapping name -> (N, 3) array
        Each estimator's bias estimate (rad/s) per sample.
    bound : (3,) array_like
        The plausible range per axis (rad/s).
    rows : index
        The scored samples (a slice or boolean mask).
    source : str
        How ``bound`` was formed (:func:`preset_bound_text`, :func:`default_bound_text`).

    Returns
    -------
    dict
        ``bound_rad_s``, ``bound_deg_s``, ``source``, ``estimators``: name -> ``max_abs_rad_s``
        (per axis) and ``exceeds`` (bool), only for estimators with a bias estimate; ``flagged``:
        the names that exceed it, in order.
    """
    b = np.asarray(bound, dtype=np.float64)
    per: dict[str, dict[str, Any]] = {}
    for name, bias in biases.items():
        arr = np.asarray(bias, dtype=np.float64)[rows]
        if arr.size == 0 or not np.all(np.isfinite(arr)) or not np.any(arr):
            continue  # no bias estimate (zero throughout, e.g. gyro_only, or not reported)
        peak = np.max(np.abs(arr), axis=0)
        per[name] = {"max_abs_rad_s": [float(x) for x in peak], "exceeds": bool(np.any(peak > b))}
    return {
        "bound_rad_s": [float(x) for x in b],
        "bound_deg_s": [math.degrees(float(x)) for x in b],
        "source": source,
        "estimators": per,
        "flagged": [n for n, e in per.items() if e["exceeds"]],
    }


def bias_check_markdown(check: Mapping[str, Any] | None) -> list[str]:
    """Report lines: the bound, each estimator's largest |b_i| (deg/s) and the flag."""
    if not check:
        return ["No IMU model recorded: the bias estimates are not checked."]
    bound = ", ".join(f"{x:.3g}" for x in check["bound_deg_s"])
    lines = []
    if check["flagged"]:
        names = ", ".join(f"`{n}`" for n in check["flagged"])
        lines += [
            f"**Flag: the bias estimate of {names} exceeds the plausible range** -- the estimate has "
            "absorbed something that is not gyro bias (motion the accelerometer cannot tell from "
            "gravity, an unobservable axis); for the CF/ACF an anti-windup bound (`bias_limit`, "
            "docs/readings.md) keeps it in range.",
            "",
        ]
    lines += [
        f"Plausible range per axis x, y, z: {bound} deg/s ({check['source']}). Largest |bias estimate| "
        "over the scored window:",
        "",
        "| estimator | max abs b x (deg/s) | max abs b y (deg/s) | max abs b z (deg/s) | within range |",
        "|---|---|---|---|---|",
    ]
    for name, e in check["estimators"].items():
        vals = " | ".join(f"{math.degrees(x):.4g}" for x in e["max_abs_rad_s"])
        lines.append(f"| `{name}` | {vals} | {'**no: flagged**' if e['exceeds'] else 'yes'} |")
    if not check["estimators"]:
        lines.append("| (no estimator with a bias estimate) | | | | |")
    return lines


__all__ = [
    "BOUND_FLOOR_DEG_S",
    "PLAUSIBLE_SIGMAS",
    "RECORDING_DEFAULT_BOUND_DEG_S",
    "bias_check_markdown",
    "check_biases",
    "default_bound_text",
    "plausible_bias_bound",
    "preset_bound_text",
]
