"""IMU config tables -> :class:`~testbench.simulation.imu_model.ImuModel`: a preset plus overrides.

The ``[imu]`` table of an experiment config names a preset (:mod:`testbench.simulation.imu_presets`,
default :data:`DEFAULT_PRESET`) and overrides any top-level :class:`ImuModel` field and any
:class:`SensorModel` field per sensor (``[imu.gyro]``, ``[imu.accel]``). Every value is checked here
with the key path of the whole config in the error (``imu.gyro.noise_density``); units are those of
the model fields (SI of the sensed quantity, degrees only where the key says ``_deg``). TOML has no
null: ``"none"`` (or 0) disables an optional stage (``range``, ``resolution``, ``bandwidth_hz``,
``internal_rate_hz``).

Datasheet units
---------------
Any term may instead be given in the unit a datasheet prints, converted here once to SI
(:func:`si_table`, :func:`parse_unit`), either in the value, ``noise_density = "0.005
deg/s/sqrt(Hz)"`` (a list may mix units), or in the key, ``noise_density_deg_s_sqrt_hz = 0.005``
(:func:`unit_from_key_suffix`). The unit's dimensions must match the term's: an angle random walk
in ``deg/sqrt(h)`` is a noise density (``1 deg/sqrt(h) = pi/180/60 rad/s/sqrt(Hz)``), a bias
instability in ``deg/h`` or ``mg`` a bias, ``deg/h/sqrt(h)`` a rate random walk, ``%`` or ``ppm`` a
scale factor, ``g`` is standard gravity (9.80665 m/s^2, not the gram). An unknown unit or one whose
dimensions do not fit is a :class:`ConfigError` naming the key (exit 2).

Labels
------
A table that names no ``name`` but changes terms of its preset is labelled
``<preset>+overrides(<keys>)`` (e.g. ``ideal+overrides(gyro.noise_density)``), so a run never
claims to be a preset it is not; overrides equal to the preset's values leave the name alone.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import fields, replace
from fractions import Fraction
from typing import Any

import numpy as np

from filters.conventions import STANDARD_GRAVITY
from testbench.core.errors import ConfigError
from testbench.simulation.imu_model import (
    NONNEGATIVE_VEC_FIELDS,
    ImuModel,
    SensorModel,
    finite_float,
    mat3,
    vec3,
)
from testbench.simulation.imu_presets import get_preset

_MAT_FIELDS = ("cross_axis", "g_sensitivity")
_OPTIONAL_FIELDS = ("range", "resolution", "bandwidth_hz", "internal_rate_hz")  # 0 or "none" = off
_SENSOR_KEYS = tuple(f.name for f in fields(SensorModel))
_TOP_KEYS = (
    "preset",
    "name",
    "output_rate_hz",
    "earth_rate",
    "latitude_deg",
    "temperature_c",
    "temperature_rate_c_per_s",
    "temperature_ref_c",
    "gyro",
    "accel",
)

#: Preset used when the config table names none.
DEFAULT_PRESET = "paper-3dm-e10a"

# --------------------------------------------------------------------------------------------------
# Datasheet units (issue 12, item 4): converted here, once, to the SI units of the model fields
# --------------------------------------------------------------------------------------------------

_F = Fraction
#: Base dimensions of a unit: exponents of (angle, time, length, temperature).
Dims = tuple[Fraction, Fraction, Fraction, Fraction]
_ANGLE: Dims = (_F(1), _F(0), _F(0), _F(0))
_TIME: Dims = (_F(0), _F(1), _F(0), _F(0))
_LENGTH: Dims = (_F(0), _F(0), _F(1), _F(0))
_TEMP: Dims = (_F(0), _F(0), _F(0), _F(1))
_ONE: Dims = (_F(0), _F(0), _F(0), _F(0))


def _dpow(d: Dims, p: Fraction) -> Dims:
    return tuple(x * p for x in d)  # type: ignore[return-value]


def _dmul(a: Dims, b: Dims) -> Dims:
    return tuple(x + y for x, y in zip(a, b, strict=True))  # type: ignore[return-value]


_ACC = _dmul(_LENGTH, _dpow(_TIME, _F(-2)))
#: Unit symbols (case-insensitive) -> (factor to SI, dimensions). ``g`` is standard gravity (not gram).
UNIT_SYMBOLS: dict[str, tuple[float, Dims]] = {
    "1": (1.0, _ONE),
    "rad": (1.0, _ANGLE),
    "mrad": (1e-3, _ANGLE),
    "urad": (1e-6, _ANGLE),
    "deg": (math.pi / 180.0, _ANGLE),
    "arcmin": (math.pi / 10800.0, _ANGLE),
    "arcsec": (math.pi / 648000.0, _ANGLE),
    "s": (1.0, _TIME),
    "sec": (1.0, _TIME),
    "ms": (1e-3, _TIME),
    "us": (1e-6, _TIME),
    "min": (60.0, _TIME),
    "h": (3600.0, _TIME),
    "hr": (3600.0, _TIME),
    "hz": (1.0, _dpow(_TIME, _F(-1))),
    "khz": (1e3, _dpow(_TIME, _F(-1))),
    "m": (1.0, _LENGTH),
    "mm": (1e-3, _LENGTH),
    "g": (STANDARD_GRAVITY, _ACC),
    "mg": (1e-3 * STANDARD_GRAVITY, _ACC),
    "ug": (1e-6 * STANDARD_GRAVITY, _ACC),
    "k": (1.0, _TEMP),
    "degc": (1.0, _TEMP),
    "ppm": (1e-6, _ONE),
    "%": (1e-2, _ONE),
    "pct": (1e-2, _ONE),
    "percent": (1e-2, _ONE),
}
_TOKEN_RE = re.compile(r"\s*(sqrt\(|[A-Za-z%][A-Za-z]*|1|\^-?\d+|[/*()])")
_VALUE_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")


def _normalise_unit(text: str) -> str:
    t = text.replace("°C", "degC").replace("°", "deg").replace("µ", "u").replace("μ", "u")
    t = re.sub(r"√\s*([A-Za-z]+)", r"sqrt(\1)", t)
    t = re.sub(r"\brt([A-Za-z]+)", r"sqrt(\1)", t)
    t = re.sub(r"\bdps\b", "deg/s", t)
    t = re.sub(
        r"\b([A-Za-z]+)(\d)\b", lambda m: f"{m[1]}^{m[2]}" if m[1].lower() in UNIT_SYMBOLS else m[0], t
    )
    return t.replace("**", "^").replace(" ", "")


def parse_unit(text: str) -> tuple[float, Dims]:
    """Factor to SI and dimensions of a unit expression such as ``deg/s/sqrt(Hz)`` or ``m/s^2``.

    Grammar: symbols of :data:`UNIT_SYMBOLS` joined by ``/`` and ``*`` (left to right, so
    ``a/b/c = a/(b c)``), ``^n`` integer powers (``s^2``, also ``s2``), ``sqrt(...)`` (also ``rtHz``,
    ``√Hz``) and parentheses; ``°`` = ``deg``, ``µ`` = ``u``, ``dps`` = ``deg/s``, ``°C`` = ``K`` (a
    temperature *difference*). Raises ``ValueError`` naming the part not understood.
    """
    s = _normalise_unit(text)
    toks: list[str] = []
    pos = 0
    while pos < len(s):
        m = _TOKEN_RE.match(s, pos)
        if not m:
            raise ValueError(f"cannot read unit {text!r} at {s[pos:]!r}")
        toks.append(m.group(1))
        pos = m.end()
    i = 0

    def expr() -> tuple[float, Dims]:
        nonlocal i
        f, d = factor()
        while i < len(toks) and toks[i] in "/*":
            op = toks[i]
            i += 1
            g, e = factor()
            f, d = (f * g, _dmul(d, e)) if op == "*" else (f / g, _dmul(d, _dpow(e, _F(-1))))
        return f, d

    def factor() -> tuple[float, Dims]:
        nonlocal i
        if i >= len(toks):
            raise ValueError(f"cannot read unit {text!r}: incomplete")
        tok = toks[i]
        i += 1
        if tok in ("(", "sqrt("):
            f, d = expr()
            if i >= len(toks) or toks[i] != ")":
                raise ValueError(f"cannot read unit {text!r}: missing ')'")
            i += 1
            if tok == "sqrt(":
                f, d = math.sqrt(f), _dpow(d, _F(1, 2))
        elif tok.lower() in UNIT_SYMBOLS:
            f, d = UNIT_SYMBOLS[tok.lower()]
        else:
            raise ValueError(f"unknown unit {tok!r} in {text!r} (known: {', '.join(UNIT_SYMBOLS)})")
        if i < len(toks) and toks[i].startswith("^"):
            p = int(toks[i][1:])
            i += 1
            f, d = f**p, _dpow(d, _F(p))
        return f, d

    f, d = expr()
    if i != len(toks):
        raise ValueError(f"cannot read unit {text!r} at {''.join(toks[i:])!r}")
    return f, d


def unit_from_key_suffix(suffix: str) -> str:
    """The unit expression of a key suffix: ``deg_s_sqrt_hz`` -> ``deg/s/sqrt(hz)``.

    The first symbol is the numerator, every further one divides (``per`` is optional),
    ``sqrt_X`` divides by ``sqrt(X)``, a trailing digit is a power (``m_s2`` = ``m/s^2``),
    ``pct``/``percent`` = ``%``.
    """
    parts = [p for p in suffix.split("_") if p and p != "per"]
    out, j = "", 0
    while j < len(parts):
        p = parts[j]
        if p == "sqrt" and j + 1 < len(parts):
            p, j = f"sqrt({parts[j + 1]})", j + 1
        out += p if not out else "/" + p
        j += 1
    return out


#: Per sensor, the SI unit of each field (the unit of a plain number). ``u`` is the sensed quantity.
_FIELD_UNITS: dict[str, str] = {
    "noise_density": "{u}/sqrt(Hz)",
    "bias_instability": "{u}",
    "turn_on_bias_sigma": "{u}",
    "bias_mean": "{u}",
    "range": "{u}",
    "resolution": "{u}",
    "random_walk": "{u}/sqrt(s)",
    "temp_bias_coeff": "{u}/K",
    "scale_factor_ppm": "ppm",
    "temp_scale_ppm_per_k": "ppm/K",
    "cross_axis": "1",
    "cross_axis_sigma": "1",
    "misalignment_sigma_deg": "deg",
    "g_sensitivity": "rad/s/(m/s^2)",
    "bandwidth_hz": "Hz",
    "internal_rate_hz": "Hz",
    "latency_s": "s",
    "bias_instability_tau_s": "s",
}
_SENSED = {"gyro": "rad/s", "accel": "m/s^2"}
_TOP_UNITS = {"output_rate_hz": "Hz", "latitude_deg": "deg"}
#: Units shown but not converted (a temperature is not a difference: "300 K" must not read as 300 deg C).
_DISPLAY_ONLY = {
    "temperature_c": "deg C",
    "temperature_ref_c": "deg C",
    "temperature_rate_c_per_s": "deg C/s",
}
#: Fields whose name carries its unit: ``<stem>_<other unit>`` is accepted as well.
_STEMS = {
    "scale_factor_ppm": "scale_factor",
    "temp_scale_ppm_per_k": "temp_scale",
    "misalignment_sigma_deg": "misalignment_sigma",
    "bandwidth_hz": "bandwidth",
    "internal_rate_hz": "internal_rate",
    "latency_s": "latency",
    "bias_instability_tau_s": "bias_instability_tau",
    "output_rate_hz": "output_rate",
    "latitude_deg": "latitude",
}
#: Fields (fractions, small angles) where an angle unit is read as its value in radians.
_ANGLE_AS_FRACTION = ("cross_axis", "cross_axis_sigma")


def si_unit(field_name: str, sensor: str | None) -> str:
    """The SI unit of a config field (``sensor`` = ``gyro``/``accel``, None for a top-level key)."""
    if sensor is None:
        return _TOP_UNITS.get(field_name, "")
    return _FIELD_UNITS.get(field_name, "").format(u=_SENSED[sensor])


def _convert_number(v: Any, unit: str, field_name: str, sensor: str | None, key: str) -> float:
    target = si_unit(field_name, sensor)
    if not target:
        raise ConfigError(key, f"takes no unit, got {unit!r}")
    try:
        f, d = parse_unit(unit)
    except ValueError as exc:
        raise ConfigError(key, str(exc)) from None
    f0, d0 = parse_unit(target)
    if field_name in _ANGLE_AS_FRACTION and d == _ANGLE:
        d = _ONE
    if d != d0:
        raise ConfigError(key, f"unit {unit!r} does not fit this term (its SI unit is {target})")
    return finite_float(v, key) * f / f0


def _value_with_unit(v: Any, key_unit: str | None, field_name: str, sensor: str | None, key: str) -> Any:
    """``v`` (a number, a "number unit" string, or a list of them) in the field's SI unit."""
    if isinstance(v, list | tuple):
        return [_value_with_unit(x, key_unit, field_name, sensor, key) for x in v]
    if isinstance(v, str):
        if v.strip().lower() == "none":
            return v
        m = _VALUE_RE.match(v)
        if not m:
            raise ConfigError(
                key, f"expected a number or 'number unit' (e.g. '0.005 deg/s/sqrt(Hz)'), got {v!r}"
            )
        if key_unit is not None:
            raise ConfigError(key, f"unit given in both the key and the value {v!r}")
        if not m.group(2):
            return float(m.group(1))
        return _convert_number(float(m.group(1)), m.group(2), field_name, sensor, key)
    if key_unit is not None and not isinstance(v, bool):
        return _convert_number(v, key_unit, field_name, sensor, key)
    return v


def _split_unit_key(k: str, names: Sequence[str]) -> tuple[str, str] | None:
    """``(field, unit)`` of a key ``<field>_<unit suffix>`` (longest field or stem first), else None."""
    best = None
    for name in names:
        for prefix in (name, _STEMS.get(name)):
            if prefix and k.startswith(prefix + "_") and (best is None or len(prefix) > len(best[2])):
                best = (name, k[len(prefix) + 1 :], prefix)
    if best is None:
        return None
    return best[0], unit_from_key_suffix(best[1])


def si_table(table: Mapping[str, Any], names: Sequence[str], sensor: str | None, path: str) -> dict[str, Any]:
    """``table`` with datasheet units converted to SI and unit-suffixed keys renamed to the field.

    Keys not a field and not ``<field>_<unit>`` are kept as they are (the caller names them as
    unknown). Two keys of one field (``noise_density`` and ``noise_density_deg_s_sqrt_hz``) are an
    error.
    """
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{path}.{k}"
        if k in names:
            name, unit = k, None
        else:
            split = _split_unit_key(k, names)
            if split is None or not si_unit(split[0], sensor):
                out[k] = v
                continue
            name, unit = split
        if name in out:
            raise ConfigError(key, f"{path}.{name} is given twice (with and without a unit in the key)")
        out[name] = _value_with_unit(v, unit, name, sensor, key) if si_unit(name, sensor) else v
    return out


def _check_table(table: Any, allowed: Sequence[str] | None, path: str) -> Mapping[str, Any]:
    if not isinstance(table, Mapping):
        raise ConfigError(path, f"expected a table, got {type(table).__name__}")
    for k in table if allowed is not None else ():
        if k not in allowed:
            raise ConfigError(
                f"{path}.{k}",
                f"unknown key or unit (allowed: {', '.join(sorted(allowed))}; a unit may follow as "
                "in noise_density_deg_s_sqrt_hz)",
            )
    return table


def _sensor_overrides(base: SensorModel, table: Any, path: str, sensor: str) -> SensorModel:
    t = _check_table(
        si_table(_check_table(table, None, path), _SENSOR_KEYS, sensor, path), _SENSOR_KEYS, path
    )
    values: dict[str, Any] = {}
    for k, v in t.items():
        key = f"{path}.{k}"
        if k in _OPTIONAL_FIELDS and isinstance(v, str) and v.lower() == "none":
            v = None  # TOML has no null: "none" (or 0) disables the stage
        if k == "filter_order":
            if isinstance(v, bool) or not isinstance(v, int):
                raise ConfigError(key, f"expected an integer, got {type(v).__name__}")
        elif k == "bias_instability_tau_s":
            if not (isinstance(v, Sequence) and not isinstance(v, str) and len(v) == 2):
                raise ConfigError(key, "expected [tau_min, tau_max] in seconds")
        elif k in _MAT_FIELDS:
            v = mat3(v, key)
        elif k in ("bandwidth_hz", "latency_s", "internal_rate_hz"):
            if v is not None:
                v = finite_float(v, key)
        elif v is not None:
            v = vec3(v, key, nonnegative=k in NONNEGATIVE_VEC_FIELDS or k in ("range", "resolution"))
        values[k] = v
    try:
        return replace(base, **values)
    except ConfigError as e:
        raise ConfigError(f"{path}.{e.key}", e.problem) from None


def imu_model_from_config(table: Mapping[str, Any], key: str = "imu") -> ImuModel:
    """Build an :class:`ImuModel` from a config table: a preset plus overrides.

    Parameters
    ----------
    table : mapping
        ``{'preset': 'paper-3dm-e10a', 'output_rate_hz': 20, 'earth_rate': false,
        'latitude_deg': 36.06, 'gyro': {'noise_density': [nx, ny, nz] or n, ...}, 'accel': {...}}``.
        Every :class:`SensorModel` field may be overridden per sensor; per-axis fields take a number
        or three; ``range``/``resolution``/``bandwidth_hz`` take 0 or ``"none"`` to disable.
        Without ``preset`` the base is :data:`DEFAULT_PRESET`.
    key : str
        Dotted path of ``table`` in the whole config, used in error messages.

    Raises
    ------
    ConfigError
        Unknown preset or key (at any depth), wrong type, negative or non-finite value; the key
        names the dotted path, e.g. ``imu.gyro.noise_density``.
    """
    t = _check_table(si_table(_check_table(table, None, key), _TOP_KEYS, None, key), _TOP_KEYS, key)
    preset = t.get("preset", DEFAULT_PRESET)
    if not isinstance(preset, str):
        raise ConfigError(f"{key}.preset", f"expected a string, got {type(preset).__name__}")
    base = get_preset(preset, key=f"{key}.preset")
    gyro = _sensor_overrides(base.gyro, t["gyro"], f"{key}.gyro", "gyro") if "gyro" in t else base.gyro
    accel = _sensor_overrides(base.accel, t["accel"], f"{key}.accel", "accel") if "accel" in t else base.accel
    top: dict[str, Any] = {}
    numeric = _TOP_KEYS[2:3] + _TOP_KEYS[4:8]
    for k in numeric:
        if k in t:
            top[k] = finite_float(t[k], f"{key}.{k}")
    if "output_rate_hz" in top and top["output_rate_hz"] <= 0.0:
        raise ConfigError(f"{key}.output_rate_hz", f"must be > 0, got {top['output_rate_hz']}")
    if "earth_rate" in t:
        if not isinstance(t["earth_rate"], bool):
            got = type(t["earth_rate"]).__name__
            raise ConfigError(f"{key}.earth_rate", f"expected true/false, got {got}")
        top["earth_rate"] = t["earth_rate"]
    if "name" in t:
        if not isinstance(t["name"], str):
            raise ConfigError(f"{key}.name", f"expected a string, got {type(t['name']).__name__}")
        top["name"] = t["name"]
    try:
        model = replace(base, gyro=gyro, accel=accel, **top)
    except ConfigError as e:
        raise ConfigError(f"{key}.{e.key}", e.problem) from None
    check_plausible_model(model, key)
    changed = overridden_terms(base, model)
    if "name" not in t and changed:
        model = replace(model, name=f"{base.name}+overrides({','.join(changed)})")
    return model


#: Terms of a sensor bounded by the recording-values policy (a value of the sensed quantity, u).
_BOUNDED_TERMS = ("bias_instability", "turn_on_bias_sigma", "bias_mean")


def check_plausible_model(model: ImuModel, key: str = "imu") -> None:
    """Refuse a sensor whose errors exceed the range any MEMS sensor reads (the recording-values
    policy, :data:`testbench.core.validate.GYRO_LIMIT_RAD_S` / ``ACCEL_LIMIT_M_S2``): the white noise
    per output sample (``noise_density`` at the output rate), the bias terms, and the random walk
    over one second. ``noise_density = 1e300`` is a ConfigError (exit 2), not an overflow."""
    from testbench.core.validate import ACCEL_LIMIT_M_S2, GYRO_LIMIT_RAD_S

    for part, limit, unit in (("gyro", GYRO_LIMIT_RAD_S, "rad/s"), ("accel", ACCEL_LIMIT_M_S2, "m/s^2")):
        sensor = getattr(model, part)
        with np.errstate(over="ignore", invalid="ignore"):
            terms = {
                "noise_density": np.asarray(sensor.white_sigma(model.output_rate_hz), dtype=float),
                "random_walk": np.asarray(sensor.random_walk, dtype=float),
                **{t: np.asarray(getattr(sensor, t), dtype=float) for t in _BOUNDED_TERMS},
            }
        for term, v in terms.items():
            if not np.all(np.isfinite(v)) or float(np.max(np.abs(v))) > limit:
                raise ConfigError(
                    f"{key}.{part}.{term}",
                    f"gives {float(np.max(np.abs(v))):.3g} {unit} (per output sample or over 1 s), beyond "
                    f"any MEMS {part} range ({limit:g} {unit})",
                )


def overridden_terms(base: ImuModel, model: ImuModel) -> list[str]:
    """Dotted names of the terms in which ``model`` differs from ``base`` (``name`` not counted)."""
    out = [f.name for f in fields(ImuModel) if f.name not in ("name", "gyro", "accel")
           and getattr(base, f.name) != getattr(model, f.name)]  # fmt: skip
    for part in ("gyro", "accel"):
        a, b = getattr(base, part), getattr(model, part)
        out += [f"{part}.{f.name}" for f in fields(SensorModel) if getattr(a, f.name) != getattr(b, f.name)]
    return out


def _fmt_si(v: Any) -> str:
    if v is None:
        return "none"
    if isinstance(v, tuple) and v and isinstance(v[0], tuple):
        return "[" + "; ".join(_fmt_si(r) for r in v) + "]"
    if isinstance(v, tuple):
        return ", ".join(f"{x:.4g}" for x in v) if len(set(v)) > 1 or len(v) != 3 else f"{v[0]:.4g}"
    if isinstance(v, bool):
        return str(v).lower()
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def describe_si(model: ImuModel, *, only_set: bool = False) -> list[str]:
    """Every term of ``model`` in SI, one ``key = value unit`` line each (``info --presets``, reports).

    A per-axis value equal on all axes is printed once; otherwise ``x, y, z``; matrices row by row.
    ``only_set`` keeps the terms that differ from the ``ideal`` model's (the report's short form).
    """
    if only_set:
        full = describe_si(model)
        ideal = set(describe_si(ImuModel(output_rate_hz=model.output_rate_hz)))
        return [line for line in full if line not in ideal or line.startswith("output_rate_hz")]

    def unit(name: str, part: str | None) -> str:
        u = si_unit(name, part) or _DISPLAY_ONLY.get(name, "")
        return "(fraction)" if u == "1" else u

    lines = [f"{f.name} = {_fmt_si(getattr(model, f.name))} {unit(f.name, None)}".rstrip()
             for f in fields(ImuModel) if f.name not in ("name", "gyro", "accel")]  # fmt: skip
    for part in ("gyro", "accel"):
        sm = getattr(model, part)
        for f in fields(SensorModel):
            lines.append(f"{part}.{f.name} = {_fmt_si(getattr(sm, f.name))} {unit(f.name, part)}".rstrip())
    return lines


__all__ = [
    "DEFAULT_PRESET",
    "UNIT_SYMBOLS",
    "describe_si",
    "imu_model_from_config",
    "imu_si_summary",
    "overridden_terms",
    "parse_unit",
    "si_table",
    "si_unit",
    "unit_from_key_suffix",
]


def imu_si_summary(config_json: str | None) -> str | None:
    """One line of the non-zero IMU terms in SI of a run's ``config_json`` metadata (report), or None."""
    try:
        imu = json.loads(config_json or "").get("imu", {})
        return _imu_si_line(json.dumps(imu, sort_keys=True))
    except (ValueError, AttributeError, TypeError, ConfigError):
        return None


@functools.lru_cache(maxsize=64)
def _imu_si_line(imu_json: str) -> str:
    """:func:`imu_si_summary` of one ``[imu]`` table (its canonical JSON): a sweep scores many runs of
    one IMU, and building the model costs more than the rest of the summary."""
    model = imu_model_from_config(json.loads(imu_json))
    return "; ".join(describe_si(model, only_set=True)) + "; every other term at its default (zero / off)"
