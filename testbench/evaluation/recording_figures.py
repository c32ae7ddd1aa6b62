"""Figures of a processed recording (``testbench process``): IMU data, attitude, error vs reference.

PNG through matplotlib's headless Agg backend, each written atomically; time is seconds from the
first sample. At most :data:`MAX_POINTS` points per series are drawn (plotting only).
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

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
#: Each series is drawn as lines of at most this many points, each starting on the last point of
#: the one before (:func:`plot_pieces`). A long log decimated to :data:`MAX_POINTS` zigzags across
#: the whole panel at every point (4 M samples of a 200 Hz bag: one point a second), and Agg holds
#: a coverage cell for every pixel a path crosses until that path is drawn: as one line a series,
#: the three figures of such a log took 4.7 s and 212 MiB of peak RSS above the process, in pieces
#: of 2,000 points 2.5 s and 37 MiB (docs/performance.md, fourth round; a million-row CSV's two
#: figures 0.7 s either way). matplotlib's own ``agg.path.chunksize`` splits paths too, but drops
#: the vertex at each split and the two segments beside it (``RendererAgg.draw_path``): a
#: one-sample spike there would vanish. Here every point and segment is drawn; two pieces share
#: the point where they meet (their line caps overlap there instead of a line join).
PLOT_PIECE = 2000


def _save(fig: plt.Figure, path: Path) -> str:
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
    atomic_write(path, buf.getvalue())
    return path.name


def plot_pieces(ax: Any, t: np.ndarray, y: np.ndarray, fmt: str = "", **kw: Any) -> list[Any]:
    """``ax.plot(t, y, fmt, **kw)`` as lines of at most :data:`PLOT_PIECE` points, each from the
    last point of the one before (every point and segment drawn), in the first one's colour; only
    the first is labelled (one legend entry). Returns the lines."""
    n = len(t)
    lines = ax.plot(t[:PLOT_PIECE], y[:PLOT_PIECE], fmt, **kw)
    rest = {**kw, "label": "_nolegend_"}
    if not fmt:
        rest["color"] = lines[0].get_color()
    for k in range(PLOT_PIECE - 1, n - 1, PLOT_PIECE - 1):
        lines += ax.plot(t[k : k + PLOT_PIECE], y[k : k + PLOT_PIECE], fmt, **rest)
    return lines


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
        plot_pieces(axes[0], t[::s], rec.gyro[::s, k], lw=0.7, label=ax_name)
        plot_pieces(axes[1], t[::s], rec.accel[::s, k], lw=0.7, label=ax_name)
    axes[0].set_ylabel("gyro (rad/s)")
    axes[1].set_ylabel("accelerometer (m/s²)")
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
            plot_pieces(axes[k], t[::s], e[::s, k], lw=0.8, label=name)
    if ref is not None:
        first_est = next(iter(run.estimates.values()))
        r = np.degrees(quat_to_euler(aligned_reference(ref, first_est.quaternion, first)))
        for k in range(3):
            plot_pieces(axes[k], t[ref.valid][::s], r[ref.valid][::s, k], "k--", lw=0.8, label="reference")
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
                plot_pieces(axes[k], t[::s], err[::s, k], lw=0.8, label=name)
        for k, name in enumerate(EULER_NAMES):
            axes[k].set_ylabel(f"{name} error (deg)")
            axes[k].grid(alpha=0.3)
        axes[0].legend(loc="upper right", fontsize=7, ncol=4)
        axes[2].set_xlabel("time (s)")
        axes[0].set_title(f"{title}: estimate minus reference (scored samples)")
        fig.tight_layout()
        names.append(_save(fig, out / "attitude_error.png"))
    return names
