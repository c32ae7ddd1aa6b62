"""Figures of the reproduction (PNG, matplotlib Agg): the paper's Figures 5-10 and ACF diagnostics.

Per experiment three figures in the paper's layout, numbered as in the paper for the shipped
experiments (static: Figures 5-7, swing: Figures 8-10; other experiments get unnumbered names):

- ``figNN_<exp>_gyro.png``: gyro denoising, x/y/z subplots, raw / RLS / RW-RLS and the true body
  rate (rad/s) -- paper Fig. 5 (static), Fig. 8 (swing); colours as the paper's (raw blue, RLS red,
  RW-RLS yellow);
- ``figNN_<exp>_attitude.png``: roll / pitch / heading (deg): truth, CF, ACF -- Fig. 6, Fig. 9;
- ``figNN_<exp>_attitude_error.png``: estimate - truth (deg, heading wrapped): CF, ACF, with the
  warm-up window shaded and the +-0.1 deg settle band -- Fig. 7, Fig. 10;
- ``diag_<exp>_acf.png``: the ACF's eq. (10) ``alpha`` against ``beta`` (eq. (11)) and ``h``, its
  motion class (rules 1-3) beside the truth's class (:mod:`testbench.evaluation.class_scores`),
  with each class's share of samples in the legend, and the gain ``kp`` on an axis from 0 to
  ``kp_max`` (so that a gain that never leaves ``kp_max`` shows as such, and any drop is seen at
  its true size), with its minimum and mean as a fraction of ``kp_max``.

Where two series of a panel coincide -- their largest difference over the plotted samples is below
the width of the drawn line in data units (measured on the rendered axes, :func:`coincident_pairs`)
-- the panel says so in a note ("CF and ACF coincide: max |diff| ... < line width ..."), so a single
visible line is not mistaken for a missing estimator.

"CF" and "ACF" are the roles of :data:`testbench.evaluation.metrics.DEFAULT_ROLES` (``cf`` and ``rwrls_acf``,
the paper's full method). Long series are decimated for plotting only (never for metrics).

Each figure is drawn once: a fixed layout (:data:`FIG_WIDTH_IN` ...; only the left margin is measured,
to fit the widest y tick labels) instead of a layout engine, and PNG at zlib level 1. The 8,600-sample
series are drawn in full: a min/max decimation per pixel column would save about a quarter of the
line drawing but changes about 1 % of the pixels visibly (antialiasing), so it is not done.
"""

from __future__ import annotations

import contextlib
import gc
import io
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after selecting the headless backend)
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import FuncFormatter, NullFormatter  # noqa: E402

from filters.conventions import EULER_NAMES  # noqa: E402
from testbench.core.outputs import atomic_write  # noqa: E402
from testbench.core.results import RAW, RunResult  # noqa: E402
from testbench.evaluation.class_scores import acf_thresholds, beta_unit, truth_classes  # noqa: E402
from testbench.evaluation.metrics import DEFAULT_ROLES, GYRO_AXES, MOTION_CLASS_NAMES, SETTLE_THRESHOLD_DEG  # noqa: E402

#: Paper figure numbers (gyro, attitude, attitude error) of the shipped experiments.
PAPER_FIGURES: dict[str, tuple[int, int, int]] = {"static": (5, 6, 7), "swing": (8, 9, 10)}

#: Series colours: the paper's Fig. 5/8 (raw blue, RLS red, RW-RLS yellow) and Fig. 6/7
#: (reference black, CF blue, ACF red).
COLORS = {
    RAW: "#1f77b4",
    "rls": "#d62728",
    "rwrls": "#e6b000",
    "truth": "black",
    "cf": "#1f77b4",
    "acf": "#d62728",
}
LABELS = {RAW: "raw", "rls": "RLS", "rwrls": "RW-RLS", "cf": "CF", "acf": "ACF"}

#: Plot at most this many points per series (plotting only).
MAX_POINTS = 20_000
DPI = 110


def _stride(n: int, max_points: int) -> int:
    return max(1, math.ceil(n / max_points))


#: zlib level of the PNG files: 1 encodes about four times faster than the default 6, for files
#: about 15 % larger (the pixels are the same; PNG is lossless).
PNG_COMPRESS_LEVEL = 1

#: The fixed layout of the three-panel figures (inches): figure width, right and bottom margins,
#: the gap between panels, and the top margin with and without a legend row above the first panel.
#: Only the left margin depends on the data (the widest y tick labels and y label); it is measured.
#: A fixed layout draws each figure once (a constrained layout drew it once to lay it out, and again
#: for the coincidence notes and for the PNG: most of the time of the figures, issue 13).
FIG_WIDTH_IN, RIGHT_IN, BOTTOM_IN, GAP_IN = 9.0, 0.15, 0.46, 0.13
TOP_IN = {True: 0.6, False: 0.34}
#: Space kept free left of the y labels (inches).
LEFT_PAD_IN = 0.08


def _save(fig: Figure, path: Path) -> Path:
    """Render ``fig`` as PNG and write it atomically (temp file + ``os.replace``); close the figure."""
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
    atomic_write(path, buf.getvalue())
    return path


@contextlib.contextmanager
def _collector_paused() -> Iterator[None]:
    """Pause Python's cyclic garbage collector while the figures are drawn (restored after).

    Drawing creates many short-lived matplotlib objects, which trigger full collections of the
    whole heap of the run (about 0.2-0.4 s of the figures' 2 s, measured); the figures' own
    garbage (some 100 MB at most for the eight figures) is collected once the collector runs again.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _names(experiment: str) -> dict[str, str]:
    nums = PAPER_FIGURES.get(experiment)
    kinds = ("gyro", "attitude", "attitude_error")
    if nums:
        out = {k: f"fig{n:02d}_{experiment}_{k}.png" for n, k in zip(nums, kinds, strict=True)}
    else:
        out = {k: f"{experiment}_{k}.png" for k in kinds}
    out["diag"] = f"diag_{experiment}_acf.png"
    return out


def _title(experiment: str, kind: int, text: str) -> str:
    nums = PAPER_FIGURES.get(experiment)
    return f"Fig. {nums[kind]} {text} ({experiment})" if nums else f"{text} ({experiment})"


def _legend(fig: Figure, ax: Any) -> None:
    """One legend for the figure, above the first subplot (never over the data), in a fixed order."""
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda j: _LEGEND_ORDER.get(labels[j].split(" ")[0], 99))
    ax.legend(
        [handles[j] for j in order],
        [labels[j] for j in order],
        loc="lower center",
        bbox_to_anchor=(0.5, 1.0),
        ncol=len(labels),
        fontsize=8,
        frameon=False,
    )


_LEGEND_ORDER = {"warm-up": 0, "truth": 1, "raw": 2, "RLS": 3, "RW-RLS": 4, "CF": 5, "ACF": 6, "+-0.1": 7}


def _three_panels(run: RunResult, max_points: int, height: float = 7.5) -> tuple[Any, int, Any, Figure, Any]:
    """The recording, its plot stride and decimated time, and a figure of three stacked panels."""
    rec = run.recording
    k = _stride(len(rec), max_points)
    fig, axes = plt.subplots(3, 1, figsize=(FIG_WIDTH_IN, height), sharex=True, dpi=DPI)
    return rec, k, rec.time[::k], fig, axes


def _lay_out(fig: Figure, axes: Any, legend_row: bool) -> None:
    """Place the panels of ``fig`` (:data:`FIG_WIDTH_IN` ...): fixed margins, and a left margin that fits
    the widest y tick labels and y label of ``axes`` as they will be drawn (measured once)."""
    w, h = fig.get_size_inches()
    top = 1.0 - TOP_IN[legend_row] / h
    bottom = BOTTOM_IN / h
    n = len(axes)
    hspace = GAP_IN * n / (h * (top - bottom) - GAP_IN * (n - 1))  # gap as a fraction of a panel's height
    fig.subplots_adjust(left=1.0 / w, right=1.0 - RIGHT_IN / w, top=top, bottom=bottom, hspace=hspace)
    renderer = fig.canvas.get_renderer()
    need = max(ax.bbox.x0 - ax.yaxis.get_tightbbox(renderer).x0 for ax in axes)  # pixels left of the axes
    fig.subplots_adjust(left=need / fig.dpi / w + LEFT_PAD_IN / w)


def _shade_warmup(ax: Any, t0: float, warmup_s: float) -> None:
    if warmup_s > 0:
        ax.axvspan(t0, t0 + warmup_s, color="0.9", zorder=0, label="warm-up (not scored)")


def gyro_figure(
    run: RunResult, experiment: str, roles: Mapping[str, str], max_points: int = MAX_POINTS
) -> Figure:
    """Paper Fig. 5 / 8: raw, RLS and RW-RLS gyro output against the true body rate (rad/s)."""
    rec, k, t, fig, axes = _three_panels(run, max_points)
    present = [
        (role, RAW if role == RAW else roles.get(role, role))
        for role in (RAW, "rls", "rwrls")
        if role == RAW or roles.get(role, role) in run.denoised
    ]
    for i, (ax, name) in enumerate(zip(axes, GYRO_AXES, strict=True)):
        # Largest error first, so the best stream is drawn on top and stays visible.
        err = {s: float(np.sum((run.gyro(s)[:, i] - rec.body_rate[:, i]) ** 2)) for _, s in present}
        for z, (role, stream) in enumerate(sorted(present, key=lambda p: -err[p[1]])):
            label = LABELS[role] + ("" if stream == role else f" ({stream})")
            ax.plot(t, run.gyro(stream)[::k, i], color=COLORS[role], lw=0.6, label=label, zorder=2 + z)
        ax.plot(t, rec.body_rate[::k, i], color=COLORS["truth"], lw=1.0, ls="--", label="truth", zorder=10)
        ax.set_ylabel(f"gyro {name} (rad/s)")
        ax.grid(True, alpha=0.3)
    _legend(fig, axes[0])
    _lay_out(fig, axes, legend_row=True)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(_title(experiment, 0, "Gyro denoising"))
    return fig


def _estimators(run: RunResult, roles: Mapping[str, str]) -> list[tuple[str, str]]:
    return [(role, roles[role]) for role in ("cf", "acf") if roles.get(role) in run.estimates]


def attitude_figure(
    run: RunResult, experiment: str, roles: Mapping[str, str], max_points: int = MAX_POINTS
) -> Figure:
    """Paper Fig. 6 / 9: roll, pitch, heading (deg) of the truth, CF and ACF."""
    rec, k, t, fig, axes = _three_panels(run, max_points)
    truth = np.degrees(rec.euler[::k])
    notes: list[tuple[Any, dict[str, np.ndarray]]] = []
    for i, (ax, angle) in enumerate(zip(axes, EULER_NAMES, strict=True)):
        series = {}
        for role, name in _estimators(run, roles):
            est = np.degrees(run.estimates[name].euler[::k, i])
            ax.plot(t, est, color=COLORS[role], lw=0.8, label=f"{LABELS[role]} ({name})")
            series[LABELS[role]] = est
        ax.plot(t, truth[:, i], color=COLORS["truth"], lw=1.0, ls="--", label="truth")
        ax.set_ylabel(f"{angle} (deg)" + ("\nunobservable" if angle == "heading" else ""))
        ax.grid(True, alpha=0.3)
        notes.append((ax, series))
    _legend(fig, axes[0])
    _lay_out(fig, axes, legend_row=True)
    _note_coincident(fig, notes, "deg")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(_title(experiment, 1, "Attitude estimation"))
    return fig


def attitude_error_figure(
    run: RunResult,
    experiment: str,
    roles: Mapping[str, str],
    warmup_s: float = 0.0,
    max_points: int = MAX_POINTS,
) -> Figure:
    """Paper Fig. 7 / 10: estimate - truth (deg, heading wrapped) of CF and ACF."""
    rec, k, t, fig, axes = _three_panels(run, max_points)
    errors = {name: np.degrees(run.attitude_error(name)[::k]) for _, name in _estimators(run, roles)}
    notes: list[tuple[Any, dict[str, np.ndarray]]] = []
    for i, (ax, angle) in enumerate(zip(axes, EULER_NAMES, strict=True)):
        _shade_warmup(ax, float(rec.time[0]), warmup_s)
        series = {}
        for role, name in _estimators(run, roles):
            ax.plot(t, errors[name][:, i], color=COLORS[role], lw=0.8, label=f"{LABELS[role]} ({name})")
            series[LABELS[role]] = errors[name][:, i]
        notes.append((ax, series))
        for sign in (-1, 1):
            ax.axhline(
                sign * SETTLE_THRESHOLD_DEG,
                color="0.4",
                lw=0.7,
                ls=":",
                label=f"+-{SETTLE_THRESHOLD_DEG:g} deg" if sign > 0 else None,
            )
        ax.set_ylabel(f"{angle} error (deg)" + ("\ngyro drift" if angle == "heading" else ""))
        ax.grid(True, alpha=0.3)
    _legend(fig, axes[0])
    _lay_out(fig, axes, legend_row=True)
    _note_coincident(fig, notes, "deg")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(_title(experiment, 2, "Attitude estimation error, estimate - truth"))
    return fig


def coincident_pairs(
    fig: Figure, ax: Any, series: Mapping[str, np.ndarray], linewidth: float, *, draw: bool = True
) -> list[tuple[str, str, float, float]]:
    """Pairs of ``series`` (label -> plotted y values) that coincide on ``ax``: the largest absolute
    difference is below the drawn line's width in data units (``linewidth`` points, measured on the
    rendered axes; ``draw=False`` when the figure is already drawn). Returns ``(label_a, label_b,
    max_diff, line_width_in_data_units)`` per pair."""
    if draw:
        fig.canvas.draw()
    height_px = ax.get_window_extent().height
    y0, y1 = ax.get_ylim()
    if ax.get_yscale() != "linear" or height_px <= 0:
        return []
    width = linewidth * fig.dpi / 72.0 * abs(y1 - y0) / height_px
    labels = list(series)
    out = []
    for i, a in enumerate(labels):
        for b in labels[i + 1 :]:
            d = np.abs(np.asarray(series[a], dtype=np.float64) - np.asarray(series[b], dtype=np.float64))
            diff = float(np.nanmax(d)) if d.size else 0.0
            if diff < width:
                out.append((a, b, diff, width))
    return out


def _note_coincident(fig: Figure, panels: list[tuple[Any, Mapping[str, np.ndarray]]], unit: str) -> None:
    """Write the :func:`coincident_pairs` note into each of ``panels`` (axes, series drawn 0.8 pt).

    Called after :func:`_lay_out`: the panels' sizes are final (and their limits once autoscaled),
    so no draw is needed to measure them."""
    for ax, series in panels:
        notes = [
            f"{a} and {b} coincide: max |diff| {d:.2g} {unit} < line width {w:.2g} {unit}"
            for a, b, d, w in coincident_pairs(fig, ax, series, 0.8, draw=False)
        ]
        if notes:
            ax.text(
                0.01,
                0.97,
                "\n".join(notes),
                transform=ax.transAxes,
                va="top",
                ha="left",
                fontsize=7,
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "0.6", "lw": 0.5},
                zorder=20,
            )


def _shares(codes: np.ndarray) -> str:
    n = max(1, codes.size)
    return ", ".join(
        f"{c} {100.0 * np.count_nonzero(codes == k) / n:.1f} %" for k, c in enumerate(MOTION_CLASS_NAMES)
    )


def _decade_label(value: float, _pos: int | None = None) -> str:
    """A log axis' tick label as plain text: ``1e-3`` at a decade, blank elsewhere."""
    if not value > 0:
        return ""
    exponent = math.log10(value)
    return f"1e{round(exponent)}" if abs(exponent - round(exponent)) < 1e-9 else ""


def acf_diagnostics_figure(
    run: RunResult,
    experiment: str,
    roles: Mapping[str, str],
    max_points: int = MAX_POINTS,
    warmup_s: float = 0.0,
) -> Figure | None:
    """The ACF's eq. (10) ``alpha``, motion class (rules 1-3) and ``kp`` over time; None without an ACF.

    The class panel draws the ACF's own class and the truth's (the class every estimator is scored
    by), each with its shares over the scored window (after ``warmup_s``) in the legend; the kp
    axis runs from 0 to just above ``kp_max``.
    """
    acfs = [n for n, e in run.estimates.items() if e.filter == "acf"]
    if not acfs:
        return None
    name = roles.get("acf") if roles.get("acf") in acfs else acfs[0]
    track = run.estimates[name]
    rec, k, t, fig, axes = _three_panels(run, max_points, height=7.5)
    scored = rec.time >= rec.time[0] + warmup_s
    alpha_all = np.asarray(track.alpha, dtype=np.float64)
    alpha = alpha_all[::k]
    beta, h = acf_thresholds(run, name)
    ax = axes[0]
    ax.semilogy(t, np.maximum(alpha, 1e-9), color="#2ca02c", lw=0.6, label="alpha = | |a|/g - 1 |")
    if beta is not None and beta > 0:
        ax.axhline(
            beta,
            color="#9467bd",
            ls="--",
            lw=1.0,
            label=f"beta = {beta:.3g} {beta_unit(run, name)} (rule 1 below)",
        )
    if h is not None:
        ax.axhline(h, color="#d62728", ls="--", lw=1.0, label=f"h = {h:g} g (rule 3 above)")
    finite = alpha_all[np.isfinite(alpha_all) & (alpha_all > 0)]
    lo = min([v for v in (beta, float(np.percentile(finite, 1)) if finite.size else None) if v] or [1e-6])
    hi = max([v for v in (h, float(finite.max()) if finite.size else None) if v] or [1.0])
    ax.set_ylim(lo / 3.0, hi * 3.0)  # both thresholds and the alpha actually seen stay in view
    # decade labels as plain text ("1e-3"): matplotlib's default ones are mathtext, whose parser
    # cost a quarter of a second per process (issue 13)
    ax.yaxis.set_major_formatter(FuncFormatter(_decade_label))
    ax.yaxis.set_minor_formatter(NullFormatter())
    ax.set_ylabel("alpha (g), log")
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(True, alpha=0.3, which="both")
    ax = axes[1]
    own = np.asarray(track.motion_class)
    truth_cls, _, _ = truth_classes(run, name)
    ax.step(
        t,
        truth_cls[::k],
        where="post",
        color="0.6",
        lw=1.6,
        label=f"truth class: {_shares(truth_cls[scored])}",
    )
    ax.step(t, own[::k], where="post", color="0.1", lw=0.7, label=f"{name} class: {_shares(own[scored])}")
    ax.set_yticks([-1, 0, 1, 2], ["init", *MOTION_CLASS_NAMES])
    ax.set_ylim(-1.5, 3.2)
    ax.set_ylabel("motion class")
    ax.legend(loc="upper right", fontsize=7, title="share of scored samples", title_fontsize=7)
    ax.grid(True, alpha=0.3)
    ax = axes[2]
    kp = np.asarray(track.kp, dtype=np.float64)
    kp_max = float(np.nanmax(kp)) if np.isfinite(kp).any() else 1.0
    try:
        kp_max = float(json.loads(run.settings["estimators"])[name]["kp"])
    except (KeyError, ValueError, TypeError):
        pass
    ks = kp[scored & np.isfinite(kp)]
    summary = (
        f" min {np.min(ks) / kp_max:.3g}, mean {np.mean(ks) / kp_max:.4g} kp_max"
        if ks.size and kp_max
        else ""
    )
    ax.plot(t, kp[::k], color="#ff7f0e", lw=0.8, label=f"ACF kp ({name}):{summary}")
    series = {f"ACF kp ({name})": kp[::k]}
    cf = roles.get("cf")
    if cf in run.estimates:
        ax.plot(t, run.estimates[cf].kp[::k], color=COLORS["cf"], lw=0.8, ls="--", label=f"CF kp ({cf})")
        series[f"CF kp ({cf})"] = run.estimates[cf].kp[::k]
    ax.axhline(kp_max, color="0.5", lw=0.6, ls=":")
    ax.set_ylim(-0.05 * kp_max, 1.15 * kp_max)
    ax.set_ylabel("kp (rad/s), 0 .. kp_max")
    ax.set_xlabel("time (s)")
    ax.legend(loc="lower right", fontsize=7)
    ax.grid(True, alpha=0.3)
    _lay_out(fig, axes, legend_row=False)
    _note_coincident(fig, [(ax, series)], "rad/s")
    fig.suptitle(f"ACF diagnostics: eq. (10) alpha, rules 1-3, kp ({experiment}, {name})")
    return fig


def write_figures(
    out_dir: str | Path,
    runs: Mapping[str, RunResult | tuple[RunResult, Any]],
    *,
    roles: Mapping[str, str] | None = None,
    warmup_s: float | Mapping[str, float] | None = None,
    max_points: int = MAX_POINTS,
) -> list[Path]:
    """Write every experiment's figures as PNG into ``out_dir`` (created); return their paths.

    Parameters
    ----------
    out_dir : path
        Usually ``<run dir>/figures``.
    runs : mapping
        Experiment name -> :class:`RunResult`, or ``(RunResult, scores)`` as given to
        :func:`testbench.evaluation.report.write_report` (scores are then used for the roles and warm-up).
    roles : mapping, optional
        Overrides of :data:`~testbench.evaluation.metrics.DEFAULT_ROLES` (which estimator is CF, ACF ...).
    warmup_s : float or mapping, optional
        Warm-up window shaded in the error figures (default: from the scores or run settings).
    max_points : int
        Series longer than this are decimated by a constant stride for plotting.

    Returns
    -------
    list of Path
        Per experiment: gyro, attitude, attitude error and (if it has an ACF) diagnostics figure.
        Each file is saved to a temp file and renamed into place (``os.replace``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    with _collector_paused():
        for experiment, item in runs.items():
            paths += _experiment_figures(out, experiment, item, roles, warmup_s, max_points)
    return paths


def _experiment_figures(
    out: Path,
    experiment: str,
    item: RunResult | tuple[RunResult, Any],
    roles: Mapping[str, str] | None,
    warmup_s: float | Mapping[str, float] | None,
    max_points: int,
) -> list[Path]:
    """The figures of one experiment of :func:`write_figures`."""
    paths: list[Path] = []
    run, scores = item if isinstance(item, tuple) else (item, None)
    role = {**DEFAULT_ROLES, **((scores or {}).get("roles") or {}), **(dict(roles) if roles else {})}
    if isinstance(warmup_s, Mapping):
        w = warmup_s.get(experiment)
    else:
        w = warmup_s
    if w is None:
        w = (scores or {}).get("warmup_s", run.settings.get("warmup_s", 0.0))
    w = float(w)
    names = _names(experiment)
    paths.append(_save(gyro_figure(run, experiment, role, max_points), out / names["gyro"]))
    paths.append(_save(attitude_figure(run, experiment, role, max_points), out / names["attitude"]))
    paths.append(
        _save(attitude_error_figure(run, experiment, role, w, max_points), out / names["attitude_error"])
    )
    diag = acf_diagnostics_figure(run, experiment, role, max_points, warmup_s=w)
    if diag is not None:
        paths.append(_save(diag, out / names["diag"]))
    return paths


def warm_up() -> None:
    """Draw a small figure into memory and discard it: matplotlib's first drawing (fonts, the Agg
    renderer, the PNG writer) is paid before the run's figures (``testbench run`` does it in a
    thread while MuJoCo steps the first truth; nothing is written)."""
    fig, ax = plt.subplots(figsize=(2.0, 1.5), dpi=DPI)
    try:
        ax.plot([0.0, 1.0], [0.0, 1.0], lw=0.6, label="warm-up")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("x")
        ax.set_title("warm-up")
        ax.legend(fontsize=7)
        fig.savefig(io.BytesIO(), format="png", dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})
    finally:
        plt.close(fig)
