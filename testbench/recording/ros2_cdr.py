"""CDR (ROS 2 serialization, little-endian XCDR1) of the testbench channels, a whole block at a time.

Every per-sample channel has a fixed layout on its stream: its strings (``frame_id``, a filter's
name) and sequence lengths (the transforms of one ``/tf`` message) do not change, so each message is
the same bytes but for its numbers, at the same offsets. :class:`Layout` computes those offsets once
from one example message (CDR rules: 4-byte encapsulation header ``00 01 00 00``; each primitive
aligned to its size, counted from the end of that header; a string is a ``uint32`` length with the
terminating NUL and the bytes; a sequence a ``uint32`` count and its elements; padding zero) and
then encodes a block of N messages as one numpy structured array (:meth:`Layout.encode`) and decodes
one back (:meth:`Layout.decode`). tests/test_mcap.py checks the bytes against the serializers of
mcap-ros2-support and rosbags (``serialize_cdr``) on random messages.

Messages that do not have a fixed layout (``/scene``), and files whose messages do not match the
layout of their first message, go through mcap-ros2-support's dynamic (per message) encoder and
decoder: :func:`encode_one`, :func:`decode_one`.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from functools import cache, lru_cache
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from testbench.recording.ros2_msgs import Registry

#: CDR encapsulation header: CDR_LE (representation 0x0001), options 0.
HEADER = b"\x00\x01\x00\x00"

_DTYPES = {
    "bool": "u1", "byte": "u1", "char": "u1", "uint8": "u1", "int8": "i1", "int16": "<i2",
    "uint16": "<u2", "int32": "<i4", "uint32": "<u4", "int64": "<i8", "uint64": "<u8",
    "float32": "<f4", "float64": "<f8",
}  # fmt: skip


class Layout:
    """The fixed CDR layout of one message type with given strings and sequence lengths.

    Parameters
    ----------
    registry : Registry
        The definitions.
    type_name : str
        Full message type (``sensor_msgs/msg/Imu``).
    example : mapping
        The fixed part: string values and sequences (lists of element mappings) by field name,
        nested as the message is; numbers may be left out (they are the variable part).

    Attributes
    ----------
    paths : list of str
        The numeric leaves, dotted (``header.stamp.sec``, ``transforms[1].transform.rotation.w``).
    dtype : numpy.dtype
        Structured dtype of one message: a field per path at its byte offset; itemsize = message size.
    template : bytes
        One message with every number zero.
    """

    def __init__(self, registry: Registry, type_name: str, example: Mapping[str, Any]) -> None:
        self.type_name = type_name
        self._buf = bytearray(HEADER)
        self._fixed: list[tuple[int, int]] = [(0, 4)]
        names: list[str] = []
        formats: list[str] = []
        offsets: list[int] = []
        self._reg = registry

        def align(size: int) -> None:
            pad = (-(len(self._buf) - 4)) % size
            if pad:
                self._fixed.append((len(self._buf), pad))
                self._buf += b"\x00" * pad

        def raw(data: bytes) -> None:
            self._fixed.append((len(self._buf), len(data)))
            self._buf += data

        def single(kind: str, value: Any, path: str) -> None:
            if kind == "string":
                text = ("" if value is None else str(value)).encode("utf-8") + b"\x00"
                align(4)
                raw(len(text).to_bytes(4, "little") + text)
            elif kind in _DTYPES:
                dt = np.dtype(_DTYPES[kind])
                align(dt.itemsize)
                names.append(path)
                formats.append(dt.str)
                offsets.append(len(self._buf))
                self._buf += b"\x00" * dt.itemsize
            else:
                walk(kind, value if isinstance(value, Mapping) else {}, path + ".")

        def walk(kind: str, value: Mapping[str, Any], prefix: str) -> None:
            for f in registry.fields(kind):
                v = value.get(f.name)
                p = prefix + f.name
                if f.array is None:
                    single(f.type, v, p)
                    continue
                items = list(v) if v is not None else []
                if f.array >= 0:
                    items = (items + [None] * f.array)[: f.array]
                else:
                    align(4)
                    raw(len(items).to_bytes(4, "little"))
                for i, item in enumerate(items):
                    single(f.type, item, f"{p}[{i}]")

        walk(type_name, example, "")
        self.paths = names
        self.template = bytes(self._buf)
        self.dtype = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": len(self.template)}
        )
        mask = np.zeros(len(self.template), dtype=bool)
        for start, size in self._fixed:
            mask[start : start + size] = True
        self._mask = mask
        self._fixed_bytes = np.frombuffer(self.template, dtype=np.uint8)[mask]

    @property
    def size(self) -> int:
        """Bytes per message."""
        return len(self.template)

    def encode(self, n: int, values: Mapping[str, NDArray[Any] | float]) -> list[bytes]:
        """``n`` messages with numeric leaves ``values`` (path -> length-n array or scalar; others 0).

        Raises
        ------
        KeyError
            A path that is not a numeric leaf of the layout.
        """
        return split_bytes(self.encode_rows(n, values).tobytes(), self.size)

    def encode_rows(self, n: int, values: Mapping[str, NDArray[Any] | float]) -> NDArray[np.uint8]:
        """The messages of :meth:`encode` as the rows of one ``(n, size)`` uint8 array (no bytes
        object per message: what ``MessageAdder.add_rows`` writes)."""
        block = np.frombuffer(bytearray(self.template * n), dtype=self.dtype)
        self.fill(block, values)
        return block.view(np.uint8).reshape(n, self.size)

    def fill(self, block: NDArray[Any], values: Mapping[str, NDArray[Any] | float], prefix: str = "") -> None:
        """Set the numeric leaves ``values`` (path -> length-n array or scalar) in ``block``, a
        structured array holding this layout's fields as ``prefix + path`` (:meth:`encode_rows`'s
        block, or the records of several channels side by side:
        :class:`~testbench.recording.message_adder.SampleRecords`).

        Raises
        ------
        KeyError
            A path that is not a numeric leaf of the layout.
        """
        fields = self.dtype.fields
        for path, col in values.items():
            if path not in fields:
                raise KeyError(f"{self.type_name} has no numeric field {path!r}")
            block[prefix + path] = col

    def defer(self, n: int, values: Mapping[str, NDArray[Any] | float]) -> Unencoded:
        """The messages of :meth:`encode`, not yet encoded: the writer encodes them in place with
        the other channels of each sample (:class:`~testbench.recording.message_adder.SampleRecords`),
        the same bytes."""
        return Unencoded(self, n, values)

    def decode(self, datas: Sequence[bytes]) -> NDArray[Any] | None:
        """The messages as one structured array, or None if one does not have this layout."""
        s = self.size
        if any(len(d) != s for d in datas):
            return None
        joined = b"".join(datas)
        u8 = np.frombuffer(joined, dtype=np.uint8).reshape(len(datas), s)
        if not np.all(u8[:, self._mask] == self._fixed_bytes):
            return None
        return np.frombuffer(joined, dtype=self.dtype)


class Unencoded(NamedTuple):
    """``n`` messages of one :class:`Layout` with numeric leaves ``values``, not yet encoded
    (:meth:`Layout.defer`); :meth:`rows` gives :meth:`Layout.encode_rows`'s bytes."""

    layout: Layout
    n: int
    values: Mapping[str, NDArray[Any] | float]

    def rows(self) -> NDArray[np.uint8]:
        """The ``(n, size)`` uint8 rows of the messages."""
        return self.layout.encode_rows(self.n, self.values)


#: Pieces cut per ``struct`` unpack by :func:`split_bytes` (its compiled formats stay small: a
#: format of ``k`` pieces holds about 32 bytes per piece).
SPLIT_PIECES = 1024


@lru_cache(maxsize=16)
def _pieces(size: int, n: int) -> struct.Struct:
    return struct.Struct("<" + f"{size}s" * n)


def split_bytes(data: bytes, size: int) -> list[bytes]:
    """``data`` cut into consecutive pieces of ``size`` bytes (its length a multiple of ``size``).

    The same list as ``[data[i : i + size] for i in range(0, len(data), size)]``, cut by ``struct``
    unpacks of :data:`SPLIT_PIECES` pieces in C (about 3x faster for the thousands of messages of a
    block).
    """
    n, rest = divmod(len(data), size)
    if rest:
        raise ValueError(f"split_bytes: {len(data)} bytes are not a multiple of {size}")
    out: list[bytes] = []
    full = _pieces(size, SPLIT_PIECES)
    whole = n - n % SPLIT_PIECES
    for k in range(0, whole, SPLIT_PIECES):
        out += full.unpack_from(data, k * size)
    if n > whole:
        out += _pieces(size, n - whole).unpack_from(data, whole * size)
    return out


# --------------------------------------------------------------------------------------------------
# The general (per message) path, through mcap-ros2-support.


@cache
def _encoders(type_name: str, schema_text: str) -> Any:
    from mcap_ros2._dynamic import serialize_dynamic

    return serialize_dynamic(type_name, schema_text)[type_name]


@cache
def _decoders(type_name: str, schema_text: str) -> Any:
    from mcap_ros2._dynamic import generate_dynamic

    return generate_dynamic(type_name, schema_text)[type_name]


def encode_one(type_name: str, schema_text: str, message: Mapping[str, Any]) -> bytes:
    """CDR of one message given as nested mappings (mcap-ros2-support's dynamic serializer)."""
    return bytes(_encoders(type_name, schema_text)(message))


def to_dict(value: Any) -> Any:
    """A decoded message (mcap-ros2-support objects) as nested dicts and lists."""
    slots = getattr(type(value), "__slots__", None)
    if slots is not None and not isinstance(value, (bytes, str)):
        return {k: to_dict(getattr(value, k)) for k in slots}
    if isinstance(value, list | tuple):
        return [to_dict(v) for v in value]
    return value


def decode_one(type_name: str, schema_text: str, data: bytes) -> dict[str, Any]:
    """One CDR message as nested dicts (mcap-ros2-support's dynamic decoder).

    Raises
    ------
    ValueError
        If the bytes do not decode with the definition (too short, bad string).
    """
    try:
        return to_dict(_decoders(type_name, schema_text)(data))
    except Exception as exc:  # the decoder raises struct.error, IndexError, UnicodeDecodeError, ...
        raise ValueError(f"not a valid CDR {type_name} message ({type(exc).__name__}: {exc})") from exc
