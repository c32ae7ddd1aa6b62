"""RunResult.concatenate keeps the chunks' cached Euler angles (the MCAP writer computes them once a
chunk): joined only when every chunk has them, and then the bits quat_to_euler gives the whole run."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from filters.conventions import quat_to_euler
from testbench.core.results import EstimateTrack, RunResult
from testbench.core.samples import TRUTH_NONE
from testbench.recording.foreign import foreign_recording


def _parts(sizes: list[int]) -> list[RunResult]:
    rng = np.random.default_rng(4)
    parts, t0 = [], 0
    for n in sizes:
        q = Rotation.random(n, random_state=rng).as_quat()[:, [3, 0, 1, 2]]
        track = EstimateTrack(
            name="cf", filter="cf", gyro_source="raw", quaternion=q, bias=np.zeros((n, 3)),
            kp=np.ones(n), alpha=np.ones(n), motion_class=np.zeros(n, dtype=np.int8),
        )  # fmt: skip
        t_ns = np.arange(t0, t0 + n, dtype=np.int64) * 1000
        rec = foreign_recording(t_ns, np.zeros((n, 3)), np.zeros((n, 3)), {"truth": TRUTH_NONE})
        parts.append(RunResult(recording=rec, estimates={"cf": track}))
        t0 += n
    return parts


def test_cached_angles_are_joined_only_when_every_chunk_has_them() -> None:
    parts = _parts([300, 1, 257])
    q = np.concatenate([p.estimates["cf"].quaternion for p in parts])
    for p in parts[:2]:
        _ = p.estimates["cf"].euler
    partial = RunResult.concatenate(parts).estimates["cf"]
    assert "euler" not in partial.__dict__  # one chunk without: computed when asked, as before
    assert np.array_equal(partial.euler, quat_to_euler(q))
    _ = parts[2].estimates["cf"].euler
    joined = RunResult.concatenate(parts).estimates["cf"]
    assert "euler" in joined.__dict__
    assert joined.euler.tobytes() == quat_to_euler(q).tobytes()
