"""The compiled CSV fast path (testbench.recording.csv_fast) against Python and against the text reader.

The fast path must be exact, not close: a float cell it converts is ``float(text)`` bit for bit
(the definition of the value; this is not two libraries' roundings compared), a time cell is
``Decimal(text) * scale`` exactly, and every form it does not take is handed back so that the text
reader decides. The readers (whole-file ``read_csv`` and the two-pass stream) must give the same bytes
and the same messages with the fast path as with the text reader of before (``csv_fast.ENABLED``).
"""

from __future__ import annotations

import io
import math
import struct
from decimal import ROUND_CEILING, ROUND_FLOOR, Decimal, getcontext
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

import testbench.recording.ingest_csv as ingest_csv
import testbench.recording.ingest_csv_stream as stream_mod
from testbench.recording import csv_fast
from testbench.recording.ingest import CsvOptions, IngestError, IngestReport

TWO53 = 2**53


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def _convert(cells: list[str], width: int = 1, delim: str = ",", eof: bool = True) -> tuple:
    """``parse_rows`` over ``cells`` written as rows of ``width`` cells: (values, exact flags of the
    columns, mantissas, exponents, status)."""
    rows = [delim.join(cells[k : k + width]) for k in range(0, len(cells), width)]
    data = ("\n".join(rows) + "\n").encode()
    n = len(rows)
    vals = np.empty((width, n))
    mant = np.empty((width, n), dtype=np.int64)
    expo = np.empty((width, n), dtype=np.int32)
    inexact = np.zeros(width, dtype=np.bool_)
    buf = np.frombuffer(data, dtype=np.uint8)
    r, p, status = csv_fast.parse_rows(
        buf, 0, len(data), 0, n, width, ord(delim), eof, vals, mant, expo, inexact
    )
    return vals, ~inexact, mant, expo, (r, p, status, len(data))


def _one(text: str) -> tuple[float, bool]:
    vals, exact, _, _, (_, _, status, _) = _convert([text])
    assert status == 0, text
    return float(vals[0, 0]), bool(exact[0])


def _digits(text: str) -> tuple[int, int]:
    """(m, q) of a clean cell: its significant digits as an integer and its power of ten (exact)."""
    d = Decimal(text).as_tuple()
    m = int("".join(map(str, d.digits)) or "0")
    return m, int(d.exponent)


def _cells(rng: np.random.Generator, n: int) -> list[str]:
    """Random clean cells: 1-19 digits, the point anywhere, some with exponents, some negative."""
    out = []
    for _ in range(n):
        nd = int(rng.integers(1, 20))
        digits = "".join(str(int(d)) for d in rng.integers(0, 10, nd))
        cut = int(rng.integers(0, nd))
        text = digits if cut == 0 else f"{digits[:cut]}.{digits[cut:]}"
        if rng.random() < 0.3:
            text += f"e{int(rng.integers(-40, 41))}"
        if rng.random() < 0.5:
            text = "-" + text
        out.append(text)
    return out


ADVERSARIAL = [
    "0",
    "-0",
    "0.0",
    "-0.0",
    "0e999",
    "-0e-999",
    "000123.4500",
    "-00.000001",
    "9007199254740992",
    "9007199254740993",
    "9007199254740991",
    "-9007199254740993",
    "4503599627370496.5",
    "4503599627370497.5",
    "0.1",
    "0.2",
    "0.3",
    "1.7976931348623157e308",
    "2.2250738585072014e-308",
    "5e-324",
    "4.9406564584124654e-324",
    "1e22",
    "1e23",
    "1e-22",
    "1e-23",
    "123456789012345678",
    "1234567890123456789",
    "0.12345678901234567",
    "3.141592653589793",
    "2.718281828459045",
    "0.30000000000000004",
    "1e37",
    "9007199254740992e15",
    "900719925474099e23",
    "1e400",
    "1e-400",
    "123e100000",
    "1E5",
    "1e+5",
    "1.5E-3",
    "8.98846567431158e307",
    "0.000000000000000000000000000001",
    "100000000000000000000000",
    "72057594037927945",
    "7.2057594037927945e16",
    "2.5",
    "3.5",
    "0.5e-1",
    "18014398509481985",
    "0.0000001",
]


@pytest.mark.parametrize("text", ADVERSARIAL)
def test_adversarial_cells_are_float_bit_for_bit_or_handed_back(text: str) -> None:
    value, exact = _one(text)
    m, q = _digits(text)
    if m == 0 or (m <= TWO53 and -22 <= q <= 22):  # Clinger's exact cases: must be taken
        assert exact, text
    if exact:
        assert _bits(value) == _bits(float(text)), (text, value, float(text))
    else:
        assert math.isnan(value)


def test_random_cells_are_float_bit_for_bit() -> None:
    rng = np.random.default_rng(24)
    cells = _cells(rng, 20_000)
    taken = 0
    for text in cells:
        value, exact = _one(text)
        m, q = _digits(text)
        if m == 0 or (m <= TWO53 and -22 <= q <= 22):
            assert exact, text
        if exact:
            taken += 1
            assert _bits(value) == _bits(float(text)), text
    assert taken > len(cells) // 2  # most are in the exact range: the comparison is not vacuous


def test_15_to_17_significant_digits_as_printed() -> None:
    """``%.15g``..``repr`` of random doubles: 15 digits always taken (m < 2**53), and equal."""
    rng = np.random.default_rng(7)
    xs = rng.normal(0.0, 10.0, 5000) * 10.0 ** rng.integers(-12, 12, 5000)
    for fmt in ("%.15g", "%.16g", "%.17g", "%r"):
        for x in xs:
            text = fmt % x if fmt != "%r" else repr(float(x))
            value, exact = _one(text)
            if fmt == "%.15g" and "e" not in text and abs(x) > 1e-7:
                assert exact, text
            if exact:
                assert _bits(value) == _bits(float(text)), text


def _many(texts: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Each of ``texts`` converted as a cell: (values, taken)."""
    vals, ok = np.empty(len(texts)), np.zeros(len(texts), dtype=np.bool_)
    for k, text in enumerate(texts):
        vals[k], ok[k] = _one(text)
    return vals, ok


def test_repr_of_doubles_over_the_whole_range_is_taken_and_exact() -> None:
    """``repr`` (shortest round trip, up to 17 digits) of random doubles from 1e-300 to 1e300: nearly
    all taken (Eisel-Lemire), every one taken equal to ``float``."""
    rng = np.random.default_rng(11)
    xs = rng.standard_normal(20_000) * 10.0 ** rng.integers(-300, 300, 20_000)
    texts = [repr(float(x)) for x in xs]
    vals, ok = _many(texts)
    want = np.array([float(t) for t in texts])
    np.testing.assert_array_equal(vals[ok].view(np.uint64), want[ok].view(np.uint64))
    assert ok.mean() > 0.99


def test_eighteen_digits_around_halfway_points_are_exact_or_handed_back() -> None:
    """The exact midpoint of two neighbouring doubles cut to 18 digits, down and up: the closest
    an 18-digit cell gets to a halfway case. Taken ones equal ``float``; most are taken."""
    getcontext().prec = 60
    rng = np.random.default_rng(12)
    xs = np.abs(rng.standard_normal(5000)) * 10.0 ** rng.integers(-300, 300, 5000)
    texts = []
    for x in xs.tolist():
        mid = (Decimal(x) + Decimal(float(np.nextafter(x, np.inf)))) / 2
        e = mid.adjusted()
        for rounding in (ROUND_FLOOR, ROUND_CEILING):
            texts.append(f"{int(mid.scaleb(17 - e).to_integral_value(rounding=rounding))}e{e - 17}")
    vals, ok = _many(texts)
    want = np.array([float(t) for t in texts])
    np.testing.assert_array_equal(vals[ok].view(np.uint64), want[ok].view(np.uint64))
    assert ok.mean() > 0.95


def test_the_power_table_is_ten_to_the_e_rounded_down() -> None:
    """Independently of its construction: ``x * 2**k <= 10**e < (x + 1) * 2**k`` for a 128-bit ``x``."""
    for e in (-348, -343, -300, -1, 0, 1, 27, 28, 55, 300, 347):
        hi, lo = (int(v) for v in csv_fast.POW10_128[e + 348])
        x = (hi << 64) | lo
        assert 1 << 127 <= x < 1 << 128
        ten = Fraction(10) ** e
        k = ten.numerator.bit_length() - ten.denominator.bit_length() - 128
        while ten / Fraction(2) ** k >= 1 << 128:
            k += 1
        while ten / Fraction(2) ** k < 1 << 127:
            k -= 1
        assert x == math.floor(ten / Fraction(2) ** k), e  # 10**e = (x + f) * 2**k, 0 <= f < 1


def test_halfway_products_round_to_even_as_float() -> None:
    """Cells ``t * 10**q`` whose value is exactly halfway between two doubles: ``O * 2**q`` with
    ``O = 5**q * t`` odd and of 54 bits (``t <= 2**53``: taken). The product rounds to even, as
    ``float`` does, up or down by ``O``'s last bits. (``m / 10**k`` is never a halfway case.)"""
    rng = np.random.default_rng(5)
    seen = set()
    for q in range(1, 23):
        f = 5**q
        for _ in range(40):
            t = int(rng.integers(-(-TWO53 // f), (2 * TWO53) // f))
            t += 1 - t % 2  # odd: O = f * t odd
            odd = f * t
            assert TWO53 <= odd < 2 * TWO53 or odd >= 2 * TWO53
            if not TWO53 <= odd < 2 * TWO53:
                continue
            for text in (f"{t}e{q}", f"{t}{'0' * q}" if q <= 18 - len(str(t)) else f"{t}e{q}"):
                value, exact = _one(text)
                m, _ = _digits(text)
                assert exact or m > TWO53, text  # ("t000": its zeros are digits of m)
                if exact:
                    assert _bits(value) == _bits(float(text)), text
                seen.add((odd >> 1) % 2)  # the even neighbour lies above or below
    assert seen == {0, 1}


def test_columns_with_one_inexact_cell_are_handed_back_and_the_others_kept() -> None:
    cells = ["1.5", "0.1234567890123456789", "2", "3.25", "4", "5"]  # 19 digits: not taken
    vals, exact, _, _, (r, _, status, _) = _convert(cells, width=2)
    assert status == 0 and r == 3
    assert exact.tolist() == [True, False]
    assert vals[0].tolist() == [1.5, 2.0, 4.0]


@pytest.mark.parametrize(
    "line",
    [
        "1,2,3\n\n4,5,6\n",  # a blank line
        "1,2,3\n# comment\n",  # a comment line
        '1,"2",3\n',  # a quote
        "1, 2,3\n",  # a blank after the delimiter
        " 1,2,3\n",  # a leading blank
        "1,2 ,3\n",  # a trailing blank
        "+1,2,3\n",  # a plus sign
        ".5,2,3\n",  # no digit before the point
        "5.,2,3\n",  # no digit after it
        "1e,2,3\n",  # an exponent without digits
        "1e+,2,3\n",
        "nan,2,3\n",
        "inf,2,3\n",
        "1_0,2,3\n",  # a digit separator
        "\u0661,2,3\n",  # a non-ASCII digit
        "1,2,3\r4,5,6\n",  # a lone CR ends a line
        "1,2,3\r\r\n",  # a CR, then CR LF: a blank line between
        "1,2\n",  # too few cells
        "1,2,3,4\n",  # too many
        "1,2,3,\n",  # a trailing delimiter
        "1,,3\n",  # an empty cell
        "1\t2\t3\n",  # another delimiter
        "--1,2,3\n",
        "1-2,2,3\n",
        "0x10,2,3\n",
    ],
)
def test_non_clean_forms_are_handed_back(line: str) -> None:
    data = line.encode()
    vals = np.empty((3, 4))
    mant = np.empty((3, 4), dtype=np.int64)
    expo = np.empty((3, 4), dtype=np.int32)
    inexact = np.zeros(3, dtype=np.bool_)
    buf = np.frombuffer(data, dtype=np.uint8)
    _, _, status = csv_fast.parse_rows(buf, 0, len(data), 0, 4, 3, ord(","), True, vals, mant, expo, inexact)
    assert status == 1


def test_line_ends_and_the_end_of_the_file() -> None:
    for data, rows in ((b"1,2\r\n3,4\r\n", 2), (b"1,2\n3,4", 2), (b"1,2\r\n3,4", 2), (b"1,2\n", 1)):
        vals = np.empty((2, 4))
        args = (
            np.empty((2, 4), dtype=np.int64),
            np.empty((2, 4), dtype=np.int32),
            np.zeros(2, dtype=np.bool_),
        )
        buf = np.frombuffer(data, dtype=np.uint8)
        r, p, status = csv_fast.parse_rows(buf, 0, len(data), 0, 4, 2, ord(","), True, vals, *args)
        assert (r, p, status) == (rows, len(data), 0), data
        assert vals[:, :r].T.ravel().tolist() == [1.0, 2.0, 3.0, 4.0][: 2 * rows]


def _per_cell_ns(text: str, scale: int) -> int:
    """The reader's per-cell rule (time_ns_block's Decimal path), written independently."""
    return int((Decimal(text) * scale).to_integral_value())


@pytest.mark.parametrize("scale", [1, 1_000, 1_000_000, 1_000_000_000])
def test_time_cells_are_exact_ns_or_handed_back(scale: int) -> None:
    rng = np.random.default_rng(scale)
    cells = _cells(rng, 3000) + [
        "0",
        "-0.000",
        "1e-3",
        "9223372036.854775807",
        "9223372036.854775808",
        "-9223372036.854775807",
        "0.0000000001",
        "1700000000.000834227",
        "0e-40",
        "5e3",
        "12345678901234567890",
    ]
    zeros = len(str(scale)) - 1
    _, _, mant, expo, (_, _, status, _) = _convert(cells)
    assert status == 0
    taken = 0
    for k, text in enumerate(cells):
        out = np.empty(1, dtype=np.int64)
        ok = csv_fast.scaled_ns(mant[0, k : k + 1], expo[0, k : k + 1], zeros, out)
        want = _per_cell_ns(text, scale)
        whole = Decimal(text) * scale == want and abs(want) <= 2**63 - 1
        if ok:
            taken += 1
            assert int(out[0]) == want, text
        m, q = _digits(text)
        if whole and (m < 10**18 or m == 0) and (m == 0 or q + zeros >= 0):
            assert ok, text  # an integral in-range product of <= 18 digits is always taken
        if not whole:
            assert not ok, text
    assert taken > 100


# --- the readers, with and without the fast path -----------------------------------------------


def _write(path: Path, text: str, bom: bool = False) -> Path:
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


def _rows(n: int, seed: int, fmt: str = "%.7f", tfmt: str = "%.3f", t0: float = 0.0) -> list[str]:
    rng = np.random.default_rng(seed)
    g = rng.normal(0.0, 0.05, (n, 3))
    a = rng.normal(0.0, 0.05, (n, 3)) + [0.0, 0.0, 9.81]
    t = t0 + np.arange(n) / 1000.0
    return [",".join([tfmt % t[k], *(fmt % v for v in (*g[k], *a[k]))]) for k in range(n)]


HEADER = "time,gx,gy,gz,ax,ay,az"


def _variants(tmp: Path) -> dict[str, Path]:
    n = 1500
    rows = _rows(n, 1)
    plain = "\n".join([HEADER, *rows]) + "\n"
    mixed = list(rows)
    mixed[700] = "# a comment in the middle"
    mixed[900] = " " + mixed[900]  # a blank: that block as text
    spaced = list(rows)
    spaced[1200] = spaced[1200].replace(",", ", ")
    repr_rows = _rows(n, 2, fmt="%.17g")
    long_rows = _rows(n, 2, fmt="%.20f")
    varying = [r if k % 3 else r.replace("0,", "00,", 1) for k, r in enumerate(rows)]
    ms = [f"{k},{r.split(',', 1)[1]}" for k, r in enumerate(rows)]
    exp_time = [f"{k}e-3,{r.split(',', 1)[1]}" for k, r in enumerate(rows)]
    long_time = _rows(n, 3, tfmt="%.9f", t0=1.7e9)
    return {
        "plain": _write(tmp / "plain.csv", plain),
        "crlf": _write(tmp / "crlf.csv", plain.replace("\n", "\r\n")),
        "bom_no_final_newline": _write(tmp / "bom.csv", plain.rstrip("\n"), bom=True),
        "comments_before": _write(tmp / "comm.csv", "# made by hand\n\n# units: SI\n" + plain),
        "no_header": _write(tmp / "nohead.csv", "\n".join(rows) + "\n"),
        "semicolon": _write(tmp / "semi.csv", plain.replace(",", ";")),
        "tab": _write(tmp / "tab.csv", plain.replace(",", "\t")),
        "mixed_blocks": _write(tmp / "mixed.csv", "\n".join([HEADER, *mixed]) + "\n\n\n"),
        "spaced_row": _write(tmp / "spaced.csv", "\n".join([HEADER, *spaced]) + "\n"),
        "repr_floats": _write(tmp / "repr.csv", "\n".join([HEADER, *repr_rows]) + "\n"),
        "long_digits": _write(tmp / "digits.csv", "\n".join([HEADER, *long_rows]) + "\n"),
        "time_varying_decimals": _write(tmp / "vary.csv", "\n".join([HEADER, *varying]) + "\n"),
        "time_ms_integers": _write(tmp / "ms.csv", "\n".join(["time_ms," + HEADER[5:], *ms]) + "\n"),
        "time_exponents": _write(tmp / "exp.csv", "\n".join([HEADER, *exp_time]) + "\n"),
        "time_ns_decimals": _write(tmp / "long.csv", "\n".join([HEADER, *long_time]) + "\n"),
        "quoted": _write(
            tmp / "quoted.csv",
            "\n".join([HEADER, *(",".join(f'"{c}"' for c in r.split(",")) for r in rows)]) + "\n",
        ),
    }


def _read_all(path: Path) -> tuple:
    """What both readers give for ``path``: the whole file's arrays and report, pass 1's report and
    time stamps, pass 2's chunks (or the message of a refusal)."""
    report = IngestReport(
        path=str(path), format="csv", time_source="csv", body_frame="rfu", reference_nav="enu"
    )
    try:
        imu, poses = ingest_csv.read_csv(path, CsvOptions(), report)
    except IngestError as exc:
        whole: tuple = ("refused", str(exc))
    else:
        whole = (
            imu.gyro.tobytes(),
            imu.accel.tobytes(),
            imu.header_ns.tobytes(),
            report.as_dict(),
            len(poses),
        )
    try:
        stream, why = stream_mod.open_csv_stream(path, body_frame="rfu")
    except IngestError as exc:
        return whole, ("refused", str(exc))
    if stream is None:
        return whole, ("whole", why)
    chunks = [
        (c.gyro.tobytes(), c.accel.tobytes(), c.time_ns.tobytes(), np.asarray(dt).tobytes())
        for c, dt in stream.chunks(333)
    ]
    return whole, (stream.report.as_dict(), stream.recording.time_ns.tobytes(), chunks)


@pytest.fixture
def small_blocks(monkeypatch):
    """Blocks of 256 rows and tiny reads, so blocks, reads and text chunks end everywhere."""
    monkeypatch.setattr(ingest_csv, "CSV_BLOCK_ROWS", 256)
    monkeypatch.setattr(stream_mod, "CSV_BLOCK_ROWS", 256)
    monkeypatch.setattr(csv_fast, "READ_BYTES", 997)
    monkeypatch.setattr(csv_fast, "TEXT_BYTES", 301)
    return monkeypatch


def test_readers_give_the_same_bytes_with_and_without_the_fast_path(tmp_path, small_blocks) -> None:
    for name, path in _variants(tmp_path).items():
        fast = _read_all(path)
        small_blocks.setattr(csv_fast, "ENABLED", False)
        text = _read_all(path)
        small_blocks.setattr(csv_fast, "ENABLED", True)
        assert fast == text, name
        assert fast[0][0] != "refused" and len(fast[1]) == 3, (name, fast[0][:2], fast[1][:2])  # both read it


def test_clean_files_take_the_fast_path(tmp_path, small_blocks) -> None:
    """Not vacuous: a clean file's blocks are all converted at once, every column in the exact range
    taken (the time column too; ``%.17g`` floats by Eisel-Lemire); 20-decimal columns go to numpy."""
    paths = _variants(tmp_path)
    for name, fast_columns in (
        ("plain", 7),
        ("crlf", 7),
        ("bom_no_final_newline", 7),
        ("repr_floats", 7),
        ("long_digits", 1),
    ):
        with csv_fast.lines_of(ingest_csv.open_text(paths[name])) as fh:
            _, blocks = ingest_csv.csv_blocks(paths[name], fh, None, 256)
            got = list(blocks)
        assert all(isinstance(b, csv_fast.FastBlock) for b in got), name
        assert sum(len(b.lines) for b in got) == 1500
        assert [b.lines[0][0] for b in got] == list(range(2, 1502, 256))
        for b in got:
            assert sum(c.values() is not None for c in b.columns) == fast_columns, name
            assert b.columns[0].ns(1_000_000_000) is not None
    with csv_fast.lines_of(ingest_csv.open_text(paths["mixed_blocks"])) as fh:
        _, blocks = ingest_csv.csv_blocks(paths["mixed_blocks"], fh, None, 256)
        kinds = [isinstance(b, csv_fast.FastBlock) for b in blocks]
    assert kinds[0] and not all(kinds)  # fast until the comment line, text after it


@pytest.mark.parametrize(
    ("line", "cell"),
    [
        (1000, "abc"),
        (1000, ""),
        (1000, "nan"),
        (1300, "1e999"),
        (600, "0.1.2"),
    ],
)
def test_refusals_name_the_same_line_and_value(tmp_path, small_blocks, line: int, cell: str) -> None:
    rows = _rows(1500, 4)
    cells = rows[line - 2].split(",")
    cells[2] = cell
    rows[line - 2] = ",".join(cells)
    path = _write(tmp_path / "bad.csv", "\n".join([HEADER, *rows]) + "\n")
    fast = _read_all(path)
    small_blocks.setattr(csv_fast, "ENABLED", False)
    text = _read_all(path)
    assert fast == text
    assert fast[0][0] == "refused" and f"line {line}" in fast[0][1]


def test_refusals_of_time_and_shape_are_the_same(tmp_path, small_blocks) -> None:
    rows = _rows(1500, 5)
    cases = {
        "time_beyond_int64": [*rows[:800], "9300000000.0," + rows[800].split(",", 1)[1], *rows[801:]],
        "short_row": [*rows[:900], ",".join(rows[900].split(",")[:5]), *rows[901:]],
        "truncated_last": [*rows[:-1], rows[-1][:12]],
        "time_backwards": [*rows[:1000], rows[10], *rows[1001:]],
    }
    for name, body in cases.items():
        path = _write(tmp_path / f"{name}.csv", "\n".join([HEADER, *body]) + "\n")
        fast = _read_all(path)
        small_blocks.setattr(csv_fast, "ENABLED", False)
        text = _read_all(path)
        small_blocks.setattr(csv_fast, "ENABLED", True)
        assert fast == text, name


@pytest.mark.parametrize(
    "data",
    [
        b"a,b\r\nc\rd\n\re\r\r\nf",
        b"\xef\xbb\xbfh1,h2\n1,2\r\n",
        b"x\r",
        b"\n\n\r\n",
        "caf\u00e9,\u00b0C\n1,2\n".encode(),
        b"no newline at all",
        b"",
        b"\xef\xbb\xbf",
        b"a\xef\xbb\xbfb\n",
    ],
)
@pytest.mark.parametrize("read", [1, 2, 3, 7, 1 << 20])
def test_text_lines_are_those_of_the_text_file(data: bytes, read: int, monkeypatch) -> None:
    monkeypatch.setattr(csv_fast, "READ_BYTES", read)
    monkeypatch.setattr(csv_fast, "TEXT_BYTES", max(1, read // 2))
    want = [
        ln.rstrip("\r\n") for ln in io.TextIOWrapper(io.BytesIO(data), encoding="utf-8-sig", newline=None)
    ]
    got = list(csv_fast.ByteLines(io.TextIOWrapper(io.BytesIO(data), encoding="utf-8-sig", newline=None)))
    assert got == want


@pytest.mark.parametrize("read", [5, 64])
def test_seek_line_and_the_rows_after_text_lines(monkeypatch, read: int) -> None:
    """Lines taken as text, then the rest converted: the same rows (the head, then blocks). When the
    file's start is no longer held (dropped after a read), the fast path is off and text goes on."""
    monkeypatch.setattr(csv_fast, "READ_BYTES", read)
    monkeypatch.setattr(csv_fast, "TEXT_BYTES", 4)
    data = b"\xef\xbb\xbf# c\r\nh,i\r\n1,2\r\n3,4\r\n5,6\r\n"
    src = csv_fast.ByteLines(io.TextIOWrapper(io.BytesIO(data), encoding="utf-8-sig", newline=None))
    assert [next(src) for _ in range(4)] == ["# c", "h,i", "1,2", "3,4"]
    if read == 5:
        assert not src.seek_line(3) and not src.fast
        assert csv_fast.fast_block(src, 10, 2, ",", 5) is None
        assert list(src) == ["5,6"]
        return
    assert src.seek_line(3)
    block = src.block(10, 2, ",", 3)
    assert block is not None and src.eof
    assert list(block.lines) == [(3, "1,2"), (4, "3,4"), (5, "5,6")]
    assert block.rows == [["1", "2"], ["3", "4"], ["5", "6"]]
    assert block.columns[1].values().tolist() == [2.0, 4.0, 6.0]
    assert block.columns[0].ns(1000).tolist() == [1000, 3000, 5000]


def test_non_utf8_is_still_not_a_text_file(tmp_path) -> None:
    rows = _rows(50, 6)
    path = tmp_path / "latin.csv"
    path.write_bytes(
        ("\n".join([HEADER, *rows[:20]]) + "\n").encode() + b"\xff\xfe,1\n" + "\n".join(rows[20:]).encode()
    )
    whole, streamed = _read_all(path)
    assert whole[0] == "refused" and "not a text" in whole[1]
    assert streamed == ("whole", None)  # pass 1 leaves it to the whole-file reader
