"""A compiled fast path for clean blocks of CSV rows, read as bytes (issue 24, item 4).

:mod:`testbench.recording.ingest_csv` reads a CSV as text lines, splits them into cells and converts
the cells with numpy: some 3.5 us a row, per pass of ``testbench process``. This module reads the
file as bytes in large blocks (:class:`ByteLines`) and converts a block of rows that has one strict,
clean form in one compiled pass over its bytes (:func:`parse_rows`, numba); everything else goes the
string path, which alone names the line, column and value of a bad cell. The decisions:

- **The clean form**, the only one the kernel takes: every line exactly ``width`` cells separated
  by the file's delimiter (one of :data:`FAST_DELIMITERS`), each cell ``-?D+(\\.D+)?([eE][+-]?D+)?``
  (``D``: ASCII digits), lines ended by ``\\n`` or ``\\r\\n`` (the end of the file ends the last line);
  no blank or comment line, no quote, no blank around a cell, no ``+``, ``.5`` or ``5.`` (all of
  which the string path reads). A block with any other line is handed back whole (``None``) and
  read as text from its first line; block boundaries (every :data:`~ingest_csv.CSV_BLOCK_ROWS` kept
  rows) are those of the text path, so the first bad cell named is the same one.
- **Exact floats only**, in two tiers. Clinger's fast path: a cell of ``m * 10**q`` (``m`` its
  digits as an integer) with ``m <= 2**53`` and ``|q| <= 22`` is ``m * 10.0**q`` or
  ``m / 10.0**-q``: both operands exact, one correctly rounded IEEE operation, so it is what
  ``float(text)`` (and numpy) gives, bit for bit; ``q > 22`` is taken while ``m * 10**(q - 22)`` is
  still ``<= 2**53``; zero is ``+-0.0`` at any exponent. Any other cell of at most
  :data:`MAX_DIGITS` significant digits (``repr``'s 17, for one) goes to :func:`eisel_lemire`, which
  is correctly rounded where it answers and declines a product too close to a halfway point, a
  subnormal or an infinite result. A column holding a cell neither decides (or of more digits, or a
  huge exponent) is not converted here: its cells are made as text and go through
  :func:`~ingest_csv.parse_column`'s numpy conversion, while the block's other columns stay fast.
- **Time stamps exact**: ``m * 10**(q + z)`` in int64 (``z``: the unit's power of ten, ``10**z`` ns)
  when ``q + z >= 0`` and the product fits (what ``Decimal(text) * scale`` gives, without rounding);
  else the column's text goes to :func:`~ingest_csv.time_ns_block` (its fixed-point, integer and
  ``Decimal`` paths, and its refusals).
- **Text as before**: the lines the string path reads are decoded as TextIOWrapper did
  (``utf-8-sig``: a BOM at the start dropped; ``\\r\\n``, ``\\r`` and ``\\n`` ending lines), in
  chunks of :data:`TEXT_BYTES` cut at a line end; a non-UTF-8 byte raises ``UnicodeDecodeError``
  when its chunk is decoded (as TextIOWrapper's 8 KiB chunks did), so which of a bad cell and a
  non-UTF-8 byte a few KiB apart is named first may differ from the text reader. Bytes the kernel
  converts are ASCII, valid UTF-8. The size cap and the regular-file rule are
  :func:`~ingest_csv.open_text`'s (the file is opened there).
- :data:`ENABLED` (False: the text reader of before, unchanged: tests compare the two).

Outputs are bit for bit those of the text reader (tests/test_csv_fast_parse.py).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from types import TracebackType
from typing import Any, BinaryIO, overload

import numpy as np
from numba import njit
from numpy.typing import NDArray

from testbench.recording.csv_numbers import fixed_point_ns

#: Use the fast path (False: read the file through the text reader of before; tests compare both).
ENABLED = True
#: Delimiters the kernel takes (a sniffed ``,``/``;``/tab or a given ``|``): never a digit, ``.``, ``-``.
FAST_DELIMITERS = (",", ";", "\t", "|")
#: Bytes read from the file at a time.
READ_BYTES = 1 << 20
#: Bytes of text decoded at a time for the string path (cut at a line end).
TEXT_BYTES = 8 << 10
#: Most significant digits of a cell converted here (``m < 10**18``: exact in int64).
MAX_DIGITS = 18
_BOM = b"\xef\xbb\xbf"
_BREAK = re.compile(rb"\r\n?|\n")  # a line end as TextIOWrapper(newline=None) reads it
_POW10 = np.array([10.0**k for k in range(23)])  # 1e0 .. 1e22: each exact in binary64
_INT_POW10 = np.array([10**k for k in range(19)], dtype=np.int64)
_TWO53 = 2**53
_INT64_MAX = 2**63 - 1
_NO_EXPONENT = -(2**30)  # q of a cell with too many digits or a huge exponent: not converted here
_CLEAN, _NOT_CLEAN = 0, 1


#: Powers of ten in the Eisel-Lemire table (beyond: zero, a subnormal or an overflow, not taken).
_EL_MIN, _EL_MAX = -348, 347


def _powers() -> NDArray[np.uint64]:
    """``10**e`` for ``e`` in ``_EL_MIN .. _EL_MAX`` as 128-bit mantissas (high, low 64 bits),
    rounded down: ``10**e ~ x * 2**k`` with ``2**127 <= x < 2**128`` (exact integer arithmetic)."""
    out = np.empty((_EL_MAX - _EL_MIN + 1, 2), dtype=np.uint64)
    for e in range(_EL_MIN, _EL_MAX + 1):
        if e >= 0:
            p = 10**e
            b = p.bit_length()
            x = p >> (b - 128) if b > 128 else p << (128 - b)
        else:
            d = 10 ** (-e)
            x = (1 << (127 + d.bit_length())) // d
        assert 1 << 127 <= x < 1 << 128
        out[e - _EL_MIN] = (x >> 64, x & ((1 << 64) - 1))
    return out


POW10_128 = _powers()
_U32 = np.uint64(32)
_M32 = np.uint64(0xFFFFFFFF)
_U1 = np.uint64(1)
_U0 = np.uint64(0)
_U9 = np.uint64(9)
_U63 = np.uint64(63)
_U3 = np.uint64(3)
_M9 = np.uint64(0x1FF)
_MAXU = np.uint64(0xFFFFFFFFFFFFFFFF)


@njit(cache=True, nogil=True)
def mul64(a, b):  # type: ignore[no-untyped-def]  # pragma: no cover (compiled)
    """The 128-bit product of two uint64 as (high, low) uint64."""
    a_lo, a_hi = a & _M32, a >> _U32
    b_lo, b_hi = b & _M32, b >> _U32
    p0, p1, p2, p3 = a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi
    mid = (p0 >> _U32) + (p1 & _M32) + (p2 & _M32)
    lo = (mid << _U32) | (p0 & _M32)
    hi = p3 + (p1 >> _U32) + (p2 >> _U32) + (mid >> _U32)
    return hi, lo


@njit(cache=True, nogil=True)
def eisel_lemire(m, q):  # type: ignore[no-untyped-def]  # pragma: no cover (compiled)
    """``m * 10**q`` (``m``: uint64 > 0) correctly rounded, and True; or (nan, False) where the
    algorithm cannot decide (a product too close to a halfway point, a subnormal or infinite
    result, ``q`` outside the table). The Eisel-Lemire algorithm (D. Lemire, "Number parsing at a
    gigabyte per second", Software: Practice and Experience 51(8), 2021), as Go's
    ``strconv.eiselLemire64``: the 128-bit product of the normalized ``m`` and ``10**q``'s mantissa
    decides the 54 leading bits unless its low bits leave a halfway case open."""
    if q < _EL_MIN or q > _EL_MAX:
        return np.nan, False
    x = m
    clz = 0
    if x <= np.uint64(0x00000000FFFFFFFF):
        clz += 32
        x <<= np.uint64(32)
    if x <= np.uint64(0x0000FFFFFFFFFFFF):
        clz += 16
        x <<= np.uint64(16)
    if x <= np.uint64(0x00FFFFFFFFFFFFFF):
        clz += 8
        x <<= np.uint64(8)
    if x <= np.uint64(0x0FFFFFFFFFFFFFFF):
        clz += 4
        x <<= np.uint64(4)
    if x <= np.uint64(0x3FFFFFFFFFFFFFFF):
        clz += 2
        x <<= np.uint64(2)
    if x <= np.uint64(0x7FFFFFFFFFFFFFFF):
        clz += 1
        x <<= np.uint64(1)
    exp2 = ((217706 * q) >> 16) + 64 + 1023 - clz
    hi5 = POW10_128[q - _EL_MIN, 0]
    lo5 = POW10_128[q - _EL_MIN, 1]
    x_hi, x_lo = mul64(x, hi5)
    if (x_hi & _M9) == _M9 and x_lo + x < x:
        y_hi, y_lo = mul64(x, lo5)
        m_hi, m_lo = x_hi, x_lo + y_hi
        if m_lo < x_lo:
            m_hi += _U1
        if (m_hi & _M9) == _M9 and m_lo == _MAXU and y_lo + x < x:
            return np.nan, False
        x_hi, x_lo = m_hi, m_lo
    msb = x_hi >> _U63
    mant = x_hi >> (msb + _U9)
    exp2 -= 1 - np.int64(msb)
    if x_lo == _U0 and (x_hi & _M9) == _U0 and (mant & _U3) == _U1:
        return np.nan, False
    mant += mant & _U1
    mant >>= _U1
    if (mant >> np.uint64(53)) > _U0:
        mant >>= _U1
        exp2 += 1
    if exp2 <= 0 or exp2 >= 0x7FF:
        return np.nan, False
    return math.ldexp(float(mant), exp2 - 1075), True


@njit(cache=True, nogil=True)
def exact_float(m: int, q: int, neg: bool) -> tuple[float, bool]:  # pragma: no cover (compiled)
    """``(-1)**neg * m * 10**q`` correctly rounded, and True; or (nan, False) when neither Clinger's
    exact fast path nor :func:`eisel_lemire` decides it (module docstring)."""
    if m == 0:
        v = 0.0
    elif q == _NO_EXPONENT:
        return np.nan, False
    elif m > _TWO53:
        v, ok = eisel_lemire(np.uint64(m), q)
        if not ok:
            return np.nan, False
    elif 0 <= q <= 22:
        v = float(m) * _POW10[q]
    elif -22 <= q < 0:
        v = float(m) / _POW10[-q]
    elif 22 < q <= 22 + 15 and m <= _TWO53 // _INT_POW10[q - 22]:
        v = float(m * _INT_POW10[q - 22]) * _POW10[22]
    else:
        v, ok = eisel_lemire(np.uint64(m), q)
        if not ok:
            return np.nan, False
    return (-v if neg else v), True


@njit(cache=True, nogil=True)
def parse_rows(buf, pos, end, r, rows, width, delim, eof, vals, mant, expo, inexact):  # type: ignore[no-untyped-def]  # pragma: no cover (compiled)
    """Rows ``r..`` of a block from ``buf[pos:end]`` (``end`` just after a ``\\n``, or the end of the
    file when ``eof``): cell ``j`` of row ``k`` into ``vals[j, k]`` (float64, nan where not exact,
    ``inexact[j]`` then set), ``mant[j, k]`` (its digits, signed) and ``expo[j, k]`` (its power of ten,
    :data:`_NO_EXPONENT` when not representable). Stops after ``rows`` rows or at ``end``.

    Returns ``(rows done, position after them, status)``: status 1 at the first line not in the
    clean form (nothing of the block is used then).
    """
    p = pos
    while r < rows and p < end:
        for j in range(width):
            neg = False
            if p < end and buf[p] == 45:  # '-'
                neg = True
                p += 1
            m = 0
            nd = 0  # significant digits (from the first non-zero one)
            nint = 0
            while p < end and 48 <= buf[p] <= 57:
                d = buf[p] - 48
                if nd or d:
                    nd += 1
                    if nd <= 18:
                        m = m * 10 + d
                nint += 1
                p += 1
            if nint == 0:
                return r, p, 1
            q = 0
            if p < end and buf[p] == 46:  # '.'
                p += 1
                nfrac = 0
                while p < end and 48 <= buf[p] <= 57:
                    d = buf[p] - 48
                    if nd or d:
                        nd += 1
                        if nd <= 18:
                            m = m * 10 + d
                            q -= 1
                    else:
                        q -= 1
                    nfrac += 1
                    p += 1
                if nfrac == 0:
                    return r, p, 1
            if p < end and (buf[p] == 69 or buf[p] == 101):  # 'E' 'e'
                p += 1
                eneg = False
                if p < end and (buf[p] == 43 or buf[p] == 45):
                    eneg = buf[p] == 45
                    p += 1
                e = 0
                ne = 0
                while p < end and 48 <= buf[p] <= 57:
                    if e < 100_000:
                        e = e * 10 + (buf[p] - 48)
                    ne += 1
                    p += 1
                if ne == 0:
                    return r, p, 1
                if e >= 100_000:
                    nd = 99  # an exponent this large: not converted here
                q += -e if eneg else e
            if j < width - 1:
                if p < end and buf[p] == delim:
                    p += 1
                else:
                    return r, p, 1
            elif p < end and buf[p] == 10:
                p += 1
            elif p + 1 < end and buf[p] == 13 and buf[p + 1] == 10:
                p += 2
            elif not (p == end and eof):
                return r, p, 1
            if nd > 18:
                q = _NO_EXPONENT
            v, ok = exact_float(m, q, neg)
            if not ok:
                inexact[j] = True
            vals[j, r] = v
            mant[j, r] = -m if neg else m
            expo[j, r] = q
        r += 1
    return r, p, 0


@njit(cache=True, nogil=True)
def scaled_ns(mant, expo, zeros, out):  # type: ignore[no-untyped-def]  # pragma: no cover (compiled)
    """``out = mant * 10**(expo + zeros)`` exactly in int64; False (``out`` partly written) when a cell
    is not an integer number of ns or beyond int64."""
    limit = _INT64_MAX
    for k in range(len(mant)):
        m = mant[k]
        if m == 0:
            out[k] = 0
            continue
        e = expo[k] + zeros
        if expo[k] == _NO_EXPONENT or e < 0 or e > 18:
            return False
        f = _INT_POW10[e]
        if abs(m) > limit // f:
            return False
        out[k] = m * f
    return True


class ByteLines:
    """The lines of a CSV file opened by :func:`~ingest_csv.open_text`, read as bytes.

    Iterated, it gives the text lines (line ends dropped) as the text file did; :meth:`block` converts
    the next rows at once when they are clean (module docstring). A context manager (closes the file).
    """

    def __init__(self, fh: Any) -> None:
        self._fh = fh
        self._raw: BinaryIO = fh.buffer
        self._buf = b""
        self._base = 0  # file offset of _buf[0]
        self._pos = 0  # the first byte not yet taken as lines
        self._eof = False
        self._queue: list[str] = []  # decoded lines of _buf[_pos:_qend], _qi of them taken
        self._qi = 0
        self._qend = 0
        self._first = 0  # file offset of the first line (3 after a BOM)
        self.fast = True
        self._readers: list[Any] = []  # generators reading these lines (closed before the file)

    def __enter__(self) -> ByteLines:
        return self

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        try:
            for reader in self._readers:
                reader.close()  # a prefetching reader joins its thread: it never reads a closed file
        finally:
            self._fh.close()

    def read_by(self, reader: Any) -> Any:
        """``reader`` (a generator over these lines), closed when this file is, before it closes."""
        self._readers.append(reader)
        return reader

    @property
    def eof(self) -> bool:
        """Every line taken (none decoded and left)."""
        return self._eof and self._pos >= len(self._buf) and self._qi >= len(self._queue)

    def _fill(self) -> int:
        """Read more of the file (dropping the bytes before ``_pos``); the number of bytes dropped."""
        data = self._raw.read(READ_BYTES)
        dropped = self._pos
        if not data:
            self._eof = True
            return 0
        self._buf = self._buf[dropped:] + data
        self._base += dropped
        self._pos, self._qend = 0, self._qend - dropped
        if self._base == 0 and self._buf.startswith(_BOM):
            self._pos = self._first = len(_BOM)
        return dropped

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        if self._qi >= len(self._queue):
            self._decode()
        self._qi += 1
        return self._queue[self._qi - 1]

    def _decode(self) -> None:
        """The next chunk of lines (at most :data:`TEXT_BYTES`, cut at a line end) as text."""
        self._pos, self._queue, self._qi = max(self._pos, self._qend), [], 0
        while True:
            cut = self._buf.rfind(b"\n", self._pos, self._pos + TEXT_BYTES)
            if cut < 0:
                cut = self._buf.find(b"\n", self._pos)
            if cut >= 0 or self._eof:
                break
            self._fill()
        end = cut + 1 if cut >= 0 else len(self._buf)
        if end <= self._pos:
            raise StopIteration
        text = self._buf[self._pos : end].decode("utf-8")
        if "\r" in text:
            text = text.replace("\r\n", "\n").replace("\r", "\n")
        lines = text.split("\n")
        if text.endswith("\n"):
            lines.pop()
        self._queue, self._qend = lines, end

    def _skip(self, p: int, n: int) -> int | None:
        """The offset in ``_buf`` after ``n`` line ends from ``p`` (None: not in the bytes read)."""
        for _ in range(n):
            hit = _BREAK.search(self._buf, p)
            if hit is None or (hit.group() == b"\r" and hit.end() == len(self._buf) and not self._eof):
                return None  # (a \r last of the bytes read: \r\n if the next byte is \n)
            p = hit.end()
        return p

    def seek_line(self, line: int) -> bool:
        """Go back to the start of line ``line`` (1-based) if the file's start is still read; False
        (nothing changed, the fast path off) otherwise."""
        first = self._first - self._base  # (in _buf, if the first line is still there)
        p = self._skip(first, line - 1) if ENABLED and first >= 0 else None
        if p is None:
            self.fast = False
            return False
        self._pos, self._queue, self._qi, self._qend = p, [], 0, p
        return True

    def _untake(self) -> bool:
        """Hand the decoded lines not yet taken back to the bytes (False if they are not there)."""
        if self._qi >= len(self._queue):
            self._pos, self._queue, self._qi = max(self._pos, self._qend), [], 0
            return True
        p = self._skip(self._pos, self._qi)
        if p is None:
            return False
        self._pos, self._queue, self._qi, self._qend = p, [], 0, p
        return True

    def block(self, rows: int, width: int, delim: str, start: int) -> FastBlock | None:
        """The next ``rows`` rows (fewer at the end of the file) converted at once, numbered from line
        ``start``; None when they are not all in the clean form, or at the end of the file."""
        if not self._untake():
            return None
        vals = np.empty((width, rows))
        mant = np.empty((width, rows), dtype=np.int64)
        expo = np.empty((width, rows), dtype=np.int32)
        inexact = np.zeros(width, dtype=np.bool_)
        r, p = 0, self._pos
        while True:
            end = len(self._buf) if self._eof else self._buf.rfind(b"\n", p) + 1
            if end > p:
                buf = np.frombuffer(self._buf, dtype=np.uint8)
                args = (width, ord(delim), self._eof, vals, mant, expo, inexact)
                r, p, status = parse_rows(buf, p, end, r, rows, *args)
                if status != _CLEAN:
                    return None
            if r == rows or (self._eof and p >= len(self._buf)):
                break
            p -= self._fill()
        if r == 0:
            return None
        # its own bytes (a copy, ~70 B a row): a view would keep the whole read buffer alive with
        # every block held (the prefetched one too), a MiB each
        text = BlockText(self._buf[self._pos : p], start, r, delim, width)
        self._pos = self._qend = p
        return FastBlock(text, vals[:, :r], mant[:, :r], expo[:, :r], inexact)


class BlockText:
    """The text of a clean block of ``n`` rows from line ``start``, made when asked for (an error
    message, a column not converted here). No reference back to the block: no cycle to collect."""

    def __init__(self, data: bytes, start: int, n: int, delim: str, width: int) -> None:
        self.data, self.start, self.n, self.delim, self.width = data, start, n, delim, width
        self._cells: list[list[str]] | None = None

    def lines(self) -> list[str]:
        """The rows' text (line ends dropped)."""
        text = str(self.data, "ascii").replace("\r\n", "\n")
        lines = text.split("\n")
        if text.endswith("\n"):
            lines.pop()
        return lines

    def cells(self) -> list[list[str]]:
        """The cells column by column, as text (what ``split_columns`` gives for these rows)."""
        if self._cells is None:
            flat = "\n".join(self.lines()).replace(self.delim, "\n").split("\n")
            self._cells = [flat[j :: self.width] for j in range(self.width)]
        return self._cells


class FastBlock:
    """A clean block: its rows' converted cells (``vals``, ``mant``, ``expo``: :func:`parse_rows`),
    read as an ``ingest_csv.CsvBlock`` (``lines``, ``columns``, ``rows``; text made when asked for)."""

    def __init__(
        self,
        text: BlockText,
        vals: NDArray[np.float64],
        mant: NDArray[np.int64],
        expo: NDArray[np.int32],
        inexact: NDArray[np.bool_],
    ) -> None:
        self.text = text
        self.lines = FastLines(text)
        self.columns = [
            FastColumn(text, j, None if inexact[j] else vals[j], mant[j], expo[j]) for j in range(text.width)
        ]

    @property
    def rows(self) -> list[list[str]]:
        """The cells row by row, as text."""
        return [list(r) for r in zip(*self.text.cells(), strict=True)]


class FastLines(Sequence[tuple[int, str]]):
    """``(line number, text)`` of a :class:`FastBlock`'s rows (text made when asked for)."""

    def __init__(self, text: BlockText) -> None:
        self.text = text

    def __len__(self) -> int:
        return self.text.n

    @overload
    def __getitem__(self, k: int) -> tuple[int, str]: ...
    @overload
    def __getitem__(self, k: slice) -> list[tuple[int, str]]: ...
    def __getitem__(self, k: int | slice) -> tuple[int, str] | list[tuple[int, str]]:
        t = self.text
        return list(zip(range(t.start, t.start + t.n), t.lines(), strict=True))[k]


class FastColumn(Sequence[str]):
    """Column ``j`` of a :class:`FastBlock`: its text cells as a sequence, and the converted values
    (``vals`` None: some cell not converted here)."""

    def __init__(
        self,
        text: BlockText,
        j: int,
        vals: NDArray[np.float64] | None,
        mant: NDArray[np.int64],
        expo: NDArray[np.int32],
    ) -> None:
        self.text, self.j, self.vals, self.mant, self.expo = text, j, vals, mant, expo

    def __len__(self) -> int:
        return self.text.n

    @overload
    def __getitem__(self, k: int) -> str: ...
    @overload
    def __getitem__(self, k: slice) -> list[str]: ...
    def __getitem__(self, k: int | slice) -> str | list[str]:
        return self.text.cells()[self.j][k]

    def __iter__(self) -> Iterator[str]:
        return iter(self.text.cells()[self.j])

    def values(self) -> NDArray[np.float64] | None:
        """The cells as float64 (a new array), or None when some cell is not converted here."""
        return None if self.vals is None else self.vals.copy()

    def ns(self, scale: int) -> NDArray[np.int64] | None:
        """The cells times ``scale`` (a power of ten) as int64, exactly; None when not all are whole."""
        zeros = len(str(scale)) - 1
        if 10**zeros != scale:
            return None
        out = np.empty(self.text.n, dtype=np.int64)
        return out if scaled_ns(self.mant, self.expo, zeros, out) else None


def lines_of(fh: Any) -> Any:
    """An open CSV text file (:func:`~ingest_csv.open_text`) read as :class:`ByteLines`, or the text
    file itself when the fast path is off (:data:`ENABLED`)."""
    return ByteLines(fh) if ENABLED else fh


def fast_block(source: object, rows: int, width: int, delim: str | None, start: int) -> FastBlock | None:
    """The next block of ``source`` converted at once (:meth:`ByteLines.block`), or None: read it as
    text (not a :class:`ByteLines`, another delimiter, not clean)."""
    if not isinstance(source, ByteLines) or not source.fast or delim not in FAST_DELIMITERS:
        return None
    return source.block(rows, width, str(delim), start)


def fast_values(cells: Sequence[str]) -> NDArray[np.float64] | None:
    """The float64 values of a :class:`FastColumn` when converted here, else None."""
    return cells.values() if isinstance(cells, FastColumn) else None


def block_ns(texts: Sequence[str], scale: int) -> NDArray[np.int64] | None:
    """Time stamps times ``scale`` as int64: a :class:`FastColumn`'s when converted here, else
    :func:`~testbench.recording.csv_numbers.fixed_point_ns`'s (None: convert cell by cell)."""
    if isinstance(texts, FastColumn) and (ns := texts.ns(scale)) is not None:
        return ns
    return fixed_point_ns(texts, scale)
