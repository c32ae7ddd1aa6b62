"""Figures of a processed recording (``testbench process``): IMU data, attitude, error vs reference.

PNG through matplotlib's headless Agg backend, each written atomically; time is seconds from the
first sample. At most :data:`MAX_POINTS` points per series are drawn (plotting only).
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after selecting the headless backend)
import numpy as np  # noqa: E402

from filters.conventions import EULER_NAMES, euler_error, quat_to_euler  # noqa: E402
from testbench.core.outputs import atomic_write  # noqa: E402
from testbench.core.results import RunResult  # noqa: E402
from testbench.evaluation.recording_report import aligned_reference  # noqa: E402
from testbench.recording.ingest import Reference  # noqa: E402

MAX_POINTS = 20_000
DPI = 110
#: zlib level of the PNG files: 1 encodes several times faster than the default 6 (lossless either way).
PNG_COMPRESS_LEVEL = 1
#: Agg draws each line in pieces of this many vertices (``agg.path.chunksize``, set while saving only).
#: A long log decimated to :data:`MAX_POINTS` zigzags across the whole panel at every point (4 M
#: samples of a 200 Hz bag: one point a second), and Agg holds a coverage cell for every pixel a
#: path crosses until the path is drawn: unchunked, the three figures took 4.9 s and 310 MB above
#: the process (437 MiB peak); in pieces of 500, 2.9 s and 35 MB (the measurement in
#: docs/performance.md). Matplotlib documents the cost: a piece's ends are not joined to the next
#: piece's, a sub-pixel seam every 500 points.
AGG_PATH_CHUNK = 500


def _save(fig: plt.Figure, path: Path) -> str:
    buf = io.BytesIO()
    try:
        with plt.rc_context({"agg.path.chunksize": AGG_PATH_CHUNK}):
            fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
    atomic_write(path, buf.getvalue())
    return path.name


def write_recording_figures(
    out: Path, run: RunResult, ref: Reference | None, mask: np.ndarray, title: str
) -> list[str]:
    """``imu.png``, ``attitude.png`` and (with a reference) ``attitude_error.png``; returns their names."""
    out.mkdir(parents=True, exist_ok=True)
    rec = run.recording
    t = (rec.time_ns - rec.time_ns[0]) * 1e-9
    s = max(1, math.ceil(len(t) / MAX_POINTS))
    names = []
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for k, ax_name in enumerate("xyz"):
        axes[0].plot(t[::s], rec.gyro[::s, k], lw=0.7, label=ax_name)
        axes[1].plot(t[::s], rec.accel[::s, k], lw=0.7, label=ax_name)
    axes[0].set_ylabel("gyro (rad/s)")
    axes[1].set_ylabel("accelerometer (m/s$^2$)")
    axes[1].set_xlabel("time (s)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    axes[0].set_title(f"{title}: IMU data (our body frame)")
    fig.tight_layout()
    names.append(_save(fig, out / "imu.png"))

    first = int(np.argmax(mask)) if np.any(mask) else 0
    fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for name, track in run.estimates.items():
        e = np.degrees(track.euler)
        for k in range(3):
            axes[k].plot(t[::s], e[::s, k], lw=0.8, label=name)
    if ref is not None:
        first_est = next(iter(run.estimates.values()))
        r = np.degrees(quat_to_euler(aligned_reference(ref, first_est.quaternion, first)))
        for k in range(3):
            axes[k].plot(t[ref.valid][::s], r[ref.valid][::s, k], "k--", lw=0.8, label="reference")
    for k, name in enumerate(EULER_NAMES):
        axes[k].set_ylabel(f"{name} (deg)")
        axes[k].grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=4)
    axes[2].set_xlabel("time (s)")
    axes[0].set_title(
        f"{title}: attitude"
        + (
            " (reference heading aligned to the first estimator)"
            if ref is not None and not ref.heading_observable
            else ""
        )
    )
    fig.tight_layout()
    names.append(_save(fig, out / "attitude.png"))

    if ref is not None and np.any(mask):
        fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for name, track in run.estimates.items():
            q_ref = aligned_reference(ref, track.quaternion, first)
            err = np.degrees(euler_error(track.euler, quat_to_euler(q_ref)))
            err[~mask] = np.nan
            for k in range(3):
                axes[k].plot(t[::s], err[::s, k], lw=0.8, label=name)
        for k, name in enumerate(EULER_NAMES):
            axes[k].set_ylabel(f"{name} error (deg)")
            axes[k].grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=7, ncol=4)
        axes[2].set_xlabel("time (s)")
        axes[0].set_title(f"{title}: estimate minus reference (scored samples)")
        fig.tight_layout()
        names.append(_save(fig, out / "attitude_error.png"))
    return names
