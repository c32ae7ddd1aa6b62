"""Strict config-table validation: unknown keys, types and ranges, each error naming its key path."""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from testbench.core.errors import ConfigError

#: Marks a required key in :func:`take_keys`.
REQUIRED: Any = ...

#: The recording-values policy (README: Reliability), one bound per sensor for every reader and for
#: a simulated sensor's white noise: a gyro value above 100 rad/s (5,730 deg/s, beyond the +-4,000
#: deg/s of any MEMS gyro) or an accelerometer value above 1e4 m/s^2 (about 1,000 g, beyond any
#: MEMS accelerometer's range) is not a reading.
GYRO_LIMIT_RAD_S = 100.0
ACCEL_LIMIT_M_S2 = 1.0e4

#: A number as the text inputs (CSV cells, motion CSV, Kalibr yaml) may write it: decimal digits, an
#: optional point and exponent, and the words nan / inf / infinity. Python's ``float()`` also takes
#: ``1_0`` (= 10), surrounding spaces and other Unicode digits; those are refused.
NUMBER_PATTERN = re.compile(
    r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE
)


def is_number_text(text: str) -> bool:
    """True if ``text`` is a number in the strict syntax of :data:`NUMBER_PATTERN` (no ``_``, no spaces)."""
    return NUMBER_PATTERN.fullmatch(text) is not None


def parse_number(text: str) -> float:
    """``float(text)`` for text in the strict syntax; ``ValueError`` otherwise (``1_0`` included)."""
    if not is_number_text(text):
        raise ValueError(f"not a number: {text!r}")
    return float(text)


def take_keys(table: Any, allowed: Mapping[str, Any], path: str) -> dict[str, Any]:
    """Check ``table`` has only ``allowed`` keys and return every key with its value or default.

    ``allowed`` maps key -> default; a default of :data:`REQUIRED` makes the key mandatory.
    """
    if not isinstance(table, Mapping):
        raise ConfigError(path, f"expected a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        where = f"{path}.{unknown[0]}" if path else unknown[0]
        raise ConfigError(where, f"unknown key (allowed: {', '.join(sorted(allowed))})")
    out: dict[str, Any] = {}
    for name, default in allowed.items():
        if name in table:
            out[name] = table[name]
        elif default is REQUIRED:
            raise ConfigError(f"{path}.{name}" if path else name, "required key is missing")
        else:
            out[name] = default
    return out


def number(value: Any, path: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    """A finite float (ints accepted, booleans refused), optionally > 0 or >= 0."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(path, f"expected a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not np.isfinite(v):
        raise ConfigError(path, f"must be finite, got {value!r}")
    if positive and v <= 0.0:
        raise ConfigError(path, f"must be > 0, got {value!r}")
    if nonnegative and v < 0.0:
        raise ConfigError(path, f"must be >= 0, got {value!r}")
    return v


def integer(value: Any, path: str, *, nonnegative: bool = False) -> int:
    """An integer (booleans and floats refused)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(path, f"expected an integer, got {type(value).__name__} {value!r}")
    if nonnegative and value < 0:
        raise ConfigError(path, f"must be >= 0, got {value!r}")
    return int(value)


def string(value: Any, path: str) -> str:
    """A string."""
    if not isinstance(value, str):
        raise ConfigError(path, f"expected a string, got {type(value).__name__} {value!r}")
    return value


#: A plain name: what a config or a file may name an output after (``experiment.name``).
PLAIN_NAME_MAX = 100
_PLAIN_EXTRA = frozenset("._+-")


def plain_name(value: Any, path: str) -> str:
    """A name safe as a file name: ASCII letters, digits and ``. _ + -``, not starting with ``.``,
    1 to :data:`PLAIN_NAME_MAX` characters (no ``/``, ``..``, NUL, unicode look-alikes)."""
    text = string(value, path)
    ok = (
        0 < len(text) <= PLAIN_NAME_MAX
        and not text.startswith(".")
        and all((c.isascii() and c.isalnum()) or c in _PLAIN_EXTRA for c in text)
    )
    if not ok:
        shown = text[:40] + ("..." if len(text) > 40 else "")
        raise ConfigError(
            path,
            f"must be a plain name (ASCII letters, digits, '.', '_', '+', '-', not starting with '.', "
            f"at most {PLAIN_NAME_MAX} characters), got {shown!r}",
        )
    return text


#: Deepest nesting of tables and arrays accepted in a config (TOML, or the JSON a run recorded).
MAX_NESTING = 32


def check_nesting(value: Any, path: str = "", depth: int = 0) -> None:
    """Refuse tables or arrays nested deeper than :data:`MAX_NESTING` (ConfigError naming the key)."""
    if depth > MAX_NESTING:
        raise ConfigError(path, f"nested deeper than {MAX_NESTING} levels")
    if isinstance(value, Mapping):
        for k, v in value.items():
            check_nesting(v, f"{path}.{k}" if path else str(k), depth + 1)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            check_nesting(v, f"{path}[{i}]", depth + 1)
