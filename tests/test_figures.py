"""The fixed layout of the reproduction's figures (testbench/evaluation/figures.py, issue 13).

The figures are laid out once, without a layout engine; only the left margin is measured. These
tests draw every figure and check on the rendered artists that nothing is cut off or overlaps:
every text inside the figure, the legend row between the title and the first panel, the panels
apart, and the y labels left of the tick labels -- also for long tick labels.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.transforms import Bbox

from testbench.core.results import RunResult
from testbench.evaluation.figures import (
    acf_diagnostics_figure,
    attitude_error_figure,
    attitude_figure,
    gyro_figure,
)
from testbench.evaluation.metrics import DEFAULT_ROLES

try:
    from test_report import WARMUP, synthetic_run
except ImportError:  # pragma: no cover - run from the repository root as a package
    from tests.test_report import WARMUP, synthetic_run

ROLES = {**DEFAULT_ROLES, "acf": "rwrls_acf"}


def _long_labels() -> RunResult:
    """The synthetic run with x gyro values of a few 1e-4 rad/s: tick labels such as -0.00035."""
    run = synthetic_run("static")
    small = 3.5e-4 * np.sin(np.arange(len(run.recording)))
    for stream in run.denoised.values():
        stream[:, 0] = small
    run.recording.gyro[:, 0] = -small
    run.recording.body_rate[:, 0] = 0.0
    return run


def _figures(run: RunResult) -> list[Figure]:
    figs = [
        gyro_figure(run, "static", ROLES),
        attitude_figure(run, "static", ROLES),
        attitude_error_figure(run, "static", ROLES, WARMUP),
        acf_diagnostics_figure(run, "static", ROLES, warmup_s=WARMUP),
    ]
    assert all(f is not None for f in figs)
    return [f for f in figs if f is not None]


def _boxes(fig: Figure, renderer) -> list[tuple[str, Bbox]]:
    """Every drawn text's box: the axes' ticks and labels (as drawn), titles, legends, notes."""
    out = [(t.get_text(), t.get_window_extent(renderer)) for t in fig.texts]
    for ax in fig.axes:
        out += [(f"{ax.get_ylabel()} x axis", ax.xaxis.get_tightbbox(renderer))]
        out += [(f"{ax.get_ylabel()} y axis", ax.yaxis.get_tightbbox(renderer))]
        out += [(t.get_text(), t.get_window_extent(renderer)) for t in ax.texts]
        if ax.get_legend() is not None:
            out.append(("legend", ax.get_legend().get_window_extent(renderer)))
    return [(name, box) for name, box in out if box is not None and box.width > 0]


@pytest.mark.parametrize("make", [lambda: synthetic_run("static"), _long_labels], ids=["plain", "long-ticks"])
def test_nothing_cut_off_or_overlapping(make) -> None:
    for fig in _figures(make()):
        try:
            fig.canvas.draw()
            renderer = fig.canvas.get_renderer()
            page = fig.bbox
            title = fig.texts[0].get_window_extent(renderer) if fig.texts else None
            axes = fig.axes[:3]
            for name, box in _boxes(fig, renderer):
                assert box.x0 >= page.x0 - 0.5 and box.x1 <= page.x1 + 0.5, name
                assert box.y0 >= page.y0 - 0.5 and box.y1 <= page.y1 + 0.5, name
            for upper, lower in zip(axes, axes[1:], strict=False):
                assert lower.bbox.y1 < upper.bbox.y0  # a gap between the panels
            for ax in axes:
                ticks = [lab.get_window_extent(renderer) for lab in ax.get_yticklabels() if lab.get_text()]
                ticks = [b for b in ticks if ax.bbox.y0 - 1 <= (b.y0 + b.y1) / 2 <= ax.bbox.y1 + 1]  # drawn
                ylabel = ax.yaxis.label.get_window_extent(renderer)
                assert ticks and ylabel.x1 <= min(b.x0 for b in ticks) + 0.5  # y label beside, not over
                assert ylabel.x0 >= page.x0
            legend = axes[0].get_legend()
            if legend is not None and title is not None:
                box = legend.get_window_extent(renderer)
                if box.y0 >= axes[0].bbox.y1 - 0.5:  # the legend row above the first panel
                    assert box.y1 <= title.y0 + 0.5, "legend over the title"
        finally:
            plt.close(fig)


def test_long_tick_labels_widen_the_left_margin() -> None:
    plain = gyro_figure(synthetic_run("static"), "static", ROLES)
    wide = gyro_figure(_long_labels(), "static", ROLES)
    try:
        assert wide.axes[0].get_position().x0 > plain.axes[0].get_position().x0
    finally:
        plt.close(plain)
        plt.close(wide)


@pytest.mark.parametrize("enabled", [True, False])
def test_write_figures_restores_the_garbage_collector(tmp_path, enabled: bool) -> None:
    import gc

    from testbench.evaluation.figures import write_figures

    seen: list[bool] = []
    run = synthetic_run("static")
    real = run.gyro

    def gyro(stream: str):  # called while the figures are drawn
        seen.append(gc.isenabled())
        return real(stream)

    run.gyro = gyro  # type: ignore[method-assign]
    (gc.enable if enabled else gc.disable)()
    try:
        paths = write_figures(tmp_path, {"static": run})
        assert gc.isenabled() is enabled and len(paths) == 4
        assert seen and not any(seen)  # paused while drawing
    finally:
        gc.enable()


def test_log_axis_decade_labels_are_plain_text() -> None:
    """The diagnostics' log axis labels decades as ``1e-3`` (no mathtext), and nothing between."""
    from testbench.evaluation import figures

    assert [figures._decade_label(v) for v in (1e-9, 1e-3, 1.0, 10.0, 1e3)] == [
        "1e-9",
        "1e-3",
        "1e0",
        "1e1",
        "1e3",
    ]
    assert [figures._decade_label(v) for v in (2e-3, 5.0, 0.0, -1.0, float("nan"))] == [""] * 5
