"""CSV recordings for :func:`testbench.recording.ingest.load_recording`.

A CSV as recorders write it: one header line (optional ``#`` comment lines before it), one row per
sample, separated by ``,``, ``;``, tabs or spaces (sniffed: :func:`sniff_delimiter`), parsed with
Python's :mod:`csv` (RFC 4180 quoting: a fully quoted file reads as the plain one) in blocks of rows
(:func:`csv_blocks`, :func:`parse_column`; ``docs/csv.md``), converted block by block. Columns are
found by header name -- ``time``/``timestamp``/``t``/``%time``, ``gx``/``gyro_x``/``wx``/
``angular_velocity.x``/``field.angular_velocity.x`` (``rostopic echo -p``), ``ax``/``acc_x``/
``accel_x``/``linear_acceleration.x``, optional ``qw``..``qz``/``orientation.w``.. as a reference --
or by name or 0-based index (:class:`~testbench.recording.ingest.CsvOptions`); without a header
by position: ``time, gx, gy, gz, ax, ay, az`` (7 columns) or ``gx .. az`` (6, with a rate).
Magnetometer columns ``mx``.. (unit required): :mod:`testbench.recording.ingest_csv_mag`.

Units: per group or column (``gyro``/``gx``: ``rad/s`` | ``deg/s``; ``accel``/``ax``: ``m/s^2`` | ``g``;
``time``: ``s`` | ``ms`` | ``us`` | ``ns``), else read from the header (``gx [deg/s]``,
``acc_x_g``, ``time_ns``), else rad/s, m/s^2 and s. A unit that does not fit the data is refused
naming the column: a median ``|a|`` near 1 read as m/s^2 (or near 9.8 read as g), a gyro column
above 35 rad/s (2000 deg/s, beyond any MEMS range) read as rad/s, a time column whose interval
gives a rate outside 0.1 Hz .. 100 kHz. Time stamps are converted to integer ns exactly
(decimal text is not rounded through binary floating point).

Nothing is resolved silently (issue 25): a bracketed header unit this reader does not know
(``gx [furlong]``) is refused, a unit stated on some columns of a group but not on the others, or
different units in one group, is refused, two header columns that both read as one role (``gx``
twice, ``gx`` beside ``gyro_x``) are refused, numbers follow the strict syntax of
:func:`testbench.core.validate.is_number_text` (``1_0`` is not 10), a time beyond the int64 ns
range is refused, and ``--rate`` beside a time column must agree with it within 1 %. The file must
be a regular file of at most :data:`MAX_CSV_BYTES` (:func:`open_text`, as ``read_bounded``).
"""

from __future__ import annotations

import csv
import io
import itertools
import os
import re
import stat
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import numpy as np

from filters.conventions import STANDARD_GRAVITY
from testbench.core.validate import is_number_text
from testbench.recording.csv_fast import ByteLines, block_ns, fast_block, fast_values, lines_of
from testbench.recording.csv_numbers import kept_lines, unquoted_cells
from testbench.recording.csv_rate import check_rate_against_column, fixed_stamps, rate_times
from testbench.recording.ingest import CsvOptions, IngestError, IngestReport, RawImu, RawPose
from testbench.recording.ingest_csv_mag import mag_columns, mag_values
from testbench.recording.intervals import IntervalStats
from testbench.recording.prefetch import prefetched

#: What a CSV header name or cell may look like to be quoted in an error message (a column name or a
#: number); anything else -- e.g. the first line of a file that is not a CSV at all -- is described,
#: never quoted (issue 14: file contents never appear in error messages). Quotes and the delimiters
#: are quotable: a stray ``"`` or a decimal comma (``0,5``) is what a message has to show; ``:`` is
#: not (a ``root:x:0:0`` line stays hidden).
_QUOTABLE = re.compile(r"[A-Za-z0-9_.()\[\]/%^*+ ,;\"-]{1,40}")


def shown(text: str, quote: bool = True) -> str:
    """``text`` (quoted unless ``quote`` is False) when it looks like a column name or a number, else
    only its length."""
    if _QUOTABLE.fullmatch(text):
        return repr(text) if quote else text
    return f"<{len(text)} characters>"


def shown_header(header: list[str]) -> str:
    """The header's names when every one is quotable (:func:`shown`), else only their count."""
    if header and all(_QUOTABLE.fullmatch(h) for h in header):
        return ", ".join(header)
    return f"{len(header)} columns, not shown"


#: Largest CSV recording read (bytes): about 8 million rows (over 2 h at 1 kHz), several GiB once
#: parsed; a longer log is better split or recorded as a ROS 2 bag.
MAX_CSV_BYTES = 512 << 20

ROLES = ("time", "gx", "gy", "gz", "ax", "ay", "az", "qw", "qx", "qy", "qz")
_GYRO, _ACCEL = {"gx": "gyro", "gy": "gyro", "gz": "gyro"}, {"ax": "accel", "ay": "accel", "az": "accel"}
GROUP = _GYRO | _ACCEL | {"time": "time"}
UNITS = {
    "gyro": {"rad/s": 1.0, "deg/s": np.pi / 180.0},
    "accel": {"m/s^2": 1.0, "g": STANDARD_GRAVITY},
    "time": {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1},
}
DEFAULT_UNITS = {"gyro": "rad/s", "accel": "m/s^2", "time": "s"}
_AXIS = {"x": "x", "y": "y", "z": "z", "w": "w"}
_NAMES: dict[str, tuple[str, ...]] = {
    "time": ("time", "timestamp", "t", "stamp", "sec", "seconds", "header_stamp", "time_stamp", "ts"),
    "g": (
        "g",
        "gyro_",
        "gyr_",
        "gyro",
        "gyr",
        "w",
        "omega_",
        "angular_velocity_",
        "gyroscope_",
        "rate_",
        "wx_",
    ),
    "a": ("a", "acc_", "accel_", "acc", "accel", "linear_acceleration_", "accelerometer_", "acceleration_"),
    "q": ("q", "q_", "quat_", "orientation_", "quaternion_"),
}
_UNIT_SUFFIX = re.compile(r"_(rad_s|rads|deg_s|degs|dps|m_s2|m_s_2|ms2|mps2|g|s|ms|us|ns)$")


def _norm(name: str) -> str:
    """Header text -> a key: lower case, units in brackets dropped, ``.``/spaces -> ``_``."""
    s = re.sub(r"[\[(].*?[\])]", "", name.strip().lower())
    s = re.sub(r"[^a-z0-9%]+", "_", s).strip("_")
    s = s.removeprefix("field_").removeprefix("%")
    return _UNIT_SUFFIX.sub("", s)


def _candidates(role: str) -> set[str]:
    if role == "time":
        return set(_NAMES["time"])
    kind, axis = {"g": "g", "a": "a", "q": "q"}[role[0]], role[1]
    return {f"{p}{axis}" for p in _NAMES[kind]}


def _header_unit(group: str, text: str) -> str | None:
    t = text.lower()
    if group == "gyro":
        if "deg" in t or "dps" in t:
            return "deg/s"
        if "rad" in t:
            return "rad/s"
    elif group == "accel":
        if re.search(r"m/s|m_s|ms2|mps2|m/s\^?2", t):
            return "m/s^2"
        if re.search(r"(\[g\]|\(g\)|_g$|\bg$)", t):
            return "g"
    elif group == "time":
        for unit in ("ns", "us", "ms"):
            if re.search(rf"(\[{unit}\]|\({unit}\)|_{unit}$|\b{unit}$)", t):
                return unit
        if re.search(r"(\[s\]|\(s\)|_s$|sec)", t):
            return "s"
    return None


#: Field separators tried when none is given, in this order (:func:`sniff_delimiter`).
DELIMITERS = (",", ";", "\t")
#: Lines (the header and the first rows) the delimiter is sniffed on.
SNIFF_LINES = 5
#: Rows per block of :func:`csv_blocks`: the unit a streaming reader converts at a time.
BLOCK_ROWS = 65_536


def _dialect(delim: str) -> dict[str, object]:
    """The ``csv`` dialect of a delimited file: RFC 4180 quoting (``"a, b"``, ``""`` for a quote),
    spaces after a delimiter skipped, a malformed quote an error (``strict``)."""
    return {
        "delimiter": delim,
        "quotechar": '"',
        "doublequote": True,
        "skipinitialspace": True,
        "strict": True,
    }


def sniff_delimiter(sample: list[str]) -> str | None:
    """The field separator of a CSV from its first lines (``sample``: the header and a few rows).

    The first of :data:`DELIMITERS` that splits every sample line (quotes honoured) into the same
    number of fields, more than one; else the first of them the first line holds (a file cut short:
    the row count check names the line); else None: fields separated by runs of whitespace (no
    quoting). ``time;gx`` with ``0,001;0,5`` rows is ``;`` (the comma gives 1 field, then 2).
    """
    for d in DELIMITERS:
        try:
            counts = {len(r) for r in csv.reader(sample, **_dialect(d))}  # type: ignore[arg-type]
        except csv.Error:
            continue
        if len(counts) == 1 and counts.pop() > 1:
            return d
    return next((d for d in DELIMITERS if sample and d in sample[0]), None)


_kept = kept_lines  # (line number, text) of the data lines: blank lines and ``#`` comments dropped


def split_lines(path: Path, lines: list[tuple[int, str]], delim: str | None) -> list[list[str]]:
    """The fields of each of ``lines`` ((line number, text) pairs, one record per line): parsed with
    :mod:`csv` (:func:`_dialect`) for a delimiter, split on whitespace for None; fields stripped.

    Raises
    ------
    IngestError
        Naming the line: a malformed quote, or a quoted field left open at the end of its line
        (a record of a numeric CSV never spans lines).
    """
    texts = [ln for _, ln in lines]
    if delim is None:
        return [ln.split() for ln in texts]
    reader = csv.reader(texts, **_dialect(delim))  # type: ignore[arg-type]
    try:
        recs = list(reader)
        if reader.line_num == len(texts):  # one record per line: the fast path
            return _stripped(recs, texts, delim)
    except csv.Error:
        pass
    # locate the record that failed or ran over its line end: it starts after `done` lines
    reader = csv.reader(texts, **_dialect(delim))  # type: ignore[arg-type]
    done = 0
    try:
        for _ in reader:
            if reader.line_num > done + 1:
                break
            done = reader.line_num
    except csv.Error as exc:
        if reader.line_num <= done + 1:
            raise IngestError(f"{path}: line {lines[done][0]}: not a valid CSV record ({exc})") from None
    raise IngestError(f"{path}: line {lines[done][0]}: a quoted field is not closed on its line")


def _stripped(recs: list[list[str]], texts: list[str], delim: str) -> list[list[str]]:
    """``recs`` with their fields stripped of blanks (the old reader's rule), if there are any."""
    joined = "\n".join(texts)  # one scan: fields are stripped only when there is a blank to strip
    if " " in joined or (delim != "\t" and "\t" in joined):
        recs = [[f.strip() for f in r] for r in recs]
    return recs


def split_columns(
    path: Path, lines: list[tuple[int, str]], delim: str | None, width: int, last: bool = False
) -> list[list[str]]:
    """The fields of ``lines`` column by column (``width`` columns), each row checked to be as wide
    as the header.

    A delimited block without a quote character is split in one pass over its text (the same fields
    :mod:`csv` gives, without a list per row); a block with quotes goes through :func:`split_lines`.

    Raises
    ------
    IngestError
        ``line N has K fields, the header W`` (``(truncated file?)`` on the last row when ``last``:
        the block ends the file), or what :func:`split_lines` raises.
    """
    texts = [ln for _, ln in lines]
    joined = "\n".join(texts)
    if delim is not None and "\r" not in joined:
        counts = [t.count(delim) for t in texts]
        if counts.count(width - 1) == len(counts):  # no delimiter inside a quoted field
            flat = joined.replace(delim, "\n").split("\n")
            if " " in joined or (delim != "\t" and "\t" in joined):
                flat = [f.strip() for f in flat]
            columns = [flat[i::width] for i in range(width)]
            if '"' not in joined:
                return columns
            unquoted = [unquoted_cells(c) for c in columns]
            if all(c is not None for c in unquoted):
                return unquoted  # type: ignore[return-value]
    rows = split_lines(path, lines, delim)
    if set(map(len, rows)) != {width}:
        k = next(k for k, r in enumerate(rows) if len(r) != width)
        hint = " (truncated file?)" if last and k == len(rows) - 1 else ""
        raise IngestError(f"{path}: line {lines[k][0]} has {len(rows[k])} fields, the header {width}{hint}")
    return [list(c) for c in zip(*rows, strict=True)]


@dataclass
class CsvHead:
    """What the first data line of a CSV says: its column names (or their 0-based indices for a file
    without a header), the delimiter (None: whitespace) and the header's line number (0: none)."""

    header: list[str]
    has_header: bool
    delimiter: str | None
    line: int


@dataclass
class CsvBlock:
    """Consecutive rows of a CSV: ``lines`` (line number, text) of each row and ``columns`` their
    fields column by column (``columns[j][k]``: column ``j`` of row ``k``; every row as wide as the
    header, checked)."""

    lines: list[tuple[int, str]]
    columns: list[list[str]]

    @property
    def rows(self) -> list[list[str]]:
        """The fields row by row."""
        return [list(r) for r in zip(*self.columns, strict=True)]


def csv_blocks(
    path: Path, lines: Iterable[str], delimiter: str | None = None, block_rows: int = BLOCK_ROWS
) -> tuple[CsvHead, Iterator[CsvBlock]]:
    """Read a CSV as a head and a generator of row blocks of at most ``block_rows`` rows.

    ``lines``: the file's lines (a list, or an open text file: read lazily, one block at a time).
    The head is read at once (delimiter sniffed on the first :data:`SNIFF_LINES` data lines unless
    ``delimiter`` is given); the blocks come as the generator is advanced, so a caller converts a
    long file block by block (:func:`parse_column`). A row of another width than the header is
    refused naming its line (``(truncated file?)`` on the file's last row).

    Raises
    ------
    IngestError
        An empty file, a malformed record, a row of the wrong width.
    """
    source = iter(lines) if isinstance(lines, list) else map(str.rstrip, lines, itertools.repeat("\r\n"))
    source = lines if isinstance(lines, ByteLines) else source  # read as bytes: csv_fast
    first: list[tuple[int, str]] = []
    start = 1
    while len(first) < SNIFF_LINES:
        chunk = list(itertools.islice(source, SNIFF_LINES))
        if not chunk:
            break
        first += _kept(chunk, start)
        start += len(chunk)
    if not first:
        raise IngestError(f"{path}: empty file (no header, no rows)")
    delim = delimiter or sniff_delimiter([ln for _, ln in first])
    cells = split_lines(path, first[:1], delim)[0]
    has_header = not all(_is_number(f) for f in cells)
    header = cells if has_header else [str(i) for i in range(len(cells))]
    head = CsvHead(header, has_header, delim, first[0][0] if has_header else 0)
    pending = first[1:] if has_header else first
    if isinstance(source, ByteLines) and source.seek_line(head.line + 1):  # the rows again, as bytes
        pending, start = [], head.line + 1

    def blocks() -> Iterator[CsvBlock]:
        nonlocal start
        width = len(header)
        buffered = pending
        more = True
        while more or buffered:
            if not buffered and (fast := fast_block(source, block_rows, width, delim, start)) is not None:
                start, more = start + len(fast.lines), not source.eof  # type: ignore[union-attr]
                yield fast  # type: ignore[misc]  # a clean block converted at once (csv_fast)
                continue
            while more and len(buffered) < block_rows:
                chunk = list(itertools.islice(source, block_rows))
                more = len(chunk) == block_rows  # a short read: the end of the file
                buffered += _kept(chunk, start)
                start += len(chunk)
            block, buffered = buffered[:block_rows], buffered[block_rows:]
            if not block:
                return
            yield CsvBlock(block, split_columns(path, block, delim, width, not more and not buffered))

    if isinstance(source, ByteLines) and PREFETCH:  # a file read as bytes: the next block made ahead
        return head, source.read_by(prefetched(blocks(), name="csv-blocks"))
    return head, blocks()


def parse_column(
    path: Path, cells: Sequence[str], lines: Sequence[tuple[int, str]], name: str, role: str
) -> np.ndarray:
    """One column of a CSV (or of a block) as float64: every cell a number in the strict syntax
    (:func:`testbench.core.validate.is_number_text`) and finite.

    The fast path converts with numpy and checks what Python's float syntax accepts beyond the
    strict one (``_`` digit separators, non-ASCII digits) on the joined column; a failure is located
    cell by cell.

    Raises
    ------
    IngestError
        ``line N column 'NAME' (role): 'VALUE' is not a number`` (or ``is nan; drop or fill such
        rows``): the line, the column and the value (:func:`shown`).
    """
    if (fast := fast_values(cells)) is not None:  # a clean block's column, converted (csv_fast)
        return fast
    try:
        joined = "\x1f".join(cells)
        if not joined.isascii() or "_" in joined:
            raise ValueError(role)
        vals = np.asarray(cells, dtype=np.float64)
    except ValueError:
        k = next(k for k, c in enumerate(cells) if not _is_number(c))
        where = f"{path}: line {lines[k][0]} column {shown(name)} ({role})"
        if not cells[k]:
            raise IngestError(f"{where} is empty; drop or fill such rows") from None
        raise IngestError(f"{where}: {shown(cells[k])} is not a number") from None
    bad = ~np.isfinite(vals)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise IngestError(
            f"{path}: line {lines[k][0]} column {shown(name)} ({role}) is "
            f"{shown(cells[k], quote=False)}; drop or fill such rows"
        )
    return vals


_is_number = is_number_text  # the strict syntax (:func:`~testbench.core.validate.is_number_text`)


#: Rows parsed and converted at a time: :func:`read_csv` keeps the numbers of the used columns, never
#: the file's text (issue 24, item 4).
CSV_BLOCK_ROWS = 1 << 14
#: Make a file's next row block on a worker thread while the caller works on this one
#: (:mod:`testbench.recording.prefetch`; False: in the caller's thread, as tests compare).
PREFETCH = True


def open_text(path: Path) -> io.TextIOWrapper:
    """The file as UTF-8 text (BOM dropped), after the size and regular-file rules of every reader
    (as :func:`testbench.core.outputs.read_bounded`: a device or a FIFO is refused unread)."""
    from testbench.core.outputs import note_input

    note_input(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        raise IngestError(f"cannot read CSV recording {str(path)!r}: {exc.strerror or exc}") from None
    st = os.fstat(fd)
    regular = stat.S_ISREG(st.st_mode)
    if not regular or st.st_size > MAX_CSV_BYTES:
        os.close(fd)
        why = f"larger than {MAX_CSV_BYTES >> 20} MiB" if regular else "not a regular file"
        raise IngestError(f"cannot read CSV recording {str(path)!r}: {why}")
    return io.TextIOWrapper(os.fdopen(fd, "rb"), encoding="utf-8-sig", newline=None)


def read_csv(path: Path, opts: CsvOptions, report: IngestReport) -> tuple[RawImu, list[RawPose]]:
    """Read the IMU columns (and an optional quaternion reference) of a CSV file.

    Read and converted in blocks of :data:`CSV_BLOCK_ROWS` rows (:func:`csv_blocks`): what stays in
    memory is 8 bytes per used cell, not the text; a problem is named in the first block with one."""
    with lines_of(open_text(path)) as fh:
        try:
            return _read_blocks(path, fh, opts, report)
        except UnicodeDecodeError:
            raise IngestError(f"{path}: not a text (CSV) file") from None


def _read_blocks(
    path: Path, fh: io.TextIOWrapper, opts: CsvOptions, report: IngestReport
) -> tuple[RawImu, list[RawPose]]:
    head, blocks = csv_blocks(path, fh, opts.delimiter, CSV_BLOCK_ROWS)
    header, has_header, delim = head.header, head.has_header, head.delimiter
    report.details["columns"] = header
    report.details["delimiter"] = {None: "whitespace", "\t": "tab"}.get(delim, delim)
    mag = mag_columns(path, header, has_header, opts)  # magnetometer roles: ingest_csv_mag
    mapping = map_columns(path, header, has_header, mag.opts)
    report.details["mapping"] = {r: header[i] for r, i in mapping.items()}
    mapping.update(mag.mapping)
    units = {g: column_unit(path, g, opts, header, mapping) for g in ("gyro", "accel", "time")}
    report.details["units"] = units
    if opts.rate_hz is not None and not 0.1 <= opts.rate_hz <= 100_000.0:
        # inf and nan too: the option is wrong, not the data
        raise IngestError(f"--rate: expected a rate of 0.1 .. 100000 Hz, got {opts.rate_hz!r}")
    quat = all(r in mapping for r in ("qw", "qx", "qy", "qz"))
    roles = ["gx", "gy", "gz", "ax", "ay", "az", *(("qw", "qx", "qy", "qz") if quat else ()), *mag.roles]
    parts: dict[str, list[np.ndarray]] = {r: [] for r in roles}
    times: list[np.ndarray] = []
    column_times: list[np.ndarray] | None = [] if opts.rate_hz is not None and "time" in mapping else None
    n = 0
    for block in blocks:
        n += len(block.lines)
        for r in roles:
            i = mapping[r]
            parts[r].append(parse_column(path, block.columns[i], block.lines, header[i], r))
        if "time" in mapping:
            i = mapping["time"]
            if opts.rate_hz is None:
                times.append(time_ns_block(path, block.columns[i], units["time"], header[i], block.lines))
            elif column_times is not None:
                t = rate_times(block.columns[i], UNITS["time"][units["time"]])
                column_times = None if t is None else [*column_times, t]
    if not n:
        raise IngestError(f"{path}: no IMU samples (a header and no rows)")
    report.messages = n

    def column(role: str) -> np.ndarray:
        return np.concatenate(parts.pop(role))

    gyro = np.column_stack([column(r) for r in ("gx", "gy", "gz")]) * UNITS["gyro"][units["gyro"]]
    accel = np.column_stack([column(r) for r in ("ax", "ay", "az")]) * UNITS["accel"][units["accel"]]
    check_units(
        path,
        float(np.median(np.linalg.norm(accel, axis=1))),
        np.abs(gyro).max(axis=0),
        units,
        header,
        mapping,
    )
    if opts.rate_hz is not None:
        t_ns = fixed_stamps(0, n, opts.rate_hz)
        report.details["time"] = f"fixed rate {opts.rate_hz:g} Hz"
        if "time" in mapping:
            name = header[mapping["time"]]
            if column_times is not None:
                t_all = np.concatenate(column_times)
                check_rate_against_column(path, opts.rate_hz, t_all, units["time"], name)
            report.notes.append(f"time column {header[mapping['time']]!r} ignored: --rate given")
    elif "time" in mapping:
        t_ns = np.concatenate(times)
        report.details["time"] = f"column {header[mapping['time']]!r} in {units['time']}"
        check_rate(path, t_ns, header[mapping["time"]], units["time"])
    else:
        raise IngestError(
            f"{path}: no time column (header: {shown_header(header)}); name it with --columns time=NAME "
            "or give a fixed --rate HZ"
        )
    poses: list[RawPose] = []
    if quat:
        q = np.column_stack([column(r) for r in ("qw", "qx", "qy", "qz")])
        name = "csv quaternion " + ",".join(header[mapping[r]] for r in ("qw", "qx", "qy", "qz"))
        poses.append(
            RawPose(topic=name, msgtype="quaternion columns", quaternion=q, header_ns=t_ns, log_ns=None)
        )
    field = mag_values(path, [column(r) for r in mag.roles], mag, header, report)
    return RawImu(gyro=gyro, accel=accel, header_ns=t_ns, log_ns=None, mag=field), poses


def map_columns(path: Path, header: list[str], has_header: bool, opts: CsvOptions) -> dict[str, int]:
    mapping: dict[str, int] = {}
    for role, value in opts.columns.items():
        if role not in ROLES:
            raise IngestError(f"--columns: unknown role {role!r} (roles: {', '.join(ROLES)})")
        if value.isdigit():
            i = int(value)
            if i >= len(header):
                raise IngestError(
                    f"--columns {role}={value}: the file has {len(header)} columns (0-based index)"
                )
        elif value in header:
            if header.count(value) > 1:
                raise IngestError(f"--columns {role}={value}: {header.count(value)} columns have that name")
            i = header.index(value)
        else:
            raise IngestError(f"--columns {role}={value}: no such column (header: {shown_header(header)})")
        mapping[role] = i
    if has_header:
        keys = [_norm(h) for h in header]
        for role in ROLES:
            if role in mapping:
                continue
            hits = [i for i, k in enumerate(keys) if k in _candidates(role) and i not in mapping.values()]
            if role == "time":  # %time beside field.header.stamp (rostopic echo -p): the first; a repeat: no
                hits = [i for i in hits if keys[i] == keys[hits[0]]] if hits else hits
            if len(hits) > 1:
                names = " and ".join(shown(header[i]) for i in hits[:2])
                raise IngestError(
                    f"{path}: columns {names} both read as {role}; choose one with --columns {role}=NAME"
                )
            if hits:
                mapping[role] = hits[0]
    elif not opts.columns:
        n = len(header)
        order = (
            ("time", "gx", "gy", "gz", "ax", "ay", "az") if n >= 7 else ("gx", "gy", "gz", "ax", "ay", "az")
        )
        if n < 6:
            raise IngestError(f"{path}: {n} columns and no header; name the columns with --columns")
        mapping = {r: i for i, r in enumerate(order)}
    for role in ("gx", "gy", "gz", "ax", "ay", "az"):
        if role not in mapping:
            what = "gyro" if role[0] == "g" else "accelerometer"
            raise IngestError(
                f"{path}: no column for {role} ({what} {role[1]}) in the header ({shown_header(header)}); "
                f"name it with --columns {role}=NAME or index"
            )
    return mapping


def column_unit(path: Path, group: str, opts: CsvOptions, header: list[str], mapping: dict[str, int]) -> str:
    roles = [r for r, g in GROUP.items() if g == group]
    given = {opts.units[r] for r in roles if r in opts.units}
    if group in opts.units:
        given.add(opts.units[group])
    if len(given) > 1:
        raise IngestError(f"--units: the {group} columns need one unit, got {', '.join(sorted(given))}")
    if given:
        unit = given.pop()
        if unit not in UNITS[group]:
            raise IngestError(f"--units {group}={unit}: expected one of {', '.join(UNITS[group])}")
        return unit
    present = [r for r in roles if r in mapping]
    stated = {r: _header_unit(group, header[mapping[r]]) for r in present}
    for r in present:  # a bracketed unit this reader does not know is refused, never read as the default
        text = _bracketed(header[mapping[r]])
        if text is not None and stated[r] is None:
            raise IngestError(
                f"{path}: column {shown(header[mapping[r]])} ({r}): unknown unit {shown(text)} "
                f"(known for {group}: {', '.join(UNITS[group])}); or give --units {group}=UNIT"
            )
    found = set(stated.values()) - {None}
    if len(found) > 1:
        raise IngestError(
            f"{path}: the {group} columns state different units ({', '.join(sorted(map(str, found)))}); "
            f"one unit per group: give --units {group}=UNIT"
        )
    if found and None in stated.values():  # a unit on gx alone says nothing about gy and gz
        named = ", ".join(header[mapping[r]] for r in present if stated[r] is not None)
        bare = ", ".join(header[mapping[r]] for r in present if stated[r] is None)
        raise IngestError(
            f"{path}: a unit on {shown(named, quote=False)} but none on {shown(bare, quote=False)}; "
            f"state it on every {group} column or give --units {group}=UNIT"
        )
    if len(found) == 1:
        return str(found.pop())
    return DEFAULT_UNITS[group]


def _bracketed(name: str) -> str | None:
    """The text in brackets or parentheses of a header name (``gx [deg/s]`` -> ``deg/s``), if any."""
    m = re.search(r"[\[(]\s*([^\])]*?)\s*[\])]", name)
    return m.group(1) if m else None


def check_units(
    path: Path,
    med: float,
    peak: np.ndarray,
    units: dict[str, str],
    header: list[str],
    mapping: dict[str, int],
) -> None:
    """The unit checks: ``med`` the median ``|a|``, ``peak`` the gyro's largest ``|w|`` per axis."""
    cols = ", ".join(header[mapping[r]] for r in ("ax", "ay", "az"))
    if units["accel"] == "m/s^2" and 0.5 < med < 2.0:
        raise IngestError(
            f"{path}: columns {cols}: median |a| = {med:.3g} m/s^2 looks like g; give --units accel=g"
        )
    if units["accel"] == "g" and 5.0 < med / STANDARD_GRAVITY < 15.0:
        raise IngestError(
            f"{path}: columns {cols}: median |a| = {med / STANDARD_GRAVITY:.3g} g looks like m/s^2; "
            "give --units accel=m/s^2"
        )
    if units["gyro"] == "rad/s":
        for k, role in enumerate(("gx", "gy", "gz")):
            if peak[k] > 35.0:
                raise IngestError(
                    f"{path}: column {shown(header[mapping[role]])} ({role}) reaches {peak[k]:.4g} rad/s, "
                    "beyond any MEMS gyro range (2000 deg/s = 34.9 rad/s); deg/s? give --units gyro=deg/s"
                )


def time_ns_block(
    path: Path, texts: list[str], unit: str, name: str, rows: list[tuple[int, str]]
) -> np.ndarray:
    scale = UNITS["time"][unit]
    if (fast := block_ns(texts, scale)) is not None:  # a plain block at once (csv_fast, csv_numbers)
        return fast
    bad = next((k for k, t in enumerate(texts) if not _is_number(t) or not np.isfinite(float(t))), None)
    if bad is not None:
        raise IngestError(
            f"{path}: line {rows[bad][0]} column {shown(name)} (time): {shown(texts[bad])} is not a time"
        )
    if all(t.lstrip("-").isdigit() for t in texts):
        ns = [int(t) * scale for t in texts]
    else:
        ns = [int((Decimal(t) * scale).to_integral_value()) for t in texts]
    limit = 2**63 - 1
    k = next((k for k, v in enumerate(ns) if not -limit <= v <= limit), None)
    if k is not None:  # int64 ns ends in the year 2262: 1e18 s is not a time stamp
        raise IngestError(
            f"{path}: line {rows[k][0]} column {shown(name)} (time): {shown(texts[k])} {unit} is beyond "
            "the int64 nanosecond range (+-292 years); wrong --units time?"
        )
    return np.asarray(ns, dtype=np.int64)


def check_rate(path: Path, t_ns: np.ndarray | IntervalStats, name: str, unit: str) -> None:
    """The time column's unit check: the median positive interval gives 0.1 .. 100,000 samples/s."""
    stats = t_ns if isinstance(t_ns, IntervalStats) else IntervalStats.of(t_ns)
    med = stats.median(positive=True)
    if not med == med:  # no positive interval: nothing to judge
        return
    rate = 1e9 / med
    if not 0.1 <= rate <= 100_000.0:
        raise IngestError(
            f"{path}: column {shown(name)} (time) read in {unit} gives {rate:.4g} samples/s; "
            "give its unit with --units time=s|ms|us|ns, or a fixed --rate HZ"
        )
