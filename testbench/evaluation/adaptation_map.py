"""The map of where adaptation pays: ACF / CF tilt-RMSE ratio over motion intensity x IMU grade.

Input: one record per (IMU preset, motion scale, seed, ACF) with the ratio ``r = tilt RMSE of the
ACF / tilt RMSE of the CF`` on the same data (tilt RMSE: the frame-free tilt error of
:mod:`testbench.evaluation.attitude_scores`, the angle between the true and the estimated gravity
direction in the body, RMS over the scored window; heading is unobservable) and the motion's
intensity (the truth's largest ``alpha_true = | |f_true|/g - 1 |`` and its share of high-class samples,
:mod:`testbench.evaluation.class_scores`). Per cell the seeds give a 95 % Student-t interval of
``log r`` (:func:`testbench.evaluation.claim_stats.ratio_stats`, as the readings study), and a verdict
on the claim "ACF < CF":

- ``below 1`` (claim holds: the ACF is better, the whole interval below ``1 - tie``),
- ``above 1`` (claim fails: the ACF is worse, the whole interval above ``1 + tie``),
- ``at 1`` (tie: the interval within ``1 +- tie``),
- ``inconclusive`` (the seeds do not decide),

with the tie band :data:`~testbench.evaluation.paper.TIE_REL` (0.5 %).
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from testbench.evaluation.claim_stats import FAILS, HOLDS, INCONCLUSIVE, TIE, TIE_REL, ratio_stats  # noqa: E402
from testbench.evaluation.formatting import markdown_table  # noqa: E402

#: Verdict of "ACF < CF" -> what it says about the ratio.
WHERE = {HOLDS: "below 1", FAILS: "above 1", TIE: "at 1", INCONCLUSIVE: "inconclusive"}


def map_cells(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Group the per-seed records into cells (acf, preset, scale), each with its ratio statistics.

    Each record has ``acf``, ``preset``, ``scale``, ``seed``, ``ratio``, ``acf_tilt_rmse_deg``,
    ``cf_tilt_rmse_deg``, ``alpha_true_max_g``, ``high_share``. A cell has ``acf``, ``preset``,
    ``scale``, ``alpha_true_max_g``, ``high_share``, ``ratio`` (:meth:`RatioStats.as_dict`),
    ``where`` (below 1 / above 1 / at 1 / inconclusive), mean ``acf_tilt_rmse_deg`` and
    ``cf_tilt_rmse_deg``, and ``ratios`` (every seed's value).
    """
    groups: dict[tuple[str, str, float], list[Mapping[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["acf"], r["preset"], float(r["scale"])), []).append(r)
    cells = []
    for (acf, preset, scale), rs in groups.items():
        stats = ratio_stats([r["ratio"] for r in rs], TIE_REL, log=True)
        cells.append(
            {
                "acf": acf,
                "preset": preset,
                "scale": scale,
                "alpha_true_max_g": float(rs[0]["alpha_true_max_g"]),
                "high_share": float(rs[0]["high_share"]),
                "ratio": stats.as_dict(),
                "where": WHERE.get(stats.verdict or "", "n/a"),
                "acf_tilt_rmse_deg": float(np.mean([r["acf_tilt_rmse_deg"] for r in rs])),
                "cf_tilt_rmse_deg": float(np.mean([r["cf_tilt_rmse_deg"] for r in rs])),
                "ratios": [float(r["ratio"]) for r in rs],
                "seeds": [int(r["seed"]) for r in rs],
            }
        )
    return cells


def _cell_text(c: Mapping[str, Any]) -> str:
    r = c["ratio"]
    if r["mean"] is None:
        return "n/a"
    lo, hi = r["ci95"]
    ci = f" [{lo:.3f}, {hi:.3f}]" if r["n"] > 1 and lo is not None else ""
    return f"{r['mean']:.3f}{ci} {c['where']}"


def map_table(cells: Sequence[Mapping[str, Any]], acf: str) -> list[str]:
    """Markdown table for one ACF: rows = motion scale (with its intensity), columns = IMU preset."""
    mine = [c for c in cells if c["acf"] == acf]
    presets = list(dict.fromkeys(c["preset"] for c in mine))
    scales = sorted({c["scale"] for c in mine})
    by = {(c["preset"], c["scale"]): c for c in mine}
    rows = []
    for s in scales:
        first = next(c for c in mine if c["scale"] == s)
        row = [f"{s:g}", f"{first['alpha_true_max_g']:.3f}", f"{100.0 * first['high_share']:.1f} %"]
        row += [_cell_text(by[(p, s)]) if (p, s) in by else "n/a" for p in presets]
        rows.append(row)
    header = ["motion scale", "max alpha_true (g)", "high-class share", *[f"`{p}`" for p in presets]]
    return markdown_table(header, rows)


def findings(cells: Sequence[Mapping[str, Any]], acf: str, subject: str = "The ACF") -> list[str]:
    """Plain sentences: where the ACF (or ``subject``, another estimator set against the CF) is better,
    worse, equal, or undecided (generated from the cells)."""
    mine = sorted((c for c in cells if c["acf"] == acf), key=lambda c: (c["preset"], c["scale"]))
    out = []
    for where, say in (
        ("below 1", f"{subject} is **better** than the CF (ratio below 1 with 95 % confidence)"),
        ("above 1", f"{subject} is **worse** than the CF (ratio above 1 with 95 % confidence)"),
        ("at 1", "The two are **equal** within the 0.5 % tie band"),
        ("inconclusive", "The seeds **do not decide**"),
    ):
        hit = [c for c in mine if c["where"] == where]
        if hit:
            parts = ", ".join(f"`{c['preset']}` x {c['scale']:g} ({c['ratio']['mean']:.3f})" for c in hit)
            out.append(f"{say} at: {parts}.")
    if mine:
        best = min(mine, key=lambda c: c["ratio"]["mean"] if c["ratio"]["mean"] is not None else math.inf)
        worst = max(mine, key=lambda c: c["ratio"]["mean"] if c["ratio"]["mean"] is not None else -math.inf)
        b, w = best, worst
        out.append(
            f"Largest gain: `{b['preset']}` x {b['scale']:g} (ratio {b['ratio']['mean']:.3f}, tilt RMSE "
            f"{b['acf_tilt_rmse_deg']:.3g} vs {b['cf_tilt_rmse_deg']:.3g} deg); largest loss or smallest "
            f"gain: `{w['preset']}` x {w['scale']:g} (ratio {w['ratio']['mean']:.3f}, tilt RMSE "
            f"{w['acf_tilt_rmse_deg']:.3g} vs {w['cf_tilt_rmse_deg']:.3g} deg)."
        )
    return out


def map_figure_png(cells: Sequence[Mapping[str, Any]], title: str, dpi: int = 110) -> bytes:
    """The map as PNG: per ACF a panel of ratio vs max alpha_true, one line per preset, 95 % intervals,
    the line r = 1 and the tie band; markers by verdict (filled: decided, open: inconclusive)."""
    acfs = list(dict.fromkeys(c["acf"] for c in cells))
    fig, axes = plt.subplots(
        1, len(acfs), figsize=(5.2 * len(acfs), 4.4), squeeze=False, layout="constrained"
    )
    markers = {"below 1": "v", "above 1": "^", "at 1": "o", "inconclusive": "o", "n/a": "x"}
    for ax, acf in zip(axes[0], acfs, strict=True):
        mine = [c for c in cells if c["acf"] == acf and c["ratio"]["mean"] is not None]
        ax.axhspan(1 - TIE_REL, 1 + TIE_REL, color="0.85", zorder=0, label="tie band (+-0.5 %)")
        ax.axhline(1.0, color="0.3", lw=0.8)
        for i, preset in enumerate(dict.fromkeys(c["preset"] for c in mine)):
            pts = sorted((c for c in mine if c["preset"] == preset), key=lambda c: c["alpha_true_max_g"])
            x = np.array([c["alpha_true_max_g"] for c in pts])
            y = np.array([c["ratio"]["mean"] for c in pts])
            lo = np.array(
                [
                    c["ratio"]["ci95"][0] if c["ratio"]["ci95"][0] is not None else c["ratio"]["mean"]
                    for c in pts
                ]
            )
            hi = np.array(
                [
                    c["ratio"]["ci95"][1] if c["ratio"]["ci95"][1] is not None else c["ratio"]["mean"]
                    for c in pts
                ]
            )
            color = f"C{i}"
            ax.errorbar(x, y, yerr=[y - lo, hi - y], color=color, lw=1.0, capsize=3, label=preset)
            for c, xv, yv in zip(pts, x, y, strict=True):
                filled = c["where"] != "inconclusive"
                ax.plot(xv, yv, markers[c["where"]], color=color, mfc=color if filled else "white", ms=6)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("motion intensity: max alpha_true = max | |f_true|/g - 1 | (g)")
        ax.set_ylabel("ACF / CF tilt RMSE (95 % CI over seeds)")
        ax.set_title(f"{acf}: below 1 = adaptation pays", fontsize=9)
        ax.grid(True, alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="best", title="v below, ^ above, o at / open: undecided", title_fontsize=6)
    fig.suptitle(title, fontsize=10)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return buf.getvalue()


__all__ = ["WHERE", "findings", "map_cells", "map_figure_png", "map_table"]
