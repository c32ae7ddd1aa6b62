"""A CSV read in two passes for ``testbench process`` (issue 24, item 4: bounded memory).

:func:`testbench.recording.ingest.load_recording` holds the whole input (time, gyro, accelerometer:
56 bytes a sample, more with a reference or a magnetometer) while the estimates stream. For a CSV --
a time column or ``--rate``, gyro and accelerometer columns, optionally a quaternion reference
column set and magnetometer columns -- :func:`open_csv_stream` reads the file twice instead:

- **Pass 1** (here, before any output) parses every used column block by block with the very
  functions of :mod:`testbench.recording.ingest_csv` (so every refusal is raised with today's
  message, in today's order) and holds nothing per sample: the clock as its distinct intervals
  (:class:`~testbench.recording.intervals.IntervalStats`: the median, jitter, gaps and uniform test
  of :func:`~testbench.recording.intervals.timing`, the same numbers as the whole-file path's), the
  unit check's median ``|a|`` as counts on either side of its bounds
  (:class:`~testbench.recording.median_check.RangeCheck`; its value, for the refusal message, by
  radix selection over the file read again), the CRC-32 of the stamps, the gyro's peak per block,
  and for each of the four row checks of :func:`~testbench.recording.ingest.build_recording`
  (finite gyro, finite accelerometer, plausible gyro, plausible accelerometer) the first block that
  fails it. A clock with gaps is read once more for the gaps' positions (the first ten and the
  longest, for the ingest report). The optional columns' whole-column decisions are made here from
  statistics too: ``--rate``'s agreement with a time column
  (:class:`~testbench.recording.csv_rate.RateColumn`: counts on either side of the 1 % bound; the
  clock is then ``round(k * 1e9 / rate)``, synthesised per block), the magnetometer's median
  ``|B|`` and saturated axes, and the first row of a quaternion column set that is not a unit
  quaternion (:mod:`testbench.recording.csv_stream_extras`).
- **Pass 2** (:meth:`CsvStream.chunks`, as the estimates stream) re-reads the file, converts each
  block exactly as the whole-file reader does (the same unit factors, then
  :func:`filters.conventions.body_to_ours`) and yields chunks with their stamps (checked against
  pass 1's CRC: a rewritten stamp is refused); the per-sample interval of a non-uniform clock is
  computed per chunk (the same values as :func:`~testbench.recording.intervals.timing`'s array).
  A quaternion column set becomes each chunk's ``quaternion`` (normalised, slerped onto the samples
  with the previous block's last key in front, in our frames: the whole-file reference bit for
  bit); the stream's :class:`~testbench.recording.ingest.Reference` is ``in_chunks`` and the scorer
  takes it from the chunks. Magnetometer columns become each chunk's ``mag``.

Memory is therefore independent of the file's length: the clock's distinct intervals (16 bytes each:
a logger's clock quantised to us or ms has tens of them; only a clock whose every interval differs,
random stamps, holds one per sample), a block of rows and the chain's fixed buffers
(docs/performance.md, tests/test_process_csv_stream.py).

Every other input falls back to the whole-file path: any ROS bag or testbench MCAP, ``--reference``
other than ``none``, ``--mag`` given, or ``--fix-time`` that actually sorts or drops samples; the
reason is returned (``process`` notes it in the ingest report). A CSV that will be refused anyway
(no rows, one row, no time column and no ``--rate``, a ``--rate`` out of range, a negative time, a
non-UTF-8 file) falls back too, so the whole-file reader raises its own message.

Outputs are bit for bit those of the whole-file path (tests/test_process_csv_stream.py). A file
that changes between the passes (size or modification time, or another row count) is refused.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.conventions import STANDARD_GRAVITY, body_to_ours
from testbench.core.samples import Recording
from testbench.core.validate import ACCEL_LIMIT_M_S2, GYRO_LIMIT_RAD_S
from testbench.recording.csv_fast import lines_of
from testbench.recording.csv_rate import RateColumn, fixed_stamps
from testbench.recording.csv_stream_extras import FieldScan, QuaternionScan, ReferenceBlocks
from testbench.recording.foreign import absent, foreign_recording, recording_metadata
from testbench.recording.ingest import (
    CsvOptions,
    IngestError,
    IngestReport,
    Reference,
    check_finite_rows,
    check_plausible_rows,
    constant_reference_note,
    default_body,
    input_format,
)
from testbench.recording.ingest_csv import (
    CSV_BLOCK_ROWS,
    UNITS,
    CsvBlock,
    check_rate,
    check_units,
    column_unit,
    csv_blocks,
    map_columns,
    open_text,
    parse_column,
    time_ns_block,
)
from testbench.recording.ingest_csv_mag import MAG_ROLES, MAG_UNITS, MagColumns, mag_columns, note_mag
from testbench.recording.intervals import IntervalStats, timing_report
from testbench.recording.median_check import RangeCheck, exact_median
from testbench.recording.stream_input import StreamedInput, stamps_crc

GYRO_ROLES = ("gx", "gy", "gz")
ACCEL_ROLES = ("ax", "ay", "az")
QUAT_ROLES = ("qw", "qx", "qy", "qz")


@dataclass(kw_only=True)
class CsvStream(StreamedInput):
    """A checked CSV, read again chunk by chunk (module docstring; the protocol:
    :class:`~testbench.recording.stream_input.StreamedInput`).

    Its skeleton's ``time_ns`` is the first stamp broadcast (every row!), not the stamps: those are
    read again in pass 2 with the samples and checked against pass 1's (``pass1_crc``), so a stream
    holds nothing per sample. ``reference``: a quaternion column set's; ``mag``: the magnetometer
    columns (each chunk's ``mag``); ``stamp``: the file's size and modification time in pass 1.
    """

    opts: CsvOptions
    mapping: dict[str, int]
    header: list[str]
    units: dict[str, str]
    stamp: tuple[int, int]
    mag: MagColumns | None = None

    def _block(self, block: CsvBlock, row: int, refs: ReferenceBlocks | None) -> dict[str, NDArray[Any]]:
        """Row block ``block`` (its first row ``row``) converted: stamps, gyro, accelerometer, and the
        reference and magnetometer if any, in our frames and units."""
        body = self.report.body_frame
        scale = UNITS["gyro"][self.units["gyro"]], UNITS["accel"][self.units["accel"]]
        if self.opts.rate_hz is None:
            i = self.mapping["time"]
            t = time_ns_block(self.path, block.columns[i], self.units["time"], self.header[i], block.lines)
        else:
            t = fixed_stamps(row, row + len(block.lines), self.opts.rate_hz)
        out = {
            "time_ns": t,
            "gyro": body_to_ours(
                _triad(self.path, block, self.mapping, self.header, GYRO_ROLES, scale[0]), body
            ),
            "accel": body_to_ours(
                _triad(self.path, block, self.mapping, self.header, ACCEL_ROLES, scale[1]), body
            ),
        }
        if refs is not None:
            out["quaternion"] = refs.block(t, _triad(self.path, block, self.mapping, self.header, QUAT_ROLES))
        if self.mag is not None:
            assert self.mag.unit is not None
            raw = _triad(self.path, block, self.mag.mapping, self.header, MAG_ROLES, MAG_UNITS[self.mag.unit])
            out["mag"] = body_to_ours(raw, body)
        return out

    def chunks(self, size: int) -> Iterator[tuple[Recording, float | NDArray[np.float64]]]:
        """Pass 2: the samples as chunks of ``size`` (the last shorter) with their ``dt``."""
        st = os.stat(self.path)
        if (st.st_size, st.st_mtime_ns) != self.stamp:
            raise IngestError(f"{self.path}: the file changed while it was read; run again")
        refs = (
            None
            if self.reference is None
            else ReferenceBlocks(self.report.body_frame, self.report.reference_nav)
        )
        held_parts: dict[str, list[NDArray[Any]]] = {}
        held = done = 0
        crc = 0
        before: int | None = None
        n = len(self.recording)
        for block in _reread(self.path, self.opts.delimiter):
            if done + held + len(block.lines) > n:
                break
            parts = self._block(block, done + held, refs)
            crc = stamps_crc(parts["time_ns"], crc)
            for key, value in parts.items():
                held_parts.setdefault(key, []).append(value)
            held += len(block.lines)
            if done + held == n and crc != self.pass1_crc:
                break  # the stamps are not pass 1's: refused below, before the last chunk
            while held >= size or (held and done + held == n):
                m = min(size, held)
                got = {key: _take_front(value, m) for key, value in held_parts.items()}
                t_ns = got.pop("time_ns")
                rec = foreign_recording(
                    t_ns, got.pop("gyro"), got.pop("accel"), self.recording.metadata, **got
                )
                yield rec, self.dt(t_ns, before)
                before = int(t_ns[-1])
                done, held = done + m, held - m
        if done != n or held or crc != self.pass1_crc:
            raise IngestError(f"{self.path}: the file changed while it was read; run again")


def _reread(p: Path, delimiter: str | None) -> Iterator[CsvBlock]:
    """The file's row blocks, read again from the start (pass 2, and pass 1's second looks)."""
    with lines_of(open_text(p)) as fh:
        _, blocks = csv_blocks(p, fh, delimiter, CSV_BLOCK_ROWS)
        yield from blocks


def _triad(
    p: Path,
    block: CsvBlock,
    mapping: dict[str, int],
    header: list[str],
    roles: tuple[str, ...],
    scale: float | None = None,
) -> NDArray[np.float64]:
    """The block's columns ``roles`` (gyro, accelerometer, magnetometer, quaternion) as an (m, k)
    array, times ``scale`` (to SI units) if given."""
    cols = [parse_column(p, block.columns[mapping[r]], block.lines, header[mapping[r]], r) for r in roles]
    return np.column_stack(cols) if scale is None else np.column_stack(cols) * scale


def _take_front(parts: list[NDArray[Any]], m: int) -> NDArray[Any]:
    """The next ``m`` rows, taken off the front of the held blocks ``parts`` (consumed)."""
    got, need = [], m
    while need:
        head = parts[0]
        if len(head) <= need:
            got.append(parts.pop(0))
            need -= len(head)
        else:
            got.append(head[:need])
            parts[0] = head[need:]
            need = 0
    return got[0] if len(got) == 1 else np.concatenate(got)


def open_csv_stream(
    path: str | Path,
    *,
    time: str = "header",
    reference: str | None = None,
    csv: CsvOptions | None = None,
    body_frame: str | None = None,
    reference_nav: str = "enu",
    fix_time: bool = False,
    mag: str | None = None,
) -> tuple[CsvStream | None, str | None]:
    """Pass 1 of a plain CSV (module docstring); the arguments are :func:`load_recording`'s.

    Returns
    -------
    stream : CsvStream or None
        None: read the input whole (:func:`~testbench.recording.ingest.load_recording`).
    why : str or None
        Why a CSV is not streamed (None for a ROS bag or testbench file, always read whole, and for a
        CSV the whole-file reader will refuse).

    Raises
    ------
    IngestError
        What the whole-file reader raises for the file, with its message, in its order.
    """
    p = Path(path)
    fmt = input_format(p, time, body_frame, reference_nav)
    if fmt != "csv" or time != "header":
        return None, None
    opts = csv or CsvOptions()
    for given, why in (
        (reference not in (None, "none"), f"--reference {reference}"),
        (mag not in (None, "none"), "--mag"),
    ):
        if given:
            return None, why
    opts = dataclasses.replace(opts, mag=opts.mag and mag != "none")
    report = IngestReport(
        path=str(p),
        format=fmt,
        time_source="csv",
        body_frame=body_frame or default_body(fmt),
        reference_nav=reference_nav,
    )
    st = os.stat(p)
    with lines_of(open_text(p)) as fh:
        try:
            return _scan(p, fh, opts, report, fix_time, (st.st_size, st.st_mtime_ns), reference)
        except UnicodeDecodeError:
            return None, None


def _max_rows(p: Path) -> int:
    """An upper bound of the data rows: the file's line breaks plus one (read in binary, fast)."""
    count = 1
    with p.open("rb") as fh:
        while chunk := fh.read(1 << 20):
            count += chunk.count(b"\n")
            if b"\r" in chunk:  # (one scan of a file without \r)
                count += chunk.count(b"\r") - chunk.count(b"\r\n")
    return count


def _scan(
    p: Path,
    fh: object,
    opts: CsvOptions,
    report: IngestReport,
    fix_time: bool,
    stamp: tuple[int, int],
    reference: str | None,
) -> tuple[CsvStream | None, str | None]:
    """Pass 1: :func:`testbench.recording.ingest_csv.read_csv` and
    :func:`~testbench.recording.ingest.build_recording`, step by step, holding counts and the clock's
    distinct intervals (module docstring)."""
    head, blocks = csv_blocks(p, fh, opts.delimiter, CSV_BLOCK_ROWS)  # type: ignore[arg-type]
    header, has_header, delim = head.header, head.has_header, head.delimiter
    report.details["columns"] = header
    report.details["delimiter"] = {None: "whitespace", "\t": "tab"}.get(delim, delim)
    mag = mag_columns(p, header, has_header, opts)
    mapping = map_columns(p, header, has_header, mag.opts)
    report.details["mapping"] = {r: header[i] for r, i in mapping.items()}
    units = {g: column_unit(p, g, opts, header, mapping) for g in ("gyro", "accel", "time")}
    report.details["units"] = units
    rate = opts.rate_hz
    if rate is not None and not 0.1 <= rate <= 100_000.0:
        return None, None  # refused by the whole-file reader
    if "time" not in mapping and rate is None:
        return None, None
    quat = all(r in mapping for r in QUAT_ROLES)
    g_scale, a_scale = UNITS["gyro"][units["gyro"]], UNITS["accel"][units["accel"]]
    t_scale = UNITS["time"][units["time"]]
    cap = _max_rows(p)  # an upper bound of the rows (the file grew if there are more)
    # the unit check's median |a| decided from counts (median_check): no |a| held
    if units["accel"] == "g":
        accel_range = RangeCheck(lambda x: x / STANDARD_GRAVITY, 5.0, 15.0)
    else:
        accel_range = RangeCheck(lambda x: x, 0.5, 2.0)
    clock = IntervalStats()  # the intervals' distinct values: no stamps held (intervals module)
    crc = 0  # of the stamps' int64 bytes, checked again in pass 2
    column = RateColumn(rate) if rate is not None and "time" in mapping else None  # --rate's check
    quats = QuaternionScan() if quat else None
    field = FieldScan(str(mag.unit)) if mag.roles else None
    peaks: list[NDArray[np.float64]] = []
    # the first block failing each row check of build_recording, with its first row
    checks = {
        "gyro finite": lambda g, a: not np.isfinite(g).all(),
        "accel finite": lambda g, a: not np.isfinite(a).all(),
        "gyro plausible": lambda g, a: bool((np.abs(g) > GYRO_LIMIT_RAD_S).any()),
        "accel plausible": lambda g, a: bool((np.abs(a) > ACCEL_LIMIT_M_S2).any()),
    }
    first: dict[str, tuple[int, NDArray[np.float64]]] = {}
    n = 0
    for block in blocks:  # the columns parsed in read_csv's order: its refusals first
        g = _triad(p, block, mapping, header, GYRO_ROLES, g_scale)
        a = _triad(p, block, mapping, header, ACCEL_ROLES, a_scale)
        if quats is not None:
            quats.feed(_triad(p, block, mapping, header, QUAT_ROLES))
        if field is not None:
            field.feed(_triad(p, block, mag.mapping, header, MAG_ROLES))
        i = mapping.get("time", -1)
        m = len(block.lines)
        if rate is None:
            t_block = time_ns_block(p, block.columns[i], units["time"], header[i], block.lines)
        else:
            if column is not None:
                column.feed(block.columns[i], t_scale)
            t_block = fixed_stamps(n, n + m, rate)
        if n + m > cap:  # more rows than newlines: the file grew
            raise IngestError(f"{p}: the file changed while it was read; run again")
        clock.feed(t_block)
        crc = stamps_crc(t_block, crc)
        accel_range.feed(np.linalg.norm(a, axis=1))
        peaks.append(np.abs(g).max(axis=0))
        for key, test in checks.items():
            if key not in first and test(g, a):
                first[key] = (n, g if key.startswith("gyro") else a)
        n += m
    if n < 2:
        return None, None  # refused by the whole-file reader
    report.messages = n

    # NumPy's median |a| when it is in the refused range (the message names it), else NaN: no refusal
    def norms() -> Iterator[NDArray[np.float64]]:  # |a| read again: the refused median's value
        for b in _reread(p, opts.delimiter):
            yield np.linalg.norm(_triad(p, b, mapping, header, ACCEL_ROLES, a_scale), axis=1)

    med = exact_median(norms, n) if accel_range.holds() else float("nan")
    check_units(p, med, np.max(peaks, axis=0), units, header, mapping)
    if rate is None:
        name = header[mapping["time"]]
        report.details["time"] = f"column {name!r} in {units['time']}"
        check_rate(p, clock, name, units["time"])
    else:
        report.details["time"] = f"fixed rate {rate:g} Hz"
        if "time" in mapping:
            i = mapping["time"]
            if column is not None:
                column.check(
                    p,
                    lambda: (b.columns[i] for b in _reread(p, opts.delimiter)),
                    t_scale,
                    units["time"],
                    header[i],
                )
            report.notes.append(f"time column {header[i]!r} ignored: --rate given")
    if field is not None:  # mag_values: the median |B|, then the saturated axes noted
        names = [header[mag.mapping[r]] for r in MAG_ROLES]
        field.check(
            p,
            lambda: (_triad(p, b, mag.mapping, header, MAG_ROLES) for b in _reread(p, opts.delimiter)),
            names,
        )
        note_mag(report, mag, header, field.saturated())
    for key, what in (("gyro finite", "the gyro"), ("accel finite", "the accelerometer")):
        if key in first:
            check_finite_rows(p, what, first[key][1], "row", offset=first[key][0], total=n)
    for key, what, limit, unit in (
        ("gyro plausible", "the gyro", GYRO_LIMIT_RAD_S, "rad/s"),
        ("accel plausible", "the accelerometer", ACCEL_LIMIT_M_S2, "m/s^2"),
    ):
        if key in first:
            lo, arr = first[key]
            check_plausible_rows(p, what, arr, limit, unit, "row", offset=lo, total=n)
    if clock.lowest is not None and clock.lowest < 0:
        return None, None
    if not clock.increasing:  # refused (regularise_time's message) or sorted by --fix-time: whole
        return None, "--fix-time sorted or dropped samples" if fix_time else None
    if rate is None:
        i = mapping["time"]
        again = _reread(p, opts.delimiter)  # lazy: read only for the gaps' positions
        stamps = (time_ns_block(p, b.columns[i], units["time"], header[i], b.lines) for b in again)
    else:
        stamps = (fixed_stamps(0, n, rate) for _ in (0,))  # lazy: a fixed rate has no gaps
    uniform = timing_report(clock, report, stamps)
    ref = None
    report.reference = "none"  # none used (build_recording's _reference), or the columns below
    if quats is not None and reference != "none":
        topic = "csv quaternion " + ",".join(header[mapping[r]] for r in QUAT_ROLES)
        if quats.first_bad is not None:
            raise IngestError(
                f"{p}: reference topic {topic}: message {quats.first_bad} is not a unit quaternion"
            )
        if quats.constant:
            report.notes.append(constant_reference_note(topic, quats.rows))
        report.reference = f"{topic} (quaternion columns)"
        ref = Reference(report.reference, absent(n, 4), np.broadcast_to(True, (n,)), in_chunks=True)
    metadata = recording_metadata(p, report, ref is not None)
    assert clock.first is not None and clock.last is not None
    first_stamp = np.broadcast_to(np.int64(clock.first), (n,))  # not the stamps (CsvStream): none held
    skeleton = foreign_recording(
        first_stamp,
        absent(n, 3),
        absent(n, 3),
        metadata,
        quaternion=None if ref is None else absent(n, 4),
        mag=None if field is None else absent(n, 3),
    )
    mags = None if field is None else mag
    out = CsvStream(
        path=p,
        report=report,
        recording=skeleton,
        uniform_dt=uniform,
        pass1_crc=crc,
        last_stamp=clock.last,
        reference=ref,
        opts=opts,
        mapping=mapping,
        header=header,
        units=units,
        stamp=stamp,
        mag=mags,
    )
    return out, None
