"""Real clocks through ``testbench allan`` and ``testbench process`` (issue 24, item 1; docs/real_clocks.md).

- ``allan`` on a jittered static log (+-20 % interval jitter, 50 Hz, 1000 s of white noise, each
  sample the mean of a white noise of density ``N`` over its own interval: standard deviation
  ``N / sqrt(dt[k])``) follows Allan deviation theory, ``sigma(tau) = N / sqrt(tau)`` times the
  resampling's stated factor, and the fitted ``N`` is ``N`` within the fit's 3 sigma (measured
  0.991 .. 1.002 N, sigma 0.45 %; without the resampling's loss in the fit 0.92 .. 0.93 N, which
  fails); the stamps' jitter is reported. On a uniform log the result is today's (the series as
  recorded, bit for bit).
- Past the stated limits (spread, a long gap, too much bridged) ``allan`` refuses: one line, exit 2.
- ``process`` runs every peer on a jittered CSV with gaps (no refusal), reports the gaps (count,
  longest, where); ``--rate`` works for a bag as for a CSV; ``--time log`` on a CSV is refused.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from testbench.application.cli import main
from testbench.evaluation.allan import (
    AS_RECORDED,
    RESAMPLED,
    AllanError,
    allan_from_recording,
    allan_from_series,
    even_series,
)
from testbench.recording.ingest import load_recording

pytestmark = pytest.mark.numeric

RATE = 50.0
N_GYRO, N_ACCEL = 1e-3, 2e-3  # white noise densities (rad/s/sqrt(Hz), m/s^2/sqrt(Hz))
G = 9.80665


def white_log(
    path: Path, *, jitter: float, n: int = 50_000, seed: int = 7, gaps: tuple[int, ...] = ()
) -> Path:
    """A static CSV log: time (s, 9 decimals), gyro (rad/s), accel (m/s^2, gravity on z).

    Interval ``k`` is ``T (1 + U(-jitter, jitter))`` (``gaps``: sample indices after which 3
    samples are missing); each sample the mean of white noise over its own interval."""
    rng = np.random.default_rng(seed)
    t_step = 1.0 / RATE
    dt = t_step * (1.0 + rng.uniform(-jitter, jitter, n))
    for k in gaps:
        dt[k] += 3 * t_step
    t_ns = np.round(np.cumsum(dt) * 1e9).astype(np.int64)
    t_ns -= t_ns[0]
    d = np.diff(t_ns) * 1e-9
    scale = np.concatenate([[1.0 / math.sqrt(t_step)], 1.0 / np.sqrt(d)])[:, None]
    gyro = N_GYRO * scale * rng.standard_normal((n, 3))
    accel = N_ACCEL * scale * rng.standard_normal((n, 3)) + [0.0, 0.0, G]
    lines = ["time,gx,gy,gz,ax,ay,az"]
    lines += [
        f"{t // 10**9}.{t % 10**9:09d}," + ",".join(f"{v:.9e}" for v in (*g, *a))
        for t, g, a in zip(t_ns.tolist(), gyro, accel, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("clocks")
    return {
        "uniform": white_log(d / "uniform.csv", jitter=0.0),
        "jittered": white_log(d / "jittered.csv", jitter=0.2, gaps=(9000, 30000)),
    }


def test_allan_on_a_jittered_log_follows_white_noise_theory(logs: dict[str, Path]) -> None:
    rec, _, _ = load_recording(logs["jittered"], reference="none")
    result = allan_from_recording(rec, against="mean")
    timing = result.timing
    assert timing["method"] == RESAMPLED and timing["gaps"] == 2
    assert 0.11 < timing["jitter_rel_std"] < 0.13  # +-20 % uniform: 0.2 / sqrt(3) = 0.115
    assert any("interval jitter" in note for note in result.notes)
    for sensor, density in (("gyro", N_GYRO), ("accel", N_ACCEL)):
        for axis in "xyz":
            c = result.curves[(sensor, axis)]
            m = np.round(c.tau * result.rate_hz)
            # theory sigma(tau) = N / sqrt(tau) times the interpolation's stated factor
            # sqrt(1 - (1 + s^2)/(2m)), s the interval spread (allan.even_series); within 3 times
            # the ADEV's relative standard error ~ 1 / sqrt(2 (J - 1)) (J = n / m independent
            # averages) at every tau up to T / 30
            s2 = timing["jitter_rel_std"] ** 2
            theory = density / np.sqrt(c.tau) * np.sqrt(1.0 - (1.0 + s2) / (2.0 * m))
            j = result.n_samples / m
            ok = j >= 30
            rel = np.abs(c.adev[ok] / theory[ok] - 1.0)
            assert np.all(rel <= 3.0 / np.sqrt(2.0 * (j[ok] - 1.0))), (sensor, axis, rel.max())
            # the fit models that loss (allan.fit_allan's white_deficit_s): N within its 3 sigma,
            # no bias allowance; B and K (absent) within theirs
            f = c.fit
            assert abs(f.noise_density - density) <= 3 * f.sigma[0], (sensor, axis, f.noise_density)
            assert f.bias_instability <= 3 * f.sigma[1] and f.random_walk <= 3 * f.sigma[2]


def test_allan_on_a_uniform_log_is_todays_result(logs: dict[str, Path]) -> None:
    rec, _, _ = load_recording(logs["uniform"], reference="none")
    result = allan_from_recording(rec, against="mean")
    assert result.timing["method"] == AS_RECORDED and result.timing["gaps"] == 0
    d = np.diff(rec.time_ns)
    today = allan_from_series(
        rec.gyro - rec.gyro.mean(axis=0),
        rec.accel - rec.accel.mean(axis=0),
        1e9 / float(np.median(d)),
        source=result.source,
        against="mean",
    )
    assert result.rate_hz == today.rate_hz and result.n_samples == today.n_samples
    for key, c in today.curves.items():
        assert np.array_equal(result.curves[key].adev, c.adev)
        assert result.curves[key].fit == c.fit
    assert result.notes == today.notes


def test_even_series_is_the_identity_on_uniform_stamps() -> None:
    t = np.arange(100, dtype=np.int64) * 20_000_000
    x = np.random.default_rng(0).standard_normal((100, 3))
    rate, (y,), timing = even_series(t, (x,))
    assert rate == 50.0 and np.array_equal(y, x) and timing["method"] == AS_RECORDED


def test_even_series_resampling_conserves_the_integral() -> None:
    """Jittered stamps: a constant stays that constant, on a grid of the median interval."""
    rng = np.random.default_rng(1)
    t = np.concatenate([[0], np.cumsum(np.round(20e6 * (1 + rng.uniform(-0.2, 0.2, 999))))]).astype(np.int64)
    const = np.full((1000, 1), 0.37)
    rate, (y,), timing = even_series(t, (const,))
    med = float(np.median(np.diff(t)))
    assert timing["method"] == RESAMPLED and rate == 1e9 / med
    assert y.shape == (int((t[-1] - t[0]) // med), 1) == (timing["samples_out"], 1)
    np.testing.assert_allclose(y, 0.37, rtol=1e-12)  # a sum of 999 terms of one sign: well conditioned


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("spread", "spread by"),
        ("long_gap", "longer than the 10 intervals"),
        ("many_gaps", "more than the 1 % bridged"),
    ],
)
def test_allan_refuses_past_the_stated_limits(tmp_path: Path, change: str, message: str, capsys) -> None:
    n = 2000
    rng = np.random.default_rng(3)
    d = np.full(n - 1, 20_000_000)
    if change == "spread":
        # intervals of 0.1, 1 and 1.45 T (no gap among them): 56 % spread about the median T
        d = np.round(20e6 * rng.choice([0.1, 1.0, 1.45], n - 1)).astype(np.int64)
    elif change == "long_gap":
        d[500] = 20 * 20_000_000
    else:
        d[100:1900:50] = 4 * 20_000_000  # 36 gaps of 3 missing samples: 2.1 s of ~41 s
    t = np.concatenate([[0], np.cumsum(d)])
    path = tmp_path / "log.csv"
    rows = [
        f"{k * 1e-9:.9f},{g[0]:.6e},{g[1]:.6e},{g[2]:.6e},0,0,9.8"
        for k, g in zip(t, rng.standard_normal((n, 3)) * 1e-3, strict=True)
    ]
    path.write_text("time,gx,gy,gz,ax,ay,az\n" + "\n".join(rows) + "\n")
    rec, _, _ = load_recording(path, reference="none")
    with pytest.raises(AllanError, match=message):
        allan_from_recording(rec, against="mean")
    capsys.readouterr()
    assert main(["allan", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "out").exists()


def test_allan_cli_reports_the_jitter(logs: dict[str, Path], tmp_path: Path, capsys) -> None:
    assert main(["allan", str(logs["jittered"]), "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "interval jitter" in out and "2 gaps bridged" in out
    summary = json.loads((tmp_path / "a" / "allan.json").read_text())
    assert summary["timing"]["method"] == RESAMPLED


# ------------------------------------------------------------------------------------------------
# process: jittered CSV with gaps, every peer; the gap report; --rate and --time for bags and CSVs
# ------------------------------------------------------------------------------------------------

PEERS_TOML = """
[experiment]
name = "peers-on-a-real-clock"
duration_s = 1.0
[estimators.cf]
filter = "cf"
[estimators.acf]
filter = "acf"
[estimators.mahony]
filter = "mahony"
[estimators.madgwick]
filter = "madgwick"
[estimators.ekf]
filter = "ekf"
[estimators.fusion]
filter = "fusion"
[scoring]
warmup_s = 5.0
"""


def moving_csv(path: Path, *, jitter: float = 0.2, seed: int = 3) -> Path:
    """A jittered 100 Hz handheld-like record with its reference quaternion (test_peer_clocks'
    motion), two gaps of 5 missing samples."""
    import test_peer_clocks as pc

    rng = np.random.default_rng(seed)
    n, step = 3000, 0.01
    dt = step * (1.0 + rng.uniform(-jitter, jitter, n))
    dt[[700, 2100]] += 5 * step
    t_ns = np.round(np.cumsum(dt) * 1e9).astype(np.int64)
    t_ns -= t_ns[0]
    t = t_ns * 1e-9
    rot = pc._attitude(t)
    gyro = np.empty((n, 3))
    gyro[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / np.diff(t)[:, None]
    gyro[0] = gyro[1]
    accel = rot.inv().apply(np.tile([0.0, 0.0, G], (n, 1))) + 0.05 * rng.standard_normal((n, 3))
    q = rot.as_quat()[:, [3, 0, 1, 2]]
    lines = ["time,gx,gy,gz,ax,ay,az,qw,qx,qy,qz"]
    lines += [
        f"{k // 10**9}.{k % 10**9:09d}," + ",".join(f"{v:.12e}" for v in row)
        for k, row in zip(t_ns.tolist(), np.hstack([gyro, accel, q]), strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_process_runs_every_peer_on_a_jittered_csv_and_reports_the_gaps(tmp_path: Path, capsys) -> None:
    csv = moving_csv(tmp_path / "handheld.csv")
    exp = tmp_path / "peers.toml"
    exp.write_text(PEERS_TOML)
    out = tmp_path / "out"
    assert main(["process", str(csv), "--out", str(out), "--experiment", str(exp)]) == 0
    capsys.readouterr()
    metrics = json.loads((out / "metrics.json").read_text())
    text = json.dumps(metrics)
    for peer in ("mahony", "madgwick", "ekf", "fusion"):
        assert f'"{peer}"' in text
    ingest = metrics["input"]
    assert not ingest["uniform"] and ingest["gaps"] == 2
    assert len(ingest["gap_at_s"]) == 2 and ingest["gap_at_s"][0] == pytest.approx(7.0, abs=0.3)
    assert ingest["gap_max_s"] == pytest.approx(0.06, abs=0.003)
    assert any("gaps" in note and "at t =" in note for note in ingest["notes"])


def test_time_log_on_a_csv_is_refused(tmp_path: Path, capsys) -> None:
    csv = white_log(tmp_path / "w.csv", jitter=0.0, n=200)
    capsys.readouterr()
    assert main(["process", str(csv), "--out", str(tmp_path / "o"), "--time", "log"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a CSV has one time column" in err[0]


def test_rate_works_for_a_bag_as_for_a_csv(tmp_path: Path) -> None:
    from ingest_bags import write_ros2_mcap

    n = 400
    rng = np.random.default_rng(5)
    t_ns = np.cumsum(np.round(1e7 * (1 + rng.uniform(-0.1, 0.1, n)))).astype(np.int64) + 10**18
    accel = np.tile([0.0, 0.0, G], (n, 1))
    bag = write_ros2_mcap(tmp_path / "jittered.mcap", t_ns, rng.standard_normal((n, 3)) * 1e-2, accel)
    rec, _, rep = load_recording(bag, reference="none")
    assert not rep.uniform
    fixed, _, rep_fixed = load_recording(bag, reference="none", csv=_rate(100.0))
    assert rep_fixed.uniform and rep_fixed.dt == 0.01
    assert fixed.time_ns[0] == rec.time_ns[0] and np.all(np.diff(fixed.time_ns) == 10_000_000)
    assert np.array_equal(fixed.gyro, rec.gyro)
    from testbench.recording.ingest import IngestError

    with pytest.raises(IngestError, match="disagrees with the header times"):
        load_recording(bag, reference="none", csv=_rate(50.0))


def _rate(hz: float):  # noqa: ANN202
    from testbench.recording.ingest import CsvOptions

    return CsvOptions(rate_hz=hz)


@pytest.mark.parametrize(
    ("times", "kind"), [((0.0, 0.01, 0.01, 0.03), "repeated"), ((0.0, 0.02, 0.01, 0.03), "unsorted")]
)
def test_a_zero_or_negative_interval_is_one_line_exit_2(tmp_path: Path, capsys, times, kind: str) -> None:
    rows = [f"{t:.3f},0.01,0.02,0.03,0,0,9.8" for t in (*times, 0.04, 0.05)]
    path = tmp_path / "bad.csv"
    path.write_text("time,gx,gy,gz,ax,ay,az\n" + "\n".join(rows) + "\n")
    for command in (
        ["process", str(path), "--out", str(tmp_path / "p")],
        ["allan", str(path), "--out", str(tmp_path / "a")],
    ):
        assert main(command) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and kind in err[0] and "--fix-time" in err[0]
    assert not (tmp_path / "p").exists() and not (tmp_path / "a").exists()


def test_allan_fix_time_sorts_as_process_does(tmp_path: Path, logs: dict[str, Path], capsys) -> None:
    lines = logs["uniform"].read_text().splitlines()
    lines[100], lines[101] = lines[101], lines[100]  # two rows out of order
    path = tmp_path / "swapped.csv"
    path.write_text("\n".join(lines) + "\n")
    assert main(["allan", str(path), "--out", str(tmp_path / "a")]) == 2
    assert "unsorted" in capsys.readouterr().err
    assert main(["allan", str(path), "--out", str(tmp_path / "a"), "--fix-time"]) == 0
