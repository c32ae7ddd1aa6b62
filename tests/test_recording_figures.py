"""The figures of ``testbench process`` (testbench/evaluation/recording_figures.py) on a long log."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

#: The child: a long log as the stream hands it to the figures (MAX_POINTS rows, every row a full-scale
#: jump from the last, as a 4 M-sample bag decimated to one point a second), drawn once to warm up
#: (fonts, the compiled kernels), then again: the second call's peak RSS increase is printed in MB.
_CHILD = textwrap.dedent(
    """
    import resource, sys
    from pathlib import Path
    import numpy as np
    from scipy.spatial.transform import Rotation
    import testbench.evaluation.recording_figures as rf
    from testbench.core.results import EstimateTrack, RunResult
    from testbench.core.samples import Recording
    from testbench.recording.ingest import Reference, absent

    rf.AGG_PATH_CHUNK = int(sys.argv[2])
    n = rf.MAX_POINTS
    rng = np.random.default_rng(3)
    nan = absent(n, 3)
    rec = Recording(
        time_ns=np.arange(n, dtype=np.int64) * 1_000_000_000,
        quaternion=absent(n, 4), body_rate=nan, specific_force=nan, joint_angle=absent(n, 2),
        joint_rate=absent(n, 2), joint_reference=absent(n, 2),
        gyro=rng.uniform(-1, 1, (n, 3)), accel=rng.uniform(-10, 10, (n, 3)), metadata={}, truth="reference",
    )

    def quats():
        return Rotation.random(n, random_state=rng).as_quat(scalar_first=True)

    def track(name):
        z = np.zeros(n)
        return EstimateTrack(name, "cf", "raw", quats(), np.zeros((n, 3)), z, z, np.zeros(n, np.int8))

    run = RunResult(recording=rec, estimates={"cf": track("cf"), "acf": track("acf")})
    ref = Reference("test", quats(), np.ones(n, bool), False)
    mask = np.ones(n, bool)
    out = Path(sys.argv[1])
    rf.write_recording_figures(out / "warm", run, ref, mask, "warm")
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    names = rf.write_recording_figures(out / "long", run, ref, mask, "long")
    assert names == ["imu.png", "attitude.png", "attitude_error.png"], names
    print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024)
    """
)


def _figure_peak_mb(tmp_path, chunk: int) -> float:
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tmp_path), str(chunk)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    return float(done.stdout.split()[-1])


@pytest.mark.slow
def test_a_long_logs_figures_stay_small(tmp_path) -> None:
    # Unchunked, Agg holds a coverage cell for every pixel each zigzag crosses: these three figures
    # raise the peak by about 210 MB (310 MB on a 4 M-message bag, docs/performance.md); in pieces of
    # AGG_PATH_CHUNK vertices, by about 35. The bound sits between the two, far from either.
    from testbench.evaluation.recording_figures import AGG_PATH_CHUNK

    assert AGG_PATH_CHUNK > 0
    chunked = _figure_peak_mb(tmp_path / "chunked", AGG_PATH_CHUNK)
    assert chunked < 100, f"the figures raised the peak RSS by {chunked:.0f} MB"
