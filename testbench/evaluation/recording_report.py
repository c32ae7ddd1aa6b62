"""Statistics, scores and the report of a recording processed by ``testbench process``.

A foreign recording has no simulated truth: what can be said about it is its timing (the ingest
report), its IMU statistics, each estimator's attitude and diagnostics and -- when the recording
carries a reference attitude -- each estimator's error against it.

Scoring against a reference (:func:`reference_scores`): errors are ``estimate - reference`` per
angle (our eq. (6) Euler angles, wrapped), over the samples after the warm-up that lie inside the
reference's time range, with :func:`testbench.evaluation.metrics.attitude_stats`. A foreign
reference's heading has an arbitrary offset from ours (no magnetometer: heading is unobservable,
and the reference's world frame need not share our heading zero), so it is rotated about the
vertical by the offset at the first scored sample before the statistics: the heading error is
drift since then. Roll and pitch do not depend on that offset (``Rz(d) C`` changes only heading).
Simulated truth (a testbench file) shares our nav frame and is scored as is.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from filters import Flag
from filters.conventions import EULER_NAMES, euler_to_quat, quat_multiply, quat_to_euler, wrap_angle
from testbench.core.outputs import atomic_write
from testbench.core.results import RunResult
from testbench.evaluation.attitude_scores import heading_drift_rate
from testbench.evaluation.bias_check import bias_check_markdown, check_biases
from testbench.evaluation.metrics import attitude_stats
from testbench.recording.ingest import IngestReport, Reference

AXES = ("x", "y", "z")


def _f(x: float) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def scored_mask(run: RunResult, warmup_s: float, ref: Reference | None) -> np.ndarray:
    """Samples after the warm-up (and inside the reference's time range)."""
    t = run.recording.time_ns
    mask = (t - t[0]) >= int(round(warmup_s * 1e9))
    return mask & ref.valid if ref is not None else mask


def imu_statistics(run: RunResult) -> dict[str, Any]:
    """Per-axis mean, standard deviation, min and max of the gyro (rad/s) and accelerometer (m/s^2)."""
    rec = run.recording
    out: dict[str, Any] = {}
    for name, arr in (("gyro_rad_s", rec.gyro), ("accel_m_s2", rec.accel)):
        out[name] = {
            ax: {
                "mean": _f(np.mean(arr[:, k])),
                "std": _f(np.std(arr[:, k])),
                "min": _f(np.min(arr[:, k])),
                "max": _f(np.max(arr[:, k])),
            }
            for k, ax in enumerate(AXES)
        }
    norm = np.linalg.norm(rec.accel, axis=1)
    out["accel_norm_m_s2"] = {"mean": _f(norm.mean()), "std": _f(norm.std())}
    return out


def estimate_summary(run: RunResult, mask: np.ndarray) -> dict[str, Any]:
    """Per estimator: mean and final Euler angles (deg), heading drift (deg/s), flagged samples."""
    t = run.recording.time
    out: dict[str, Any] = {}
    for name, track in run.estimates.items():
        e = np.degrees(track.euler)
        heading = np.degrees(np.unwrap(track.euler[:, 2]))
        flags = np.asarray(track.flags)
        counts = {f.name.lower(): int(np.count_nonzero(flags & int(f))) for f in Flag if f.name}
        out[name] = {
            "filter": track.filter,
            "gyro_source": track.gyro_source,
            "mean_deg": {k: _f(np.mean(e[mask, i])) for i, k in enumerate(EULER_NAMES)},
            "final_deg": {k: _f(e[-1, i]) for i, k in enumerate(EULER_NAMES)},
            "heading_drift_deg_s": _f(heading_drift_rate(t[mask], heading[mask])),
            "flagged_samples": {k: v for k, v in counts.items() if v},
        }
    return out


def aligned_reference(ref: Reference, estimate_q: np.ndarray, first: int) -> np.ndarray:
    """The reference rotated about the vertical so its heading equals the estimate's at ``first``.

    Unchanged for a reference with an observable heading (simulated truth).
    """
    if ref.heading_observable:
        return ref.quaternion
    d = float(wrap_angle(quat_to_euler(estimate_q[first])[2] - quat_to_euler(ref.quaternion[first])[2]))
    return quat_multiply(euler_to_quat([0.0, 0.0, d]), ref.quaternion)


def reference_scores(run: RunResult, ref: Reference, mask: np.ndarray) -> dict[str, Any]:
    """Error statistics (deg) of every estimator against the reference (module docstring)."""
    if not np.any(mask):
        return {}
    first = int(np.argmax(mask))
    t = run.recording.time[mask]
    out: dict[str, Any] = {}
    for name, track in run.estimates.items():
        q_ref = aligned_reference(ref, track.quaternion, first)
        stats = attitude_stats(t, track.euler[mask], quat_to_euler(q_ref[mask]), 0.0)
        out[name] = {k: {m: _f(v) for m, v in s.as_dict().items()} for k, s in stats.items()}
    return out


def _table(rows: list[list[str]], head: list[str]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _num(x: Any, fmt: str = ".4g") -> str:
    return "n/a" if x is None else format(x, fmt)


def report_markdown(metrics: dict[str, Any]) -> str:
    """The report text of :func:`write_recording_report` (from the metrics alone)."""
    ing = metrics["input"]
    est = metrics["estimation"]
    lines = [f"# Processed recording: {Path(ing['path']).name}", ""]
    lines += ["## Input", ""]
    rows = [
        ["file", f"`{ing['path']}`"],
        [
            "format",
            ing["format"] + (f" ({ing['details']['decoder']})" if "decoder" in ing["details"] else ""),
        ],
        ["IMU topic", f"`{ing['topic']}` ({ing['msgtype']})" if ing["topic"] else "CSV columns"],
        ["time", _time_text(ing)],
        [
            "body frame",
            f"{ing['body_frame']} (scored in ours: x right, y forward, z up, the tables below; the MCAP "
            f"is in {_frames_text(metrics)})",
        ],
        [
            "reference",
            ing["reference"] + (f" (nav {ing['reference_nav']})" if ing["reference"] != "none" else ""),
        ],
        ["samples", f"{ing['samples']} of {ing['messages']} messages/rows"],
        ["duration", f"{ing['duration_s']:.3f} s from t0 = {ing['start_s']:.9f} s"],
        [
            "rate",
            f"{ing['rate_hz']:.6g} Hz (median interval {ing['dt_median_s']:.6g} s, jitter "
            f"{ing['dt_jitter_s']:.3g} s std)",
        ],
        [
            "uniform",
            "yes: the estimators get one dt"
            if ing["uniform"]
            else "no: the estimators get each sample's own interval",
        ],
        ["gaps", f"{ing['gaps']} (longest {ing['gap_max_s']:.6g} s, {ing['gap_total_s']:.6g} s missing)"],
        ["reordered / repeated", f"{ing['reordered']} sorted, {ing['duplicates_dropped']} dropped"],
    ]
    if "units" in ing["details"]:
        u = ing["details"]["units"]
        rows.append(
            [
                "CSV",
                f"columns {ing['details']['mapping']}; units gyro {u['gyro']}, accel {u['accel']}, "
                f"time {ing['details'].get('time', '')}",
            ]
        )
    lines += _table(rows, ["", ""]) + [""]
    lines += [f"- {n}" for n in ing["notes"]] + ([""] if ing["notes"] else [])
    lines += ["## IMU statistics", ""]
    stats = metrics["imu"]
    rows = []
    for name, unit in (("gyro_rad_s", "rad/s"), ("accel_m_s2", "m/s^2")):
        for ax in AXES:
            s = stats[name][ax]
            rows.append(
                [f"{name.split('_')[0]} {ax} ({unit})", *(_num(s[k]) for k in ("mean", "std", "min", "max"))]
            )
    lines += _table(rows, ["", "mean", "std", "min", "max"]) + [""]
    n = stats["accel_norm_m_s2"]
    lines += [f"|a|: mean {_num(n['mean'])} m/s^2, std {_num(n['std'])} (gravity {est['gravity']:g})", ""]
    lines += ["## Estimators", ""]
    lines += [
        f"Chain from {est['source']}; warm-up {est['warmup_s']:g} s excluded from means and scores.",
        "",
    ]
    rows = []
    for name, s in metrics["estimates"].items():
        m, f = s["mean_deg"], s["final_deg"]
        flagged = ", ".join(f"{k} {v}" for k, v in s["flagged_samples"].items()) or "none"
        rows.append(
            [
                f"`{name}`",
                s["filter"],
                s["gyro_source"],
                *(_num(m[k], ".3f") for k in EULER_NAMES),
                *(_num(f[k], ".3f") for k in EULER_NAMES),
                _num(s["heading_drift_deg_s"], ".3g"),
                flagged,
            ]
        )
    head = [
        "estimator",
        "filter",
        "gyro",
        "mean roll",
        "mean pitch",
        "mean heading",
        "final roll",
        "final pitch",
        "final heading",
        "heading drift (deg/s)",
        "flagged samples",
    ]
    lines += _table(rows, head) + [""]
    if "bias_check" in metrics:
        lines += ["## Gyro-bias estimates against a plausible range", ""]
        lines += bias_check_markdown(metrics["bias_check"]) + [""]
    scores = metrics.get("scores")
    if scores:
        lines += ["## Against the reference", ""]
        ref_heading = (
            "heading as is (simulated truth)"
            if metrics["input"]["format"] == "testbench" and "simulated" in ing["reference"]
            else "heading after removing its offset at the first scored sample (drift only)"
        )
        lines += [
            f"Error = estimate - reference (deg), {metrics['scored_samples']} scored samples; {ref_heading}.",
            "",
        ]
        rows = []
        for name, s in scores.items():
            rows.append(
                [
                    f"`{name}`",
                    *(
                        f"{_num(s[k]['rmse'], '.4f')} / {_num(s[k]['mean'], '.4f')} / "
                        f"{_num(s[k]['max_abs'], '.3f')}"
                        for k in EULER_NAMES
                    ),
                ]
            )
        lines += _table(rows, ["estimator", *(f"{k} RMSE / mean / max" for k in EULER_NAMES)]) + [""]
    elif metrics["input"]["reference"] == "none":
        lines += ["No reference attitude in the recording: nothing is scored.", ""]
    lines += ["## Figures", ""] + [f"- `figures/{f}`" for f in metrics["figures"]] + [""]
    return "\n".join(lines)


def _frames_text(metrics: dict[str, Any]) -> str:
    frames = metrics.get("output_frames")
    if not frames:
        return "ours"
    return f"the input's frames: {frames['frames']}"


def _time_text(ing: dict[str, Any]) -> str:
    if ing["format"] == "csv":
        return str(ing["details"].get("time", "csv"))
    if ing["format"] == "testbench":
        return "the file's sample times"
    return "header stamps" if ing["time_source"] == "header" else "log (receive) times"


def recording_metrics(
    run: RunResult,
    ref: Reference | None,
    ingest: IngestReport,
    *,
    warmup_s: float,
    gravity: float,
    source: str,
    figures: list[str],
    bias_bound: tuple[np.ndarray, str] | None = None,
) -> dict[str, Any]:
    """Everything ``metrics.json`` holds (JSON-ready).

    ``bias_bound``: the plausible gyro-bias range per axis (rad/s) and how it was formed; each
    estimator's bias estimate after the warm-up is checked against it (``bias_check``,
    :func:`testbench.evaluation.bias_check.check_biases`)."""
    mask = scored_mask(run, warmup_s, ref)
    out: dict[str, Any] = {
        "input": ingest.as_dict(),
        "estimation": {"source": source, "warmup_s": warmup_s, "gravity": gravity, "settings": run.settings},
        "imu": imu_statistics(run),
        "estimates": estimate_summary(run, mask if np.any(mask) else np.ones(len(mask), dtype=bool)),
        "scored_samples": int(np.count_nonzero(mask)) if ref is not None else 0,
        "figures": figures,
    }
    if ref is not None:
        out["scores"] = reference_scores(run, ref, mask)
    if bias_bound is not None:
        t = run.recording.time
        after = t >= t[0] + warmup_s if len(t) else np.zeros(0, dtype=bool)
        rows = after if np.any(after) else np.ones(len(t), dtype=bool)
        biases = {n: tr.bias for n, tr in run.estimates.items()}
        out["bias_check"] = check_biases(biases, bias_bound[0], rows, bias_bound[1])
    return out


def streamed_recording_metrics(
    scorer: Any,
    ingest: IngestReport,
    *,
    settings: Any,
    warmup_s: float,
    gravity: float,
    source: str,
    figures: list[str],
    bias_bound: tuple[np.ndarray, str] | None = None,
) -> dict[str, Any]:
    """:func:`recording_metrics`'s dict from a
    :class:`~testbench.evaluation.recording_stream.RecordingScorer` that saw every chunk (the
    estimates never joined); ``bias_bound`` as there (the peaks accumulated by the scorer)."""
    out: dict[str, Any] = {
        "input": ingest.as_dict(),
        "estimation": {"source": source, "warmup_s": warmup_s, "gravity": gravity, "settings": settings},
        "imu": scorer.imu_statistics(),
        "estimates": scorer.estimate_summary(),
        "scored_samples": scorer.scored if scorer.ref is not None else 0,
        "figures": figures,
    }
    if scorer.ref is not None:
        out["scores"] = scorer.reference_scores()
    if bias_bound is not None:
        out["bias_check"] = check_biases(scorer.bias_peaks(), bias_bound[0], slice(None), bias_bound[1])
    return out


def write_recording_report(out_dir: Path, metrics: dict[str, Any]) -> None:
    """``report.md`` and ``metrics.json`` in ``out_dir`` (each written atomically)."""
    atomic_write(out_dir / "metrics.json", (json.dumps(metrics, indent=2, sort_keys=True) + "\n").encode())
    atomic_write(out_dir / "report.md", report_markdown(metrics).encode("utf-8"))
