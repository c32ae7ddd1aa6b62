"""Inputs and outputs of ``testbench allan``: read a recording, find its IMU model, write the fit.

The Allan analysis itself (:mod:`testbench.evaluation.allan`) takes the model as an argument; finding
it needs the experiment config parser, which belongs to the application stage.

Inputs: a testbench MCAP (``simulate`` / ``run``, with a simulated truth) or a user's own recording
-- a ROS 2 bag in MCAP, a ROS 2 / ROS 1 bag, a CSV -- read by
:func:`testbench.recording.ingest.load_recording` (the same reader as ``testbench process``).

Outputs (:func:`allan_report`), all in one directory and only once the analysis has succeeded (a
recording that cannot be analysed leaves no directory): ``allan.png`` (measured, fitted and --
when known -- configured Allan deviation), ``allan.json`` (fitted terms with their 1-sigma,
curves, what the series was, the comparison with the configured model), ``imu.yaml`` (Kalibr noise
file of the fit, per-axis values reduced by their maximum) and ``imu.toml`` (the fit as an IMU
preset: ``--imu imu.toml`` simulates it).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from testbench.application.config import config_from_table
from testbench.core.errors import ConfigError
from testbench.core.samples import Recording
from testbench.evaluation.allan import has_truth
from testbench.evaluation.allan_outputs import allan_summary, fitted_model, fitted_preset_toml, plot_allan
from testbench.simulation.imu_config import imu_model_from_config
from testbench.simulation.imu_model import ImuModel
from testbench.simulation.imu_presets import get_preset

#: File names written by :func:`allan_report`.
OUTPUT_FILES = ("allan.png", "allan.json", "imu.yaml", "imu.toml")


def configured_model(rec: Recording) -> ImuModel | None:
    """The effective IMU model a recording was simulated with (preset plus overrides), if known.

    Built from the ``config_json`` metadata with :func:`testbench.application.config.config_from_table`; if
    that fails (e.g. a motion CSV no longer at its path) only the ``[imu]`` table is rebuilt, and
    without ``config_json`` the ``imu_preset`` name is looked up. ``None`` when nothing fits, and
    for a user's own recording (no simulated truth: its config names no sensor it was made with).
    """
    if not has_truth(rec):
        return None
    text = rec.metadata.get("config_json")
    if text:
        try:
            table = json.loads(text)
        except json.JSONDecodeError:
            table = None
        if isinstance(table, dict):
            try:
                return config_from_table(table).imu
            except ConfigError:
                try:
                    return imu_model_from_config(table.get("imu", {}))
                except ConfigError:
                    pass
    name = rec.metadata.get("imu_preset")
    if name:
        try:
            return get_preset(name)
        except ConfigError:
            return None
    return None


def load_for_allan(path: str | os.PathLike[str], **reader_options: Any) -> tuple[Recording, str | None]:
    """The recording of ``path`` and its IMU topic (None for CSV and testbench files).

    ``reader_options`` go to :func:`testbench.recording.ingest.load_recording` (``topic``, ``time``,
    ``csv``, ``fix_time``); a testbench MCAP is read as it is (its truth kept). A bag's magnetometer
    is not read (``mag="none"``: the Allan deviation is of the gyro and accelerometer).
    """
    from testbench.recording.ingest import load_recording

    rec, _, report = load_recording(Path(path), reference="none", mag="none", **reader_options)
    return rec, (report.topic if report.format != "testbench" else None)


def allan_report(
    path: str | os.PathLike[str],
    out_dir: str | os.PathLike[str],
    *,
    force: bool = False,
    against: str = "auto",
    tau_min_s: float | None = None,
    **reader_options: Any,
) -> dict[str, Any]:
    """Allan analysis of a recording file into ``out_dir`` (:data:`OUTPUT_FILES`); the summary returned.

    Everything is computed before the directory is created, so a failure leaves nothing behind;
    an existing output is refused unless ``force``. See
    :func:`testbench.evaluation.allan_outputs.allan_summary` for the summary's keys; added here:
    ``"files"`` (what was written) and ``"fitted_name"``.
    """
    from testbench.core.interrupts import deferred_signals
    from testbench.core.outputs import atomic_write, check_dir_output, clean_stale_partials
    from testbench.simulation.kalibr import DEFAULT_ROSTOPIC, format_kalibr_yaml, kalibr_from_imu_model

    if tau_min_s is not None and not (math.isfinite(tau_min_s) and tau_min_s > 0.0):
        raise ConfigError("--tau-min", f"must be a number of seconds > 0, got {tau_min_s}")
    p, out = Path(path), Path(out_dir)
    files = [out / name for name in OUTPUT_FILES]
    check_dir_output(out, OUTPUT_FILES, force, "the analysis")
    rec, topic = load_for_allan(p, **reader_options)
    model = configured_model(rec)
    result, summary = allan_summary(rec, model, source=p.name, against=against, tau_min_s=tau_min_s)
    name = f"fit-{p.stem}"
    fitted = fitted_model(result, name)
    yaml_text = format_kalibr_yaml(kalibr_from_imu_model(fitted, rostopic=topic or DEFAULT_ROSTOPIC))
    toml_text = fitted_preset_toml(result, name, p.name)
    png, js, yml, tml = files
    summary["files"] = [str(f) for f in files]
    summary["fitted_name"] = name
    with deferred_signals() as stop:  # a signal stops before each file is written (exit 130 / 143)
        out.mkdir(parents=True, exist_ok=True)
        clean_stale_partials(out)
        plot_allan(result, png, model)
        stop.check()
        atomic_write(yml, yaml_text.encode("utf-8"))
        stop.check()
        atomic_write(tml, toml_text.encode("utf-8"))
        stop.check()
        atomic_write(js, json.dumps(summary, indent=2, sort_keys=True).encode("utf-8"))
    return summary


__all__ = ["OUTPUT_FILES", "allan_report", "configured_model", "load_for_allan"]
