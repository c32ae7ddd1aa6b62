"""Outputs of ``testbench allan``: the Allan plot, the JSON summary, and the fitted IMU as a preset.

:func:`allan_summary` analyses a recording (:mod:`testbench.evaluation.allan`) without writing
anything, so a recording that cannot be analysed leaves no output; :func:`plot_allan` draws the
plot; :func:`fitted_imu_table` / :func:`fitted_preset_toml` turn the fit into an ``[imu]`` table
that ``--imu FILE.toml`` simulates, and :func:`testbench.simulation.kalibr.kalibr_from_imu_model`
of :func:`fitted_model` into a Kalibr ``imu.yaml``.

The fitted preset
-----------------
``preset = "ideal"`` plus, per sensor and axis, the fitted white noise ``N``, bias instability ``B``
and random walk ``K`` (SI), at the recording's rate (rounded to whole Hz when within 0.5 % of it:
a log's median interval rarely gives the nominal rate exactly, and the simulator needs a rate that
divides its physics rate). ``B`` needs a correlation-time range: the fit
saw the floor between the shortest and the longest fitted tau, and the Gauss-Markov sum of
:func:`testbench.simulation.imu_model.gauss_markov_terms` is flat for ``3 tau_min <= tau <=
tau_max``, so ``bias_instability_tau_s = (max(tau_lo, 1 / f), tau_hi)``: no correlation time below
one sample (a shorter one acts as extra white noise; measured: ``N`` 5 % high with ``tau_min = dt /
5`` and a strong floor), at the price of a floor that starts at ``3 / f``. What a static log
cannot show is not in it: constant biases (removed with the mean), scale factor, misalignment,
g-sensitivity, the output chain's filter (the fit starts at ``--tau-min``), range, quantisation.
"""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from testbench.core.samples import Recording
from testbench.evaluation.allan import (
    AGAINST_LABEL,
    AXES,
    SENSORS,
    TERM_FIELDS,
    TERMS,
    UNITS,
    AllanResult,
    allan_from_recording,
    compare_to_model,
    model_adev,
)
from testbench.simulation.imu_config import imu_model_from_config
from testbench.simulation.imu_model import ImuModel, SensorModel

#: A measured rate within this share of a whole number of Hz is written as that number.
NOMINAL_RATE_RTOL = 0.005

#: How the uncertainty is stated in every output.
UNCERTAINTY_NOTE = (
    "1-sigma per term from the best single tau: relative AVAR error sqrt(2/(J-1)) with J = floor(n/m) "
    "independent clusters (testbench/evaluation/allan.py, eq. (2))"
)

# --------------------------------------------------------------------------------------------------
# Plot and report
# --------------------------------------------------------------------------------------------------


def _atomic_savefig(fig: Any, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, format="png", dpi=110)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _fmt_terms(values: Sequence[float]) -> str:
    return " ".join(f"{v:9.3g}" for v in values)


def plot_allan(result: AllanResult, path: str | os.PathLike[str], configured: ImuModel | None = None) -> Path:
    """Write the Allan deviation plot (PNG, matplotlib Agg, atomic) of ``result`` to ``path``.

    One panel per sensor: measured ADEV per axis (markers), the fitted model (1) (dashed), the
    configured model's exact ADEV (dotted, when ``configured`` is given), and a table of fitted
    (and configured) ``N``, ``B``, ``K`` per axis.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(path)
    colors = {"x": "tab:red", "y": "tab:green", "z": "tab:blue"}
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.8), constrained_layout=True)
    try:
        for ax, sensor in zip(axes, SENSORS, strict=True):
            unit = UNITS[sensor]
            lines = [f"{'':6}{'N':>9} {'B':>9} {'K':>9}"]
            for i, axis in enumerate(AXES):
                c = result.curves[(sensor, axis)]
                ax.loglog(c.tau, c.adev, "o", ms=3.5, color=colors[axis], label=f"{axis} measured")
                ax.loglog(c.tau, c.fit.adev(c.tau), "--", lw=1.2, color=colors[axis], label=f"{axis} fit")
                f = c.fit
                lines.append(f"{axis} fit {_fmt_terms([f.noise_density, f.bias_instability, f.random_walk])}")
                if configured is not None:
                    sm: SensorModel = getattr(configured, sensor)
                    ax.loglog(c.tau, model_adev(sm, c.tau)[:, i], ":", lw=1.5, color=colors[axis],
                              label=f"{axis} configured")  # fmt: skip
                    conf = [sm.noise_density[i], sm.bias_instability[i], sm.random_walk[i]]
                    lines.append(f"{axis} cfg {_fmt_terms(conf)}")
            ax.set_title(f"{sensor}: Allan deviation of {AGAINST_LABEL[result.against].split(' (')[0]}")
            ax.set_xlabel("averaging time tau (s)")
            ax.set_ylabel(f"ADEV ({unit})")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, ncol=3, loc="upper right")
            units = f"N {unit}/sqrt(Hz), B {unit}, K {unit}/sqrt(s)"
            ax.text(0.02, 0.02, "\n".join([*lines, units]), transform=ax.transAxes, fontsize=7,
                    family="monospace", va="bottom",
                    bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "0.7"})  # fmt: skip
        title = f"{result.source or 'IMU'}: {result.duration_s:g} s at {result.rate_hz:g} Hz"
        if configured is not None:
            title += f", configured IMU '{configured.name}'"
        if not result.static:
            title += " (NOT static: deterministic errors included)"
        fig.suptitle(title)
        _atomic_savefig(fig, out)
    finally:
        plt.close(fig)
    return out


def result_to_dict(result: AllanResult) -> dict[str, Any]:
    """JSON-ready summary: rate, length, fitted terms and the ADEV curves."""
    out: dict[str, Any] = {
        "source": result.source,
        "rate_hz": result.rate_hz,
        "n_samples": result.n_samples,
        "duration_s": result.duration_s,
        "static": result.static,
        "notes": list(result.notes),
        "against": result.against,
        "series": AGAINST_LABEL[result.against],
        "fit_method": "reweighted NNLS of sigma^2 = N^2/tau + (0.664 B)^2 + K^2 tau/3, relative residuals",
        "uncertainty": UNCERTAINTY_NOTE,
        "timing": dict(result.timing),
    }
    for sensor in SENSORS:
        out[sensor] = {}
        for axis in AXES:
            c = result.curves[(sensor, axis)]
            f = c.fit
            out[sensor][axis] = {
                "N": f.noise_density,
                "B": f.bias_instability,
                "K": f.random_walk,
                "sigma": dict(zip(TERMS, f.sigma, strict=True)),
                "min_adev": f.min_adev,
                "tau_at_min": f.tau_at_min,
                "fit_tau_range": list(f.tau_range),
                "tau": c.tau.tolist(),
                "adev": c.adev.tolist(),
            }
    return out


def allan_summary(
    rec: Recording,
    model: ImuModel | None,
    source: str = "",
    *,
    against: str = "auto",
    tau_min_s: float | None = None,
) -> tuple[AllanResult, dict[str, Any]]:
    """Allan analysis of a recording, nothing written: the result and its summary dict.

    Parameters
    ----------
    rec : Recording
        The recording (its raw IMU is analysed; its ``imu_preset`` metadata is reported).
    model : ImuModel or None
        The IMU model the recording was made with, if known (the application's
        :func:`testbench.application.allan_inputs.configured_model`): it bounds the fit range
        (:meth:`ImuModel.allan_tau_min_s`) and the fitted terms are compared with it.
    source : str
        Name of the source shown in the plot and the summary (e.g. the file name).
    against : {"auto", "truth", "mean"}
        What the series is (:mod:`testbench.evaluation.allan`).
    tau_min_s : float, optional
        Shortest averaging time fitted (s); default: the configured model's
        :meth:`ImuModel.allan_tau_min_s` when known, else every tau. A part whose output chain
        low-pass filters its noise pulls the short-tau ADEV below ``N / sqrt(tau)``: fit above
        some twenty filter time constants.

    Returns
    -------
    result : AllanResult
    summary : dict
        :func:`result_to_dict` plus ``"imu_preset"``, ``"configured"``
        (``{"gyro": {"N": [..3], "B": [..], "K": [..]}, "accel": ...}`` or ``None``) and
        ``"comparison"`` (:func:`compare_to_model`, or ``None`` without a configured model).
    """
    # a part's output chain low-passes its white noise: fit only where (1) describes it
    lo = tau_min_s if tau_min_s is not None else (None if model is None else model.allan_tau_min_s())
    fit_range = None if lo is None else (lo, math.inf)
    result = allan_from_recording(rec, source=source, fit_range=fit_range, against=against)
    summary = result_to_dict(result)
    summary["imu_preset"] = rec.metadata.get("imu_preset")
    if model is None:
        summary["configured"] = None
        summary["comparison"] = None
    else:
        summary["configured"] = {
            s: {t: list(getattr(getattr(model, s), TERM_FIELDS[t])) for t in TERMS} for s in SENSORS
        }
        summary["comparison"] = compare_to_model(result, model)
    return result, summary


# --------------------------------------------------------------------------------------------------
# The fit as an IMU preset
# --------------------------------------------------------------------------------------------------


def fitted_imu_table(result: AllanResult, name: str) -> dict[str, Any]:
    """The ``[imu]`` table of the fitted model: ``ideal`` plus per-axis ``N``, ``B``, ``K`` (SI)."""
    rate = result.rate_hz
    nominal = float(round(rate))
    if nominal > 0 and abs(rate - nominal) <= NOMINAL_RATE_RTOL * rate:
        rate = nominal  # a logged 199.98 Hz is a 200 Hz part (and 200 Hz divides the physics rate)
    table: dict[str, Any] = {"preset": "ideal", "name": name, "output_rate_hz": rate}
    for sensor in SENSORS:
        fits = [result.curves[(sensor, a)].fit for a in AXES]
        lo = min(f.tau_range[0] for f in fits)
        hi = max(f.tau_range[1] for f in fits)
        tau_min = max(lo, 1.0 / result.rate_hz)
        table[sensor] = {
            "noise_density": [f.noise_density for f in fits],
            "bias_instability": [f.bias_instability for f in fits],
            "bias_instability_tau_s": [tau_min, max(hi, tau_min)],
            "random_walk": [f.random_walk for f in fits],
        }
    return table


def fitted_model(result: AllanResult, name: str) -> ImuModel:
    """The :class:`ImuModel` of :func:`fitted_imu_table`."""
    return imu_model_from_config(fitted_imu_table(result, name))


def _toml_float(x: float) -> str:
    s = repr(float(x))
    return s if math.isfinite(x) else "nan"


def fitted_preset_toml(result: AllanResult, name: str, source: str) -> str:
    """TOML text of :func:`fitted_imu_table`, with the fit's uncertainty as comments."""
    table = fitted_imu_table(result, name)
    lines = [
        f"# IMU preset fitted by `testbench allan` from {source}: {result.duration_s:g} s at "
        f"{result.rate_hz:g} Hz, Allan deviation of {AGAINST_LABEL[result.against]}.",
        "# Simulate it on the turntable: testbench simulate static --imu THIS.toml --out mine.mcap",
        "# Stochastic terms only (N, B, K); constant biases, scale factor and misalignment are not",
        "# observable in a static log. Values are SI; comments give the fit's 1-sigma per axis.",
        "[imu]",
        f'preset = "{table["preset"]}"',
        f'name = "{name}"',
        f"output_rate_hz = {_toml_float(table['output_rate_hz'])}",
    ]
    for sensor in SENSORS:
        unit = UNITS[sensor]
        lines += ["", f"[imu.{sensor}]"]
        units = {"N": f"{unit}/sqrt(Hz)", "B": unit, "K": f"{unit}/sqrt(s)"}
        for term in TERMS:
            key = TERM_FIELDS[term]
            vals = ", ".join(_toml_float(v) for v in table[sensor][key])
            sig = ", ".join(f"{result.curves[(sensor, a)].fit.term_sigma(term):.2g}" for a in AXES)
            lines.append(f"{key} = [{vals}]  # {term}, {units[term]}; 1-sigma {sig}")
        tau = table[sensor]["bias_instability_tau_s"]
        lines.append(f"bias_instability_tau_s = [{_toml_float(tau[0])}, {_toml_float(tau[1])}]  # s")
    return "\n".join(lines) + "\n"


__all__ = [
    "UNCERTAINTY_NOTE",
    "allan_summary",
    "fitted_imu_table",
    "fitted_model",
    "fitted_preset_toml",
    "plot_allan",
    "result_to_dict",
]
