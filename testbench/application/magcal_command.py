"""``testbench magcal RECORDING --out DIR``: hard and soft iron of a magnetometer (issue 26).

The recording is read by :func:`testbench.recording.ingest.load_recording` (a CSV with magnetometer
columns, :mod:`testbench.recording.ingest_csv_mag`; a ROS bag's ``sensor_msgs/msg/MagneticField``
topic, ``--mag TOPIC`` or the only one, put on the IMU samples by the reader -- interpolated rows are
not independent readings, which the residuals' correlation inflation of the sigmas takes into
account; a testbench MCAP with ``/mag/raw``) and fitted by
:func:`testbench.evaluation.magcal.fit_ellipsoid` in our body frame (``--body`` names the input's
axes, as for ``process``). Held repeats are dropped (a slower
magnetometer's samples repeated on the IMU's rows) and samples flagged saturated by the reader left
out. The field magnitude is ``--field-uT`` (e.g. the World Magnetic Model's for the place), else the
simulated truth's median ``|B|`` when the recording has one, else not given (``det W = 1``). With a
given field, the readings' own magnitude differing from it by more than :data:`FIELD_MARGIN` is
flagged (a scale error, or a place whose field is not the one given).

Outputs in ``DIR``, written only once the fit has succeeded (refused: nothing written, exit 2):

- ``magcal.json``: hard iron (uT), soft iron, the correction ``W``, the field, each with its
  1-sigma; residual RMS, coverage, condition, what was read;
- ``mag.toml``: the fit as an experiment's ``[magnetometer]`` keys, ``hard_iron = ["x uT", ...]`` and
  ``soft_iron = [[...], [...], [...]]`` (the sensor model ``mag = soft_iron B + hard_iron + noise``;
  merge them into that table);
- ``magcal.png``: the raw and the corrected readings in three projections, the fitted sphere.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

# Light imports only at module level: the CLI registers this command at start-up.

OUTPUTS = ("magcal.json", "mag.toml", "magcal.png")
#: A given field and the readings' own magnitude differing by more than this share is flagged.
FIELD_MARGIN = 0.10
#: Points drawn per projection of the figure (plotting only).
FIGURE_POINTS = 4000


def add_magcal_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``testbench magcal``."""
    p = sub.add_parser(
        "magcal", help="magnetometer hard and soft iron (ellipsoid fit) of a recording: JSON, preset, figure"
    )
    p.add_argument(
        "file", help="recording with a magnetometer: CSV (mx..mz columns), ROS bag, testbench MCAP"
    )
    p.add_argument("--out", required=True, help="output directory (magcal.json, mag.toml, magcal.png)")
    p.add_argument("--force", action="store_true", help="replace an existing calibration")
    p.add_argument(
        "--field-uT", dest="field_ut", type=float, help="local field magnitude (uT; default: fitted)"
    )
    p.add_argument(
        "--location",
        help="LAT,LON[,ALT_M]: the field magnitude from the World Magnetic Model there (with --date)",
    )
    p.add_argument("--date", help="YYYY-MM-DD of the recording, for --location")
    p.add_argument(
        "--model",
        choices=("auto", "sym", "diag", "eye"),
        default="auto",
        help="soft iron: sym(metric), diag(onal), eye (hard iron only); auto: the most the data determine",
    )
    p.add_argument("--topic", help="sensor_msgs/msg/Imu topic of a ROS bag (default: the only one)")
    p.add_argument("--mag", help="sensor_msgs/msg/MagneticField topic of a ROS bag (default: the only one)")
    p.add_argument(
        "--time", choices=("header", "log"), default="header", help="ROS bags: header or log times"
    )
    p.add_argument("--fix-time", action="store_true", help="sort unsorted samples, drop repeated stamps")
    p.add_argument(
        "--body", choices=("flu", "rfu", "frd"), help="input body axes (default: flu for ROS, rfu else)"
    )
    p.add_argument("--columns", action="append", help="CSV: ROLE=NAME|INDEX,... (time, gx..az, mx..mz)")
    p.add_argument(
        "--units", action="append", help="CSV: GROUP=UNIT,... (mag=uT|gauss|nT|T|mG, gyro=deg/s, ...)"
    )
    p.add_argument("--rate", type=float, help="fixed sample rate (Hz) instead of the time stamps")
    p.set_defaults(func=cmd_magcal)


def cmd_magcal(args: argparse.Namespace) -> int:
    """``testbench magcal FILE --out DIR`` (module docstring)."""
    from testbench.application.reader_options import reader_options

    result = magcal_report(
        Path(args.file),
        Path(args.out),
        force=args.force,
        field_ut=args.field_ut,
        location=args.location,
        date=args.date,
        model=args.model,
        body_frame=args.body,
        fix_time=args.fix_time,
        mag=args.mag,
        **reader_options(args.topic, args.time, args.columns, args.units, args.rate),
    )
    fit = result["fit"]
    b = ", ".join(
        f"{v:.3g} +- {s:.2g}" for v, s in zip(fit["hard_iron_uT"], fit["hard_iron_sigma_uT"], strict=True)
    )
    print(f"{result['source']}: {fit['samples']} distinct samples, model {fit['model']}")
    print(f"  hard iron (x, y, z) = {b} uT")
    print(f"  soft iron = {json.dumps([[round(v, 4) for v in row] for row in fit['soft_iron']])}")
    print(
        f"  field {fit['field_uT']:.4g} +- {fit['field_sigma_uT']:.2g} uT ({result['field_source']}), "
        f"residual RMS {fit['residual_rms_uT']:.3g} uT, coverage {fit['coverage']['cells_visited']} of "
        f"{fit['coverage']['cells']} cells"
    )
    for note in result["notes"]:
        print(f"note: {note}")
    print(", ".join(result["files"]))
    return 0


def _magnetometer(rec: Any, report: Any, path: Path) -> Any:
    """The recording's magnetometer samples to fit: held repeats dropped, saturated samples left out."""
    import numpy as np

    from testbench.evaluation.magcal import MagcalError, distinct_samples

    if rec.mag is None:
        raise MagcalError(
            f"{path}: no magnetometer in the recording (a CSV needs mx, my, mz columns with a unit, a bag "
            "a MagneticField topic)"
        )
    m = np.asarray(rec.mag, dtype=np.float64)
    saturated = report.details.get("mag_saturated", {})
    keep = np.ones(len(m), dtype=bool)
    if saturated:  # flagged in the file's axes: compared there
        from filters.conventions import body_from_ours

        file_axes = body_from_ours(m, report.body_frame)
        for role, flag in saturated.items():
            keep &= file_axes[:, "xyz".index(role[1])] != flag["value_T"]
    return distinct_samples(m[keep]), int(np.count_nonzero(~keep))


def _wmm_field(location: str | None, date: str | None, field_ut: float | None) -> tuple[float, str]:
    """``--location LAT,LON[,ALT_M] --date YYYY-MM-DD``: the World Magnetic Model's field magnitude
    (tesla) there and its source, through the simulation's one WMM function."""
    from testbench.core.errors import ConfigError
    from testbench.simulation.magnetometer import local_field

    if location is None or date is None:
        raise ConfigError("--location" if location is None else "--date", "--location and --date go together")
    if field_ut is not None:
        raise ConfigError("--field-uT", "give the field either as --field-uT or as --location and --date")
    parts = location.split(",")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        values = []
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise ConfigError(
            "--location", f"expected LAT,LON or LAT,LON,ALT_M in degrees and metres, got {location!r}"
        )
    table = {
        "latitude_deg": values[0],
        "longitude_deg": values[1],
        "altitude_m": values[2] if len(values) == 3 else 0.0,
    }
    try:
        env = local_field({**table, "date": date}, "--location")
    except ConfigError as exc:  # the table's keys back to this command's options
        if exc.key == "--location.date":
            raise ConfigError("--date", exc.problem) from None
        raise ConfigError("--location", f"{exc.key.rpartition('.')[2]} {exc.problem}") from None
    return float(math.hypot(*env.field_enu_t)), f"the World Magnetic Model: {env.source}"


def magcal_report(
    path: Path,
    out: Path,
    *,
    force: bool = False,
    field_ut: float | None = None,
    location: str | None = None,
    date: str | None = None,
    model: str = "auto",
    body_frame: str | None = None,
    fix_time: bool = False,
    mag: str | None = None,
    **reader_options: Any,
) -> dict[str, Any]:
    """Fit and write the outputs (module docstring); the summary returned (``magcal.json``'s content).

    ``mag``: a ROS bag's ``sensor_msgs/msg/MagneticField`` topic (default: the only one)."""
    import numpy as np

    from testbench.core.errors import ConfigError
    from testbench.core.interrupts import deferred_signals
    from testbench.core.outputs import atomic_write, check_dir_output, clean_stale_partials
    from testbench.evaluation.magcal import fit_ellipsoid, fit_to_dict
    from testbench.recording.ingest import load_recording

    if field_ut is not None and not (math.isfinite(field_ut) and 1.0 <= field_ut <= 1000.0):
        raise ConfigError("--field-uT", f"expected a field magnitude of 1 .. 1000 uT, got {field_ut!r}")
    wmm = None if location is None and date is None else _wmm_field(location, date, field_ut)
    if mag == "none":
        raise ConfigError("--mag", "magcal calibrates the magnetometer: give its topic, not none")
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", f"{out} exists and is not a directory")
    check_dir_output(out, OUTPUTS, force, "the calibration")
    rec, _, report = load_recording(
        path, reference="none", body_frame=body_frame, fix_time=fix_time, mag=mag, **reader_options
    )
    m, dropped = _magnetometer(rec, report, path)
    notes: list[str] = []
    if dropped:
        notes.append(f"{dropped} samples left out: flagged saturated by the reader")
    truth = rec.magnetic_field
    if wmm is not None:
        field, source = wmm
    elif field_ut is not None:
        field, source = field_ut * 1e-6, "--field-uT"
    elif truth is not None and np.all(np.isfinite(truth[:1])):
        field, source = float(np.median(np.linalg.norm(truth, axis=1))), "the simulated truth's median |B|"
    else:
        field, source = None, "not given: det W = 1, the fitted radius"
    fit = fit_ellipsoid(m, field, model=model)
    if model == "auto" and fit.model != "sym":
        kind = "hard iron only" if fit.model == "eye" else "scale factors only"
        cells = f"{fit.coverage['cells_visited']} of {fit.coverage['cells']}"
        notes.append(
            f"soft iron fitted as {fit.model} ({kind}): the readings visit {cells} cells of the sphere, "
            "too few for a symmetric soft iron; turn the sensor through all orientations for one"
        )
    if field is not None and abs(fit.radius - field) > FIELD_MARGIN * field:
        notes.append(
            f"the readings' own magnitude {fit.radius * 1e6:.4g} uT differs from the field {field * 1e6:.4g} "
            f"uT ({source}) by {abs(fit.radius / field - 1):.0%}, more than {FIELD_MARGIN:.0%}: a scale "
            "error of the sensor, or a place whose field is not the one given"
        )
    summary: dict[str, Any] = {
        "source": path.name,
        "input": str(path),
        "input_format": report.format,
        "body_frame": "rfu (ours; the input's axes: " + report.body_frame + ")",
        "field_source": source,
        "fit": fit_to_dict(fit),
        "model_forward": "m = soft_iron B + hard_iron; the correction W (m - hard_iron), W = soft_iron^-1",
        "method": "Li & Griffiths (2004) algebraic ellipsoid fit refined by scipy least_squares on the "
        "geometric residual; 1-sigma from s^2 (J^T J)^-1 (testbench/evaluation/magcal.py)",
        "notes": notes,
    }
    files = [out / name for name in OUTPUTS]
    summary["files"] = [str(f) for f in files]
    toml_text = mag_preset_toml(summary)
    with deferred_signals() as stop:
        out.mkdir(parents=True, exist_ok=True)
        clean_stale_partials(out)
        plot_magcal(m, fit, files[2], path.name)
        stop.check()
        atomic_write(files[1], toml_text.encode("utf-8"))
        stop.check()
        atomic_write(files[0], json.dumps(summary, indent=2, sort_keys=True).encode("utf-8"))
    return summary


def _toml_list(values: Any, digits: int = 9) -> str:
    return "[" + ", ".join(f"{float(v):.{digits}g}" for v in values) + "]"


def mag_preset_toml(summary: dict[str, Any]) -> str:
    """The fit as the experiments' ``[magnetometer]`` keys ``hard_iron`` (flux densities with their
    unit) and ``soft_iron`` (``mag = soft_iron B + hard_iron + noise``), the 1-sigma as comments."""
    fit = summary["fit"]
    rows = ", ".join(_toml_list(r) for r in fit["soft_iron"])
    sig = ", ".join(_toml_list(r, 2) for r in fit["soft_iron_sigma"])
    b = "[" + ", ".join(f'"{v:.6f} uT"' for v in fit["hard_iron_uT"]) + "]"
    b_sig = _toml_list(fit["hard_iron_sigma_uT"], 2)
    what = f"{fit['samples']} samples, model {fit['model']}, residual RMS {fit['residual_rms_uT']:.3g} uT"
    return "\n".join(
        [
            f"# Magnetometer calibration fitted by `testbench magcal` from {summary['source']} ({what}).",
            "# The sensor model of an experiment's [magnetometer] table (experiments/README.md):",
            "# mag = soft_iron B + hard_iron + noise, body frame. Merge these two keys into that table",
            "# (its field: a location and date, or intensity_uT, inclination_deg, declination_deg).",
            f"# Field {fit['field_uT']:.6g} uT ({summary['field_source']}).",
            "[magnetometer]",
            f"hard_iron = {b}  # 1-sigma {b_sig} uT",
            f"soft_iron = [{rows}]",
            f"# soft_iron 1-sigma: [{sig}]",
            "",
        ]
    )


def plot_magcal(m: Any, fit: Any, path: Path, title: str) -> None:
    """Raw and corrected readings (uT) in the xy, xz and yz planes with the fitted sphere's circle."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from testbench.core.outputs import atomic_write

    step = max(1, math.ceil(len(m) / FIGURE_POINTS))
    raw = np.asarray(m)[::step] * 1e6
    cor = fit.apply(np.asarray(m)[::step]) * 1e6
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    ring = np.linspace(0, 2 * np.pi, 200)
    r = fit.field * 1e6
    try:
        for ax, (i, j) in zip(axes, ((0, 1), (0, 2), (1, 2)), strict=True):
            ax.scatter(raw[:, i], raw[:, j], s=2, c="0.6", label="raw")
            ax.scatter(cor[:, i], cor[:, j], s=2, c="#1f77b4", label="corrected")
            ax.plot(r * np.cos(ring), r * np.sin(ring), "k-", lw=0.8, label=f"|B| = {r:.3g} uT")
            ax.set_xlabel(f"{'xyz'[i]} (uT)")
            ax.set_ylabel(f"{'xyz'[j]} (uT)")
            ax.set_aspect("equal", adjustable="datalim")
        axes[0].legend(loc="best", fontsize=8, markerscale=4)
        fig.suptitle(
            f"{title}: magnetometer calibration ({fit.model}), residual RMS {fit.residual_rms * 1e6:.3g} uT"
        )
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
    finally:
        plt.close(fig)
    atomic_write(path, buf.getvalue())
