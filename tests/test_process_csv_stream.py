"""A plain CSV streamed in two passes through ``testbench process`` (issue 24, item 4): the same output
bytes as the whole-file path, the same refusals, the fall-backs noted, and memory that does not grow
with the file's length (testbench/recording/ingest_csv_stream.py)."""

from __future__ import annotations

import sys
import tracemalloc
from decimal import Decimal
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from ingest_bags import write_csv  # noqa: E402

from testbench.application.process import process_file  # noqa: E402
from testbench.core.errors import ConfigError  # noqa: E402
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


def _both(tmp_path: Path, path: Path, streams: bool = True, **kw):
    """Process ``path`` streamed and whole; the two outputs' files and results. ``streams``: the first
    run must not read the file whole (``load_recording`` not called)."""
    import testbench.application.process as process

    whole = process.load_recording

    def refuse(*a, **k):
        raise AssertionError("read whole")

    process.load_recording = refuse if streams else whole
    try:
        a = process_file(path, tmp_path / "streamed", estimators=["cf", "acf"], **kw)
    finally:
        process.load_recording = whole
    b = process_file(path, tmp_path / "whole", estimators=["cf", "acf"], stream=False, **kw)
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


def _reference(t_ns: np.ndarray, seed: int = 5) -> np.ndarray:
    """The motion's attitude (:func:`_motion`) as scalar-first quaternions of slightly off unit norm
    (a logger's rounding: normalised by the reader), with a little noise."""
    rng = np.random.default_rng(seed)
    t = (t_ns - t_ns[0]) * 1e-9
    angles = np.column_stack([20 * np.sin(0.4 * t), 8 * np.sin(0.9 * t), 12 * np.sin(1.3 * t)])
    q = Rotation.from_euler("ZYX", angles + rng.normal(0, 0.05, angles.shape), degrees=True).as_quat()
    return q[:, [3, 0, 1, 2]] * (1.0 + rng.uniform(-2e-4, 2e-4, len(q)))[:, None]


def _field(n: int, hold: int = 5, clip: float | None = None, seed: int = 2) -> np.ndarray:
    """A magnetometer in uT slower than the IMU (each sample held on ``hold`` rows), mx clipped at
    ``clip`` for a stretch (saturated) when given."""
    rng = np.random.default_rng(seed)
    f = np.column_stack([rng.normal(20, 0.3, n), rng.normal(5, 0.3, n), rng.normal(-40, 0.3, n)])
    f = np.round(f[np.arange(n) // hold * hold], 2)
    if clip is not None:
        f[n // 2 : n // 2 + 200, 0] = clip
    return f


STREAMED_CASES = {
    # name: (file writer, process options)
    "rate_over_a_time_column": (lambda p: _plain_csv(p), {"csv": CsvOptions(rate_hz=200.0)}),
    "rate_no_time_column": (
        lambda p: write_csv(p, ["gx", "gy", "gz", "ax", "ay", "az"], [r[1:] for r in _rows(p, 3000)]),
        {"csv": CsvOptions(rate_hz=200.0)},
    ),
    "rate_over_a_text_column": (
        lambda p: write_csv(
            p,
            ["time", "gx", "gy", "gz", "ax", "ay", "az"],
            [[f"t{k}", *r[1:]] for k, r in enumerate(_rows(p, 3000))],
        ),
        {"csv": CsvOptions(rate_hz=200.0, columns={"time": "time"})},
    ),
    "quaternion": (
        lambda p: _plain_csv(p, extra=(["qw", "qx", "qy", "qz"], _reference(_motion(3000, 200.0, True)[0]))),
        {},
    ),
    "quaternion_flu_ned_uniform": (
        lambda p: _plain_csv(
            p, jitter=False, extra=(["qw", "qx", "qy", "qz"], _reference(_motion(3000, 200.0, False)[0]))
        ),
        {"body_frame": "flu", "reference_nav": "ned"},
    ),
    "quaternion_constant": (  # a placeholder: used, with the note (issue 24 item 3)
        lambda p: _plain_csv(p, extra=(["qw", "qx", "qy", "qz"], np.tile([0.6, 0.0, 0.8, 0.0], (3000, 1)))),
        {},
    ),
    "quaternion_reference_none": (
        lambda p: _plain_csv(p, extra=(["qw", "qx", "qy", "qz"], _reference(_motion(3000, 200.0, True)[0]))),
        {"reference": "none"},
    ),
    "magnetometer": (lambda p: _plain_csv(p, extra=(["mx [uT]", "my [uT]", "mz [uT]"], _field(3000))), {}),
    "magnetometer_saturated_gauss": (
        lambda p: _plain_csv(p, extra=(["mx", "my", "mz"], _field(3000, clip=25.0) / 100.0)),
        {"csv": CsvOptions(units={"mag": "gauss"})},
    ),
    "all_three": (
        lambda p: _plain_csv(
            p,
            extra=(
                ["qw", "qx", "qy", "qz", "mx_ut", "my_ut", "mz_ut"],
                np.column_stack([_reference(_motion(3000, 200.0, True)[0]), _field(3000, hold=4, clip=30.0)]),
            ),
        ),
        {"csv": CsvOptions(rate_hz=200.0), "body_frame": "frd"},
    ),
}


def _rows(path: Path, n: int) -> list[list]:
    """The rows of :func:`_plain_csv` (time first), as values."""
    t_ns, w, f = _motion(n, 200.0, True)
    return [[t_ns[k] / 1e9, *w[k].tolist(), *f[k].tolist()] for k in range(n)]


@pytest.mark.parametrize("case", list(STREAMED_CASES))
def test_rate_reference_and_magnetometer_stream_byte_identical(tmp_path, case, monkeypatch) -> None:
    """``--rate``, a quaternion reference column set and magnetometer columns stream (no whole read)
    with the whole-file path's output bytes, metrics and ingest report, across many block boundaries
    (CSV blocks of 700 rows, chunks of 333, scoring blocks of 512)."""
    monkeypatch.setattr(recording_stream, "SCORE_BLOCK", 512)
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 700)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 700)
    write, kw = STREAMED_CASES[case]
    csv = write(tmp_path / f"{case}.csv")
    has_ref = ("quaternion" in case and case != "quaternion_reference_none") or case == "all_three"
    if has_ref:  # 15 s: the default 20 s warm-up leaves nothing to score, streamed or not
        for stream in (True, False):
            with pytest.raises(ConfigError, match="leaves nothing to score in 15 s"):
                process_file(csv, tmp_path / f"w{stream}", estimators=["cf"], stream=stream, **kw)
    a, b, fa, fb = _both(tmp_path, csv, chunk_samples=333, warmup_s=5.0, **kw)
    assert not any("not streamed" in note for note in a.ingest.notes)
    assert a.ingest.as_dict() == b.ingest.as_dict()
    assert set(fa) == set(fb) and len(fa) >= 4
    for name in fa:
        assert fa[name] == fb[name], name
    assert a.metrics == b.metrics
    assert (a.ingest.reference != "none") == has_ref
    if case.startswith("rate") or case == "all_three":
        assert a.ingest.uniform and a.ingest.details["time"] == "fixed rate 200 Hz"
    constant = [note for note in a.ingest.notes if "same quaternion in all 3000 messages" in note]
    assert len(constant) == (case == "quaternion_constant")
    if "saturated" in case or case == "all_three":
        assert "mx" in a.ingest.details["mag_saturated"]
    if "magnetometer" in case or case == "all_three":
        assert a.ingest.details["units"]["mag"] in ("uT", "gauss")


def test_streamed_reference_is_the_whole_file_reference(tmp_path) -> None:
    """Pass 2's reference, block by block (the previous block's last key in front of each), equals
    the whole-file reader's Reference bit for bit, and the chunks carry it as their quaternion."""
    import testbench.recording.ingest_csv_stream as stream_mod

    t_ns = _motion(2500, 200.0, True)[0]
    csv = _plain_csv(tmp_path / "q.csv", n=2500, extra=(["qw", "qx", "qy", "qz"], _reference(t_ns)))
    rec, ref, report = load_recording(csv, body_frame="frd", reference_nav="ned")
    old = stream_mod.CSV_BLOCK_ROWS
    stream_mod.CSV_BLOCK_ROWS = 1  # blocks of one row: every sample after a block boundary
    try:
        stream, why = open_csv_stream(csv, body_frame="frd", reference_nav="ned")
        assert stream is not None and why is None and stream.reference is not None
        assert stream.reference.in_chunks and stream.report.as_dict() == report.as_dict()
        parts = [p for p, _ in stream.chunks(777)]
    finally:
        stream_mod.CSV_BLOCK_ROWS = old
    assert ref is not None and ref.valid.all()
    np.testing.assert_array_equal(np.concatenate([p.quaternion for p in parts]), ref.quaternion)
    assert all(p.truth == rec.truth for p in parts) and stream.recording.metadata == rec.metadata


def test_streamed_refusals_of_the_new_cases_name_what_the_whole_file_names(tmp_path) -> None:
    """The refusals pass 1 decides from statistics (the --rate column's median interval, the median
    |B|, the first non-unit quaternion) raise the whole-file reader's message, value included."""
    n = 1001  # odd and even counts of positive intervals both appear below
    t_ns = _motion(n, 200.0, True)[0]
    cases = [
        (
            _plain_csv(tmp_path / "r.csv", n=n),
            {"csv": CsvOptions(rate_hz=100.0)},
            "disagrees with the time column",
        ),
        (
            _plain_csv(tmp_path / "r2.csv", n=n - 1),
            {"csv": CsvOptions(rate_hz=230.0)},
            "disagrees with the time column",
        ),
        (
            _plain_csv(
                tmp_path / "m.csv", n=n, extra=(["mx [gauss]", "my [gauss]", "mz [gauss]"], _field(n))
            ),
            {},
            "median [|]B[|] = ",
        ),
    ]
    q = _reference(t_ns)
    q[700] *= 1.01
    cases.append(
        (
            _plain_csv(tmp_path / "q.csv", n=n, extra=(["qw", "qx", "qy", "qz"], q)),
            {},
            "not a unit quaternion",
        )
    )
    for csv, kw, match in cases:
        with pytest.raises(IngestError, match=match) as whole:
            load_recording(csv, **kw)
        with pytest.raises(IngestError) as streamed:
            open_csv_stream(csv, **kw)
        assert str(streamed.value) == str(whole.value)
    assert "message 700 " in str(whole.value)


def test_saturation_and_median_decisions_match_the_whole_column_at_any_split() -> None:
    """The streamed saturation flag (extremes, counts, run-length histogram) and the --rate column
    check equal :func:`saturated_axes` / :func:`check_rate_against_column` on the whole column,
    whatever the block boundaries (independently drawn columns and splits)."""
    from testbench.recording.csv_rate import RateColumn, check_rate_against_column
    from testbench.recording.csv_stream_extras import FieldScan
    from testbench.recording.ingest_csv_mag import saturated_axes

    rng = np.random.default_rng(11)
    for trial in range(60):
        n = int(rng.integers(2, 400))
        hold = int(rng.integers(1, 12))
        raw = np.round(rng.normal(30, 2, (n, 3))[np.arange(n) // hold * hold], int(rng.integers(0, 2)))
        if trial % 3 == 0:  # a clipped plateau on a random axis, at its max or min
            a = int(rng.integers(0, 3))
            lo = int(rng.integers(0, n))
            raw[lo : lo + int(rng.integers(5, 80)), a] = raw[:, a].max() if trial % 2 else raw[:, a].min()
        cuts = np.sort(rng.choice(np.arange(1, n), size=min(n - 1, int(rng.integers(0, 6))), replace=False))
        scan = FieldScan("uT")
        for part in np.split(raw, cuts):
            scan.feed(part)
        assert scan.saturated() == saturated_axes(raw), trial
        # a clock near a rate's 1 % bound: the streamed verdict is the whole-file one
        rate = 100.0
        d = np.round(1e7 * (1 + rng.choice([-1, 1]) * rng.uniform(0.0095, 0.0105)) + rng.normal(0, 3e4, n))
        t = np.concatenate([[0.0], np.cumsum(d)])
        texts = [repr(float(v) / 1e9) for v in t]
        column = RateColumn(rate)
        for lo_, hi_ in zip([0, *cuts], [*cuts, n + 1], strict=True):
            column.feed(texts[lo_:hi_], 1_000_000_000)
        floats = np.asarray([float(Decimal(x) * 1_000_000_000) for x in texts])
        try:
            check_rate_against_column(Path("x"), rate, floats, "s", "time")
            whole_refuses = False
        except IngestError:
            whole_refuses = True
        assert column.refused() == whole_refuses, trial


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


def _ingest_peak(path: Path, streamed: bool, prefetch: bool = False, **kw) -> int:
    """Python-allocated peak (tracemalloc) of reading ``path`` (``load_recording``'s options ``kw``) and
    walking its samples in chunks.

    Without the CSV's read-ahead thread by default (``ingest_csv.PREFETCH``): the next block it holds
    (at most one, ``prefetch.DEPTH``, and the read buffer it may be refilling) is a constant, but
    whether its peak meets the caller's depends on the threads' timing, by about a MiB -- the
    size of the growth these tests look for between two lengths. That the read-ahead adds no more
    than a constant is :func:`test_the_read_ahead_adds_a_constant`."""
    import testbench.recording.ingest_csv as ingest_csv

    saved = ingest_csv.PREFETCH
    ingest_csv.PREFETCH = prefetch
    tracemalloc.start()
    try:
        if streamed:
            stream, why = open_csv_stream(path, **kw)
            assert stream is not None, why
            total = 0.0
            for piece, _dt in stream.chunks(2048):
                total += float(piece.gyro[0, 0])
        else:
            rec, _, _ = load_recording(path, **kw)
            total = sum(float(rec.gyro[k, 0]) for k in range(0, len(rec), 2048))
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        ingest_csv.PREFETCH = saved


def test_the_read_ahead_adds_a_constant(tmp_path, monkeypatch) -> None:
    """With the CSV's next block made on a worker thread, the streamed read's peak is the one without
    it plus at most a block and the read buffer being refilled (< 4 MiB here, whatever the timing),
    at 100 k and at 400 k rows alike: the read-ahead holds a block, not the file."""
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 2048)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 2048)
    for rows in (100_000, 400_000):
        csv = _logger_csv(tmp_path / f"r{rows}.csv", rows, "")
        _ingest_peak(csv, True, prefetch=True)  # numba loads the CSV kernels on their first call
        without = _ingest_peak(csv, True)
        with_it = max(_ingest_peak(csv, True, prefetch=True) for _ in range(3))
        assert with_it - without < 4 << 20, (rows, with_it - without)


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


def _logger_csv(path: Path, n: int, extra: str = "") -> Path:
    """A logger's CSV: stamps in us with +-20 us of jitter and one gap, six decimals; ``extra``
    ``"quaternion"`` adds a slowly turning reference (qw..qz, nine decimals), ``"magnetometer"`` a 100 Hz
    field held on the 1 kHz rows (uT, two decimals)."""
    rng = np.random.default_rng(n)
    d = 1000 + rng.integers(-20, 21, n - 1)
    d[n // 2] = 9000
    t_us = np.concatenate([[0], np.cumsum(d)])
    cols = [t_us / 1e6, rng.normal(0, 0.01, (n, 3)), rng.normal(0, 0.05, (n, 3)) + [0.0, 0.0, 9.81]]
    header, fmt = "time,gx,gy,gz,ax,ay,az", ["%.6f"] * 7
    if extra == "quaternion":
        half = 0.5 * np.radians(10.0) * np.sin(2 * np.pi * 0.05 * t_us / 1e6)
        cols.append(np.column_stack([np.cos(half), np.sin(half), np.zeros(n), np.zeros(n)]))
        header, fmt = header + ",qw,qx,qy,qz", fmt + ["%.9f"] * 4
    elif extra == "magnetometer":
        field = rng.normal([20.0, 5.0, -40.0], 0.3, (n, 3))[np.arange(n) // 10 * 10]
        cols.append(field)
        header, fmt = header + ",mx [uT],my [uT],mz [uT]", fmt + ["%.2f"] * 3
    with path.open("w", encoding="utf-8") as fh:
        fh.write(header + "\n")
        np.savetxt(fh, np.column_stack(cols), delimiter=",", fmt=fmt)
    return path


def test_streamed_memory_is_flat_on_a_quantised_clock(tmp_path, monkeypatch) -> None:
    """A logger's clock (stamps in us, +-20 us of jitter, a gap): between 100 k and 400 k rows the
    streamed read's peak grows by < 2 B per row -- nothing per sample is held, in either pass (below
    about 100 k rows the reader's fixed buffers are not yet full, so the sizes start there)."""
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 2048)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 2048)

    small = _logger_csv(tmp_path / "small.csv", 100_000)
    large = _logger_csv(tmp_path / "large.csv", 400_000)
    _ingest_peak(small, True)  # numba loads the CSV kernels on their first call
    grow = _ingest_peak(large, True) - _ingest_peak(small, True)
    assert grow < 2 * 300_000, grow / 300_000  # 8 B a row if the stamps or |a| were held


@pytest.mark.parametrize(
    ("extra", "kw"),
    [("", {"csv": CsvOptions(rate_hz=1000.0)}), ("quaternion", {}), ("magnetometer", {})],
    ids=["rate", "quaternion", "magnetometer"],
)
def test_streamed_memory_is_flat_with_rate_reference_and_magnetometer(
    tmp_path, monkeypatch, extra, kw
) -> None:
    """``--rate`` over the time column, a quaternion reference column set and magnetometer columns:
    between 100 k and 400 k rows the streamed read's peak grows by < 2 B per row, as the plain CSV's
    (the column checks are counts and a run-length histogram; the reference and the field are made
    block by block in pass 2)."""
    import testbench.recording.ingest_csv as ingest_csv
    import testbench.recording.ingest_csv_stream as stream_mod

    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 2048)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 2048)
    small = _logger_csv(tmp_path / "small.csv", 100_000, extra)
    large = _logger_csv(tmp_path / "large.csv", 400_000, extra)
    _ingest_peak(small, True, **kw)  # numba loads the CSV kernels on their first call
    grow = _ingest_peak(large, True, **kw) - _ingest_peak(small, True, **kw)
    assert grow < 2 * 300_000, grow / 300_000  # 8 B a row if a column or its norms were held


def test_field_median_decision_matches_the_whole_column_near_its_bounds() -> None:
    """The streamed median-|B| verdict (counts on either side of 5 and 500 uT, the median's value
    found only to refuse) equals :func:`check_plausible_field` on the whole column, message included,
    for fields drawn around both bounds, odd and even lengths, any split."""
    from testbench.recording.csv_stream_extras import FieldScan
    from testbench.recording.ingest_csv_mag import check_plausible_field

    rng = np.random.default_rng(23)
    refused = 0
    for trial in range(80):
        n = int(rng.integers(2, 300))
        unit, centre = [("uT", 5.0), ("uT", 500.0), ("gauss", 0.05), ("nT", 5000.0)][trial % 4]
        direction = rng.normal(size=(n, 3))
        direction /= np.linalg.norm(direction, axis=1)[:, None]
        raw = direction * (centre * (1 + rng.normal(0, 0.01, n)))[:, None]
        cuts = np.sort(rng.choice(np.arange(1, n), size=min(n - 1, int(rng.integers(0, 5))), replace=False))
        names = ["mx", "my", "mz"]
        try:
            check_plausible_field(Path("f.csv"), raw, unit, names)
            whole = None
        except IngestError as exc:
            whole = str(exc)
        scan = FieldScan(unit)
        for part in np.split(raw, cuts):
            scan.feed(part)
        try:
            scan.check(Path("f.csv"), lambda raw=raw, cuts=cuts: iter(np.split(raw, cuts)), names)
            streamed = None
        except IngestError as exc:
            streamed = str(exc)
        assert streamed == whole, trial
        refused += whole is not None
    assert 10 < refused < 70  # both verdicts drawn


def test_kept_run_gets_the_streamed_reference_on_its_samples(tmp_path) -> None:
    """``keep_run`` (tests) on a streamed quaternion CSV: :attr:`ProcessOutput.reference` is the
    whole-file path's reference (the stream holds none: it comes from the kept run's chunks)."""
    t_ns = _motion(1500, 200.0, True)[0]
    csv = _plain_csv(tmp_path / "q.csv", n=1500, extra=(["qw", "qx", "qy", "qz"], _reference(t_ns)))
    kw = {"estimators": ["cf"], "warmup_s": 1.0, "keep_run": True, "figures": False}
    a = process_file(csv, tmp_path / "a", **kw)
    b = process_file(csv, tmp_path / "b", stream=False, **kw)
    assert not any("not streamed" in note for note in a.ingest.notes)
    assert a.reference is not None and b.reference is not None and not a.reference.in_chunks
    np.testing.assert_array_equal(a.reference.quaternion, b.reference.quaternion)
    np.testing.assert_array_equal(a.reference.valid, b.reference.valid)
    np.testing.assert_array_equal(a.run.recording.quaternion, b.run.recording.quaternion)
