"""The recording options ``testbench process``, ``allan`` and ``magcal`` share, as reader keywords.

Its own module so that ``process`` does not import the Allan outputs (``scipy.optimize``, about
12 MB of resident memory) to parse its options (issue 24, item 4).
"""

from __future__ import annotations

from typing import Any

from testbench.core.errors import ConfigError


def reader_options(
    topic: str | None,
    time: str,
    columns: list[str] | None,
    units: list[str] | None,
    rate_hz: float | None,
) -> dict[str, Any]:
    """Keyword arguments of :func:`load_recording` (``topic``, ``time``, ``csv``) from the recording
    options ``testbench allan`` and ``testbench process`` share.

    ``columns`` / ``units`` are ``ROLE=VALUE`` items, comma-separated or repeated (as for
    ``testbench process``); a malformed item is a :class:`ConfigError` naming the option.
    """
    from testbench.recording.ingest import CsvOptions

    def pairs(values: list[str] | None, option: str) -> dict[str, str]:
        out: dict[str, str] = {}
        for value in values or []:
            for item in value.split(","):
                key, sep, val = item.partition("=")
                if not sep or not key.strip() or not val.strip():
                    raise ConfigError(option, f"expected KEY=VALUE items, got {item!r}")
                key, val = key.strip(), val.strip()
                if key in out:  # gyro=deg/s,gyro=rad/s: which one? never the last silently
                    raise ConfigError(option, f"{key} given twice ({out[key]}, {val})")
                out[key] = val
        return out

    csv = CsvOptions(columns=pairs(columns, "--columns"), units=pairs(units, "--units"), rate_hz=rate_hz)
    return {"topic": topic, "time": time, "csv": csv}


__all__ = ["reader_options"]
