"""A plain CSV streamed in two passes through ``testbench process`` (issue 24, item 4): the same output
bytes as the whole-file path, the same refusals, the fall-backs noted, and memory that does not grow
with the file's length (testbench/recording/ingest_csv_stream.py)."""

from __future__ import annotations

import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from ingest_bags import write_csv  # noqa: E402

from testbench.application.process import process_file  # noqa: E402
from testbench.evaluation import recording_stream  # noqa: E402
from testbench.evaluation.recording_stream import RecordingScorer  # noqa: E402
from testbench.recording.ingest import CsvOptions, IngestError, load_recording  # noqa: E402
from testbench.recording.ingest_csv_stream import open_csv_stream  # noqa: E402

G = 9.80665


def _motion(n: int, rate: float, jitter: bool, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times (ns), gyro (rad/s) and accel (m/s^2) of a gentle motion in our axes, with noise; a
    jittered clock with two gaps when ``jitter``."""
    rng = np.random.default_rng(seed)
    step = 1e9 / rate
    d = np.full(n - 1, step)
    if jitter:
        d += rng.uniform(-0.2, 0.2, n - 1) * step
        d[n // 3] = 7 * step
        d[2 * n // 3] = 4 * step
    t_ns = np.concatenate([[0], np.cumsum(np.round(d))]).astype(np.int64) + 1_700_000_000_000_000_000
    t = (t_ns - t_ns[0]) * 1e-9
    rot = Rotation.from_euler(
        "ZYX",
        np.column_stack([20 * np.sin(0.4 * t), 8 * np.sin(0.9 * t), 12 * np.sin(1.3 * t)]),
        degrees=True,
    )
    w = np.column_stack([0.2 * np.cos(1.3 * t), 0.15 * np.cos(0.9 * t), 0.1 * np.cos(0.4 * t)])
    w += rng.normal(0, 0.01, (n, 3))
    f = rot.inv().apply([0.0, 0.0, G]) + rng.normal(0, 0.05, (n, 3))
    return t_ns, w, f


def _plain_csv(path: Path, n: int = 3000, rate: float = 200.0, jitter: bool = True, **kw) -> Path:
    t_ns, w, f = _motion(n, rate, jitter)
    header = kw.get("header", ["time", "gx", "gy", "gz", "ax", "ay", "az"])
    scale_w, scale_f = kw.get("scale", (1.0, 1.0))
    rows = [
        [f"{t_ns[k] / 1e9:.9f}", *(w[k] * scale_w).tolist(), *(f[k] * scale_f).tolist()] for k in range(n)
    ]
    if kw.get("quoted"):
        header = [f'"{h}"' for h in header]
        rows = [[f'"{v if isinstance(v, str) else repr(v)}"' for v in r] for r in rows]
    if "extra" in kw:  # more columns (values), appended
        name, values = kw["extra"]
        header = [*header, *name]
        rows = [[*r, *values[k].tolist()] for k, r in enumerate(rows)]
    return write_csv(path, header, rows)


def _outputs(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def _both(tmp_path: Path, csv: Path, streams: bool = True, **kw):
    """Process ``csv`` streamed and whole; the two outputs' files and results. ``streams``: the first
    run must not read the file whole (``load_recording`` not called)."""
    import testbench.application.process as process

    whole = process.load_recording

    def refuse(*a, **k):
        raise AssertionError("read whole")

    process.load_recording = refuse if streams else whole
    try:
        a = process_file(csv, tmp_path / "streamed", estimators=["cf", "acf"], **kw)
    finally:
        process.load_recording = whole
    b = process_file(csv, tmp_path / "whole", estimators=["cf", "acf"], stream=False, **kw)
    return a, b, _outputs(tmp_path / "streamed"), _outputs(tmp_path / "whole")


@pytest.mark.parametrize(
    "case",
    ["jittered", "uniform_flu", "units_in_header", "quoted"],
)
def test_streamed_and_whole_file_outputs_are_byte_identical(tmp_path, case, monkeypatch) -> None:
    # small scoring blocks and CSV blocks: many block boundaries in a 3000-row file
    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 512)
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 700)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 700)
    kw: dict = {}
    if case == "jittered":
        csv = _plain_csv(tmp_path / "jit.csv")
    elif case == "uniform_flu":
        csv = _plain_csv(tmp_path / "flu.csv", jitter=False)
        kw["body_frame"] = "flu"
    elif case == "units_in_header":
        header = ["t [s]", "gx [deg/s]", "gy [deg/s]", "gz [deg/s]", "ax [g]", "ay [g]", "az [g]"]
        csv = _plain_csv(tmp_path / "units.csv", header=header, scale=(180 / np.pi, 1 / G))
    else:
        csv = _plain_csv(tmp_path / "quoted.csv", quoted=True)
    a, b, fa, fb = _both(tmp_path, csv, chunk_samples=333, **kw)
    assert a.ingest.format == "csv"
    assert not any("not streamed" in note for note in a.ingest.notes)
    assert set(fa) == set(fb) and len(fa) >= 4  # the MCAP, metrics.json, report.md, figures
    for name in fa:
        assert fa[name] == fb[name], name
    assert a.metrics == b.metrics
    if case == "jittered":
        assert not a.ingest.uniform and a.ingest.gaps == 2


def test_streamed_pass_holds_the_same_samples_as_the_whole_file_reader(tmp_path) -> None:
    csv = _plain_csv(tmp_path / "s.csv", n=2500)
    rec, _, report = load_recording(csv, body_frame="frd")
    stream, why = open_csv_stream(csv, body_frame="frd")
    assert stream is not None and why is None
    assert stream.report.as_dict() == report.as_dict()
    parts = list(stream.chunks(999))
    assert [len(p) for p, _ in parts] == [999, 999, 502]
    np.testing.assert_array_equal(np.concatenate([p.gyro for p, _ in parts]), rec.gyro)
    np.testing.assert_array_equal(np.concatenate([p.accel for p, _ in parts]), rec.accel)
    np.testing.assert_array_equal(np.concatenate([p.time_ns for p, _ in parts]), rec.time_ns)
    np.testing.assert_array_equal(np.concatenate([d for _, d in parts]), report.dt)
    assert stream.recording.metadata == rec.metadata


def test_magnetometer_and_quaternion_columns_fall_back_with_a_note(tmp_path) -> None:
    n = 1200
    rng = np.random.default_rng(1)
    field = np.column_stack([rng.normal(20, 0.3, n), rng.normal(5, 0.3, n), rng.normal(-40, 0.3, n)])
    csv = _plain_csv(tmp_path / "mag.csv", n=n, extra=(["mx_ut", "my_ut", "mz_ut"], field))
    a, b, fa, fb = _both(tmp_path, csv, streams=False)
    assert fa["mag.mcap"] == fb["mag.mcap"]  # the note is the only difference: in the report
    assert "read whole (not streamed in two passes): magnetometer columns" in a.ingest.notes
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    q[:, 1] = rng.normal(0, 1e-3, n)
    q /= np.linalg.norm(q, axis=1)[:, None]
    quat = _plain_csv(tmp_path / "q.csv", n=n, extra=(["qw", "qx", "qy", "qz"], q))
    stream, why = open_csv_stream(quat)
    assert stream is None and why == "a quaternion reference column set"
    stream, why = open_csv_stream(csv, csv=CsvOptions(rate_hz=200.0))
    assert stream is None and why == "--rate"


def test_the_file_changing_between_the_passes_is_refused(tmp_path) -> None:
    csv = _plain_csv(tmp_path / "c.csv", n=1000)
    stream, _ = open_csv_stream(csv)
    assert stream is not None
    with csv.open("a", encoding="utf-8") as fh:
        fh.write("9999999999.0,0,0,0,0,0,9.8\n")
    with pytest.raises(IngestError, match="changed while it was read"):
        list(stream.chunks(256))


def test_stream_holds_no_stamps_and_refuses_changed_stamps(tmp_path) -> None:
    """The stream keeps nothing per sample (its skeleton's stamps are one broadcast value); pass 2
    reads the stamps again and refuses a file whose stamps changed with its size, modification time
    and row count kept (one digit of one stamp rewritten in place)."""
    import os

    csv = _plain_csv(tmp_path / "s.csv", n=3000)
    stream, _ = open_csv_stream(csv)
    assert stream is not None
    assert stream.recording.time_ns.strides == (0,) and len(stream.recording) == 3000
    rec, _, _ = load_recording(csv)
    assert int(stream.recording.time_ns[0]) == int(rec.time_ns[0])
    np.testing.assert_array_equal(np.concatenate([c.time_ns for c, _ in stream.chunks(700)]), rec.time_ns)
    st = os.stat(csv)
    lines = csv.read_text(encoding="utf-8").splitlines(keepends=True)
    row = 2000  # a data row well past the first chunks
    cell, rest = lines[row].split(",", 1)
    digit = "1" if cell[-1] != "1" else "2"
    lines[row] = cell[:-1] + digit + "," + rest
    csv.write_text("".join(lines), encoding="utf-8")
    os.utime(csv, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert os.stat(csv).st_size == st.st_size
    with pytest.raises(IngestError, match="changed while it was read"):
        list(stream.chunks(256))


def test_scorer_takes_the_values_from_the_chunks(tmp_path) -> None:
    """A scorer given only the input's skeleton (NaN gyro/accel) scores as one given the input."""
    csv = _plain_csv(tmp_path / "k.csv", n=2000)
    stream, _ = open_csv_stream(csv)
    assert stream is not None and np.isnan(stream.recording.gyro).all()
    scorer = RecordingScorer(stream.recording, None, 1.0)
    rec, _, _ = load_recording(csv)
    whole = RecordingScorer(rec, None, 1.0)
    from testbench.application.process import estimation_config
    from testbench.evaluation.estimators import EstimatorBank
    from testbench.simulation.seeds import rng_for

    config = estimation_config(None, None, ["cf"], 1.0)
    for target in (scorer, whole):
        bank = EstimatorBank(config.estimation, gravity=config.gravity, rng=rng_for(config.seed, "rwrls"))
        for piece, dt in stream.chunks(300):
            target.write(bank.process(piece, dt))
        target.finish(None)
        bank.close()
    assert scorer.imu_statistics() == whole.imu_statistics()
    assert scorer.estimate_summary() == whole.estimate_summary()
    small_a, _, mask_a = scorer.figure_run()
    small_b, _, mask_b = whole.figure_run()
    np.testing.assert_array_equal(small_a.recording.gyro, small_b.recording.gyro)
    np.testing.assert_array_equal(small_a.recording.time_ns, small_b.recording.time_ns)
    np.testing.assert_array_equal(mask_a, mask_b)


def _ingest_peak(csv: Path, streamed: bool) -> int:
    """Python-allocated peak (tracemalloc) of reading ``csv`` and walking its samples in chunks."""
    tracemalloc.start()
    try:
        if streamed:
            stream, _ = open_csv_stream(csv)
            assert stream is not None
            total = 0.0
            for piece, _dt in stream.chunks(2048):
                total += float(piece.gyro[0, 0])
        else:
            rec, _, _ = load_recording(csv)
            total = sum(float(rec.gyro[k, 0]) for k in range(0, len(rec), 2048))
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streamed_memory_grows_by_the_time_stamps_only(tmp_path, monkeypatch) -> None:
    """Between 20 k and 200 k rows the streamed read's peak grows by < 20 B per row on a clock whose
    every interval differs (ns stamps with +-20 % uniform jitter: the clock's distinct intervals, 16 B
    each, are all there is); the whole file's by > 48.

    Blocks of 2048 rows in both readers: the text of a block (about 1.2 kB a row as Python strings)
    is the same fixed cost at both lengths (at 16,384 rows a 20 k file would hold less of it)."""
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 2048)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 2048)
    small = _plain_csv(tmp_path / "small.csv", n=20_000, rate=1000.0)
    large = _plain_csv(tmp_path / "large.csv", n=200_000, rate=1000.0)
    rows = 180_000
    _ingest_peak(small, True)  # once before: numba loads the CSV kernels (csv_fast) on their first call
    grow_streamed = _ingest_peak(large, True) - _ingest_peak(small, True)
    grow_whole = _ingest_peak(large, False) - _ingest_peak(small, False)
    assert grow_streamed < 20 * rows, grow_streamed / rows
    assert grow_whole > 48 * rows, grow_whole / rows


def test_streamed_memory_is_flat_on_a_quantised_clock(tmp_path, monkeypatch) -> None:
    """A logger's clock (stamps in us, +-20 us of jitter, a gap): between 100 k and 400 k rows the
    streamed read's peak grows by < 2 B per row -- nothing per sample is held, in either pass (below
    about 100 k rows the reader's fixed buffers are not yet full, so the sizes start there)."""
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 2048)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 2048)

    def logger_csv(path: Path, n: int) -> Path:
        rng = np.random.default_rng(n)
        d = 1000 + rng.integers(-20, 21, n - 1)
        d[n // 2] = 9000
        t_us = np.concatenate([[0], np.cumsum(d)])
        body = np.column_stack([t_us / 1e6, rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.05, (n, 3))])
        body[:, 6] += 9.81
        with path.open("w", encoding="utf-8") as fh:
            fh.write("time,gx,gy,gz,ax,ay,az\n")
            np.savetxt(fh, body, delimiter=",", fmt=["%.6f"] + ["%.6f"] * 6)
        return path

    small = logger_csv(tmp_path / "small.csv", 100_000)
    large = logger_csv(tmp_path / "large.csv", 400_000)
    _ingest_peak(small, True)  # numba loads the CSV kernels on their first call
    grow = _ingest_peak(large, True) - _ingest_peak(small, True)
    assert grow < 2 * 300_000, grow / 300_000  # 8 B a row if the stamps or |a| were held
