"""The CSV reader's parsing (:mod:`testbench.recording.ingest_csv` on Python's :mod:`csv`): quoted
fields, the delimiters it sniffs, messages naming line, column and value, and the block API a
streaming reader uses (:func:`~testbench.recording.ingest_csv.csv_blocks`).

The files are written by :class:`csv.writer` (quoting as asked) or by hand; the values read back are
compared with the numbers written (``repr`` floats round-trip exactly, so equality is exact).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pytest

from testbench.recording.ingest import CsvOptions, IngestError, IngestReport
from testbench.recording.ingest_csv import csv_blocks, parse_column, read_csv, sniff_delimiter

HEADER = ["time", "gx", "gy", "gz", "ax", "ay", "az"]
N = 50


def _values() -> np.ndarray:
    """(N, 7): time at 100 Hz, a small gyro signal, gravity on z with noise."""
    rng = np.random.default_rng(7)
    t = np.arange(N) * 0.01
    g = 0.01 * rng.standard_normal((N, 3))
    a = np.array([0.0, 0.0, 9.81]) + 0.05 * rng.standard_normal((N, 3))
    return np.column_stack([t, g, a])


def _write(path: Path, values: np.ndarray, *, delimiter: str = ",", quoting: int = csv.QUOTE_MINIMAL) -> Path:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, delimiter=delimiter, quoting=quoting)
        w.writerow(HEADER)
        w.writerows([[repr(float(v)) for v in row] for row in values])
    return path


def _read(
    path: Path, opts: CsvOptions | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, IngestReport]:
    report = IngestReport(path=str(path), format="csv")
    imu, _ = read_csv(path, opts or CsvOptions(), report)
    return imu.header_ns, imu.gyro, imu.accel, report


def _check(path: Path, values: np.ndarray) -> IngestReport:
    t_ns, gyro, accel, report = _read(path)
    np.testing.assert_array_equal(gyro, values[:, 1:4])
    np.testing.assert_array_equal(accel, values[:, 4:7])
    np.testing.assert_array_equal(t_ns, np.arange(N, dtype=np.int64) * 10_000_000)
    assert report.messages == N
    return report


def test_fully_quoted_csv_reads_as_the_plain_one(tmp_path: Path) -> None:
    values = _values()
    plain = _check(_write(tmp_path / "plain.csv", values), values)
    quoted_path = _write(tmp_path / "quoted.csv", values, quoting=csv.QUOTE_ALL)
    assert quoted_path.read_text().startswith('"time","gx"')
    quoted = _check(quoted_path, values)
    assert quoted.details["mapping"] == plain.details["mapping"]
    assert quoted.details["delimiter"] == ","


@pytest.mark.parametrize(("delimiter", "shown"), [(";", ";"), ("\t", "tab")])
def test_semicolon_and_tab_delimited_are_sniffed(tmp_path: Path, delimiter: str, shown: str) -> None:
    values = _values()
    path = _write(tmp_path / "d.csv", values, delimiter=delimiter, quoting=csv.QUOTE_NONNUMERIC)
    assert _check(path, values).details["delimiter"] == shown


def test_a_quoted_header_name_may_hold_the_delimiter(tmp_path: Path) -> None:
    """``"gx [deg/s, body]"`` is one column (quotes honoured), its unit read from the name."""
    values = _values()
    header = ["time", '"gx [deg/s, body]"', '"gy [deg/s, body]"', '"gz [deg/s, body]"', "ax", "ay", "az"]
    lines = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in values]
    path = tmp_path / "h.csv"
    path.write_text("\n".join(lines) + "\n")
    _, gyro, _, report = _read(path)
    assert report.details["units"]["gyro"] == "deg/s"
    np.testing.assert_allclose(gyro, np.radians(values[:, 1:4]), rtol=1e-15)


def test_spaces_around_fields_comments_and_blank_lines(tmp_path: Path) -> None:
    values = _values()
    lines = ["# logger v1", "", " time , gx, gy, gz, ax, ay, az "]
    for k, row in enumerate(values):
        lines.append(" " + " ,  ".join(repr(float(v)) for v in row) + "  ")
        if k == 3:
            lines += ["# a comment mid-file", "   "]
    path = tmp_path / "s.csv"
    path.write_text("\n".join(lines) + "\n")
    _check(path, values)


def test_a_bad_value_is_named_by_line_column_and_value(tmp_path: Path) -> None:
    values = _values()
    path = _write(tmp_path / "b.csv", values, quoting=csv.QUOTE_ALL)
    lines = path.read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = '"0.1x"'  # line 6 (the header is line 1), column gy
    lines[5] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(IngestError, match=r"b\.csv: line 6 column 'gy' \(gy\): '0\.1x' is not a number$"):
        _read(path)


@pytest.mark.parametrize(
    ("cell", "why"),
    [
        ("1_0", "'1_0' is not a number"),
        ("\u0661", "<1 characters> is not a number"),
        ("", "is empty; drop or fill such rows"),
    ],
)
def test_the_strict_number_syntax_holds_on_the_fast_path(cell: str, why: str) -> None:
    """numpy's conversion accepts ``1_0`` and Arabic-Indic digits (Python's float syntax); the
    reader does not (``testbench.core.validate.is_number_text``)."""
    cells = ["0.5", "1e-3", cell, "2"]
    lines = [(k + 2, "") for k in range(4)]
    with pytest.raises(IngestError, match=rf"f\.csv: line 4 column 'ax' \(ax\):? {why}"):
        parse_column(Path("f.csv"), cells, lines, "ax", "ax")
    np.testing.assert_array_equal(
        parse_column(Path("f.csv"), ["0.5", "-1E-3", "+.5"], lines, "ax", "ax"), [0.5, -1e-3, 0.5]
    )


def test_a_nan_is_named_by_line_and_column() -> None:
    with pytest.raises(IngestError, match=r"line 3 column 'gz' \(gz\) is nan; drop or fill such rows"):
        parse_column(Path("f.csv"), ["0", "nan"], [(2, ""), (3, "")], "gz", "gz")


def test_an_open_quote_and_a_short_row_are_named_by_line(tmp_path: Path) -> None:
    values = _values()
    path = _write(tmp_path / "q.csv", values, quoting=csv.QUOTE_ALL)
    text = path.read_text().splitlines()
    text[9] = text[9].replace('"', '"x', 2)  # line 10: "x0.09"x,... -- text after a closing quote
    path.write_text("\n".join(text) + "\n")
    with pytest.raises(IngestError, match=r"q\.csv: line 10: not a valid CSV record \(.*\)$"):
        _read(path)
    text = _write(tmp_path / "s.csv", values).read_text().splitlines()
    cells = text[4].split(",")
    cells[1] = '0.01"'  # line 5: a stray quote in gx (an unquoted field may hold one)
    text[4] = ",".join(cells)
    (tmp_path / "s.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(IngestError, match=r"line 5 column 'gx' \(gx\): '0\.01\"' is not a number$"):
        _read(tmp_path / "s.csv")
    text = _write(tmp_path / "o.csv", values, quoting=csv.QUOTE_ALL).read_text().splitlines()
    text[7] = text[7][:-1]  # line 8 ends inside its last quoted field
    (tmp_path / "o.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(IngestError, match=r"o\.csv: line 8: a quoted field is not closed on its line"):
        _read(tmp_path / "o.csv")
    text = _write(tmp_path / "t.csv", values).read_text().splitlines()
    (tmp_path / "t.csv").write_text("\n".join(text[:-1] + [text[-1].rsplit(",", 2)[0]]) + "\n")
    with pytest.raises(IngestError, match=rf"line {N + 1} has 5 fields, the header 7 \(truncated file\?\)$"):
        _read(tmp_path / "t.csv")


def test_sniffing_rule() -> None:
    assert (
        sniff_delimiter(["time;gx;gy", "0,001;0,5;1,5"]) == ";"
    )  # decimal commas: the comma is inconsistent
    assert sniff_delimiter(['"t","a, b"', '"1","2"']) == ","
    assert sniff_delimiter(["time gx gy", "0 1 2"]) is None  # whitespace
    assert (
        sniff_delimiter(["t,gx,gy", "0,1"]) == ","
    )  # a short row: the header's delimiter (then refused by line)


def test_blocks_stream_a_file_with_line_numbers(tmp_path: Path) -> None:
    """``csv_blocks`` over an open file: blocks of at most ``block_rows`` rows whose line numbers
    count comments and blank lines, the concatenation equal to the whole file read at once."""
    values = _values()
    path = _write(tmp_path / "x.csv", values, quoting=csv.QUOTE_ALL)
    text = "# comment\n\n" + path.read_text()
    whole_head, whole = csv_blocks(path, text.splitlines())
    (whole_block,) = list(whole)
    with io.StringIO(text) as fh:
        head, blocks = csv_blocks(path, fh, block_rows=16)
        got = list(blocks)
    assert head == whole_head and head.header == HEADER and head.line == 3 and head.delimiter == ","
    assert [len(b.rows) for b in got] == [16, 16, 16, 2]
    assert [n for b in got for n, _ in b.lines] == list(range(4, 4 + N))
    assert [r for b in got for r in b.rows] == whole_block.rows
    gx = np.concatenate([parse_column(path, [r[1] for r in b.rows], b.lines, "gx", "gx") for b in got])
    np.testing.assert_array_equal(gx, values[:, 1])


def test_stated_delimiter_wins(tmp_path: Path) -> None:
    values = _values()
    path = _write(tmp_path / "p.csv", values, delimiter="|")
    _, gyro, _, report = _read(path, CsvOptions(delimiter="|"))
    np.testing.assert_array_equal(gyro, values[:, 1:4])
    assert report.details["delimiter"] == "|"


def test_the_one_pass_split_equals_the_csv_module() -> None:
    """``split_columns``' fast path (a block split in one pass, quotes of whole fields dropped) gives
    what :mod:`csv` gives for the same lines, for every mix of quoted, unquoted and padded cells; a
    block it cannot split so goes through :mod:`csv` itself."""
    from testbench.recording.ingest_csv import _dialect, split_columns

    rng = np.random.default_rng(11)
    for trial in range(200):
        width, n = int(rng.integers(1, 6)), int(rng.integers(1, 8))
        delim = [",", ";", "\t"][trial % 3]
        texts = []
        for _ in range(n):
            cells = []
            for _ in range(width):
                v = repr(float(rng.standard_normal()))
                style = int(rng.integers(0, 4))
                cells.append([v, f'"{v}"', f" {v} ", f' "{v}"'][style] if delim != "\t" or style < 2 else v)
            texts.append(delim.join(cells))
        lines = [(k + 1, t) for k, t in enumerate(texts)]
        expected = [[f.strip() for f in r] for r in csv.reader(texts, **_dialect(delim))]  # type: ignore[arg-type]
        got = split_columns(Path("f.csv"), lines, delim, width)
        assert got == [list(c) for c in zip(*expected, strict=True)], texts
