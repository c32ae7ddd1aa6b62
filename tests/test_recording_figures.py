"""The figures of ``testbench process`` (testbench/evaluation/recording_figures.py) on a long log."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import matplotlib.pyplot as plt
import numpy as np
import pytest

from testbench.evaluation.recording_figures import PLOT_PIECE, plot_pieces


@pytest.mark.parametrize("n", [1, 2, PLOT_PIECE - 1, PLOT_PIECE, PLOT_PIECE + 1, 3 * PLOT_PIECE + 7])
def test_a_series_is_drawn_whole_in_pieces(n: int) -> None:
    # every point in a piece, consecutive pieces sharing their end point (every segment drawn: a
    # spike on any sample shows), one colour, one legend entry
    t = np.arange(n, dtype=float)
    y = np.where(np.arange(n) % 2 == 0, 0.0, 1.0)  # a full-height zigzag
    fig, ax = plt.subplots()
    try:
        lines = plot_pieces(ax, t, y, lw=0.7, label="gx")
        plot_pieces(ax, t, -y, "k--", label="reference")
        assert all(len(line.get_xdata()) <= PLOT_PIECE for line in lines)
        xs = [np.asarray(line.get_xdata()) for line in lines]
        for a, b in zip(xs, xs[1:], strict=False):
            assert a[-1] == b[0]  # shared point: the segment between pieces is drawn
        joined = np.concatenate([xs[0], *(x[1:] for x in xs[1:])])
        np.testing.assert_array_equal(joined, t)
        assert {line.get_color() for line in lines} == {lines[0].get_color()}
        labels = [h.get_label() for h in ax.get_legend_handles_labels()[0]]
        assert labels == ["gx", "reference"]
    finally:
        plt.close(fig)


#: The child: a long log as the stream hands it to the figures (MAX_POINTS rows, every row a full-scale
#: jump from the last, as a 4 M-sample bag decimated to one point a second). A short run first warms
#: up fonts and the compiled kernels; then the peak RSS is reset (``/proc/self/clear_refs``) and the
#: long run's peak above the RSS before it is printed in MiB ("no-reset" where the kernel refuses).
#: Not ``ru_maxrss``: it survives ``execve``, so a child of a large pytest process starts at its
#: parent's peak and sees no increase at all (the first CI run of this test: "0 MiB").
_CHILD = textwrap.dedent(
    """
    import gc, sys
    from pathlib import Path
    import numpy as np
    from scipy.spatial.transform import Rotation
    import testbench.evaluation.recording_figures as rf
    from testbench.core.results import EstimateTrack, RunResult
    from testbench.core.samples import Recording
    from testbench.recording.foreign import absent

    from testbench.recording.ingest import Reference

    rf.PLOT_PIECE = int(sys.argv[2])
    rng = np.random.default_rng(3)

    def run_of(n):
        nan = absent(n, 3)
        rec = Recording(
            time_ns=np.arange(n, dtype=np.int64) * 1_000_000_000,
            quaternion=absent(n, 4), body_rate=nan, specific_force=nan, joint_angle=absent(n, 2),
            joint_rate=absent(n, 2), joint_reference=absent(n, 2), gyro=rng.uniform(-1, 1, (n, 3)),
            accel=rng.uniform(-10, 10, (n, 3)), metadata={}, truth="reference",
        )

        def quats():
            return Rotation.random(n, random_state=rng).as_quat(scalar_first=True)

        def track():
            z = np.zeros(n)
            return EstimateTrack("cf", "cf", "raw", quats(), np.zeros((n, 3)), z, z, np.zeros(n, np.int8))

        run = RunResult(recording=rec, estimates={"cf": track(), "acf": track()})
        return run, Reference("test", quats(), np.ones(n, bool), False), np.ones(n, bool)

    def status_kib(key):
        with open("/proc/self/status") as fh:
            return next(int(line.split()[1]) for line in fh if line.startswith(key))

    out = Path(sys.argv[1])
    rf.write_recording_figures(out / "warm", *run_of(50), "warm")
    long = run_of(rf.MAX_POINTS)
    gc.collect()
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # VmHWM := VmRSS
    except OSError:
        print("no-reset")
        sys.exit(0)
    before = status_kib("VmRSS:")
    names = rf.write_recording_figures(out / "long", *long, "long")
    assert names == ["imu.png", "attitude.png", "attitude_error.png"], names
    print((status_kib("VmHWM:") - before) / 1024)
    """
)


def _figure_peak_mib(tmp_path, piece: int) -> float:
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tmp_path), str(piece)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    if done.stdout.split()[-1] == "no-reset":
        pytest.skip("this kernel does not reset the peak RSS (/proc/self/clear_refs)")
    return float(done.stdout.split()[-1])


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="the peak RSS read and reset through /proc")
def test_a_long_logs_figures_stay_small(tmp_path) -> None:
    # As one line a series, Agg holds a coverage cell for every pixel each zigzag crosses: these
    # three figures raise the peak by about 200 MiB (the control, so the bound can fail); in pieces
    # of PLOT_PIECE points, by about 40 MiB. The bound sits between the two, far from either.
    whole = _figure_peak_mib(tmp_path / "whole", 10 * PLOT_PIECE)
    pieces = _figure_peak_mib(tmp_path / "pieces", PLOT_PIECE)
    assert whole > 150, f"the control drew in {whole:.0f} MiB: the test no longer measures the pieces"
    assert pieces < 100, f"the figures raised the peak RSS by {pieces:.0f} MiB"
