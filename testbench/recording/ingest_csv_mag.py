"""Magnetometer columns of a CSV recording (issue 26), for :mod:`testbench.recording.ingest_csv`.

Columns are found by header name like the gyro's -- ``mx``/``my``/``mz``, ``mag_x``, ``magx``,
``magnetometer_x``, ``magnetic_field.x`` / ``field.magnetic_field.x`` (``rostopic echo -p`` of a
``sensor_msgs/MagneticField``), ``compass_x``, x-io's ``Magnetometer X (uT)`` -- or by
``--columns mx=NAME|INDEX`` (roles ``mx``, ``my``, ``mz``; a file without a header has them only so).
All three or none: two of them alone are refused naming the missing one.

Units (:data:`MAG_UNITS`): ``uT`` | ``gauss`` | ``nT`` | ``T`` | ``mG``, from ``--units mag=UNIT`` (or
per column ``mx=UNIT``) or the header (``Magnetometer X (uT)``, ``mag_x [gauss]``, ``mx_nt``,
``magnetic_field.x`` with ``--units``: ROS' ``MagneticField`` is in tesla, but a CSV of it says so
nowhere). **A magnetometer column without a unit is refused** (one line naming the column, exit
2): unlike gyro and accelerometer there is no safe default (uT and gauss differ by 100, T and nT by
1e9, and every one of them is common). The rules of the gyro's units hold too: a bracketed unit this
reader does not know, different units in the group, or a unit on some columns only, is refused.

Plausibility (:func:`check_plausible_field`): the median ``|B|`` must lie in
:data:`FIELD_RANGE_UT` (5 .. 500 uT: the Earth's field is 25 .. 65 uT at the surface, the margin for
hard iron and a steel desk); outside it the unit is named as the likely mistake, with the units that
would put the field in range. NaN or empty cells are refused like the gyro's (line and column named:
:func:`testbench.recording.ingest_csv.parse_column`). A saturated axis -- its extreme value held on
many more samples than the column holds any value (a slower magnetometer repeats its samples on the
IMU's rows; :func:`saturated_axes`) -- is not refused but flagged in the ingest report
(``details["mag_saturated"]``, a note), and ``testbench magcal`` leaves those samples out.

``CsvOptions.mag = False`` (``--mag none``) ignores the magnetometer columns (none read, no unit
needed). The values reach :class:`~testbench.recording.ingest.RawImu` ``mag`` in tesla, in the
file's body axes (``--body`` converts them with the gyro's).
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from testbench.recording.ingest import CsvOptions, IngestError, IngestReport

MAG_ROLES = ("mx", "my", "mz")
#: Tesla per unit of each magnetometer unit a CSV may give.
MAG_UNITS = {"uT": 1e-6, "gauss": 1e-4, "nT": 1e-9, "T": 1.0, "mG": 1e-7}
#: Median field magnitude accepted (uT): the Earth's 25 .. 65 uT with margin for hard iron.
FIELD_RANGE_UT = (5.0, 500.0)
#: An axis's extreme held on more samples than this many times the column's typical hold (and at
#: least :data:`SATURATION_MIN_SAMPLES`) is flagged saturated.
SATURATION_HOLD_FACTOR = 5
SATURATION_MIN_SAMPLES = 10

#: Unit groups and roles ``--units`` knows (a key outside them is refused, never ignored).
KNOWN_UNIT_KEYS = ("gyro", "accel", "time", "mag", "gx", "gy", "gz", "ax", "ay", "az", "mx", "my", "mz")

_PREFIXES = ("m", "m_", "mag_", "mag", "magnetometer_", "magnetic_field_", "magneticfield_", "compass_")
_NAME = re.compile(r"^(?:" + "|".join(re.escape(p) for p in _PREFIXES) + r")([xyz])$")
_SUFFIX = re.compile(r"_(ut|nt|t|gauss|g|mg|mgauss|tesla|microtesla|nanotesla|milligauss)$")
_HEADER_UNITS = (  # (pattern on the lower-cased header text, unit); the first that matches
    (r"(\[|\(|_|\b)(ut|µt|μt|microtesla)(\]|\)|$)", "uT"),
    (r"(\[|\(|_|\b)(nt|nanotesla)(\]|\)|$)", "nT"),
    (r"(\[|\(|_|\b)(mg|mgauss|milligauss)(\]|\)|$)", "mG"),
    (r"(\[|\(|_|\b)(g|gauss)(\]|\)|$)", "gauss"),
    (r"(\[|\(|_|\b)(t|tesla)(\]|\)|$)", "T"),
)


def _key(name: str) -> str:
    """A header name as a key (as the gyro's: lower case, brackets dropped, ``.`` -> ``_``, the
    ``field.`` prefix of ``rostopic echo -p`` dropped) without a magnetic unit suffix."""
    s = re.sub(r"[\[(].*?[\])]", "", name.strip().lower())
    s = re.sub(r"[^a-z0-9%]+", "_", s).strip("_").removeprefix("field_").removeprefix("%")
    return _SUFFIX.sub("", s)


def header_unit(text: str) -> str | None:
    """The magnetometer unit a header name states (``Magnetometer X (uT)`` -> ``uT``), if any."""
    t = text.strip().lower()
    return next((unit for pattern, unit in _HEADER_UNITS if re.search(pattern, t)), None)


def _bracketed(name: str) -> str | None:
    m = re.search(r"[\[(]\s*([^\])]*?)\s*[\])]", name)
    return m.group(1) if m else None


@dataclass
class MagColumns:
    """The magnetometer columns of a CSV: role -> column index, their unit, and the options the
    gyro/accel reader gets (``columns`` without the magnetometer roles)."""

    opts: CsvOptions
    mapping: dict[str, int] = field(default_factory=dict)
    unit: str | None = None

    @property
    def roles(self) -> list[str]:
        return list(self.mapping)


def mag_columns(path: Path, header: list[str], has_header: bool, opts: CsvOptions) -> MagColumns:
    """Find the magnetometer columns and their unit (module docstring); ``opts`` without them.

    Raises
    ------
    IngestError
        An unknown ``--units`` key, two columns read as one role, one or two of the three columns
        alone, a magnetometer column without a unit or with one this reader does not know.
    """
    from testbench.recording.ingest_csv import shown, shown_header

    for key in opts.units:
        if key not in KNOWN_UNIT_KEYS:
            raise IngestError(f"--units: unknown group or role {key!r} (known: {', '.join(KNOWN_UNIT_KEYS)})")
    rest = {r: v for r, v in opts.columns.items() if r not in MAG_ROLES}
    given = {r: v for r, v in opts.columns.items() if r in MAG_ROLES}
    gyro_opts = dataclasses.replace(opts, columns=rest)
    if not opts.mag:
        return MagColumns(gyro_opts)
    mapping: dict[str, int] = {}
    for role, value in given.items():
        if value.isdigit() and int(value) < len(header):
            mapping[role] = int(value)
        elif value in header and header.count(value) == 1:
            mapping[role] = header.index(value)
        else:
            raise IngestError(f"--columns {role}={value}: no such column (header: {shown_header(header)})")
    if has_header:
        keys = [_key(h) for h in header]
        for role in MAG_ROLES:
            if role in mapping:
                continue
            hits = [
                i
                for i, k in enumerate(keys)
                if (m := _NAME.match(k)) and m.group(1) == role[1] and i not in mapping.values()
            ]
            if len(hits) > 1:
                names = " and ".join(shown(header[i]) for i in hits[:2])
                raise IngestError(
                    f"{path}: columns {names} both read as {role}; choose one with --columns {role}=NAME"
                )
            if hits:
                mapping[role] = hits[0]
    if not mapping:
        return MagColumns(gyro_opts)
    missing = [r for r in MAG_ROLES if r not in mapping]
    if missing:
        have = ", ".join(header[mapping[r]] for r in MAG_ROLES if r in mapping)
        raise IngestError(
            f"{path}: magnetometer column(s) {shown(have)} but none for {missing[0]}; name it with "
            f"--columns {missing[0]}=NAME, or --mag none to ignore the magnetometer"
        )
    mapping = {r: mapping[r] for r in MAG_ROLES}
    return MagColumns(gyro_opts, mapping, _unit(path, opts, header, mapping))


def _unit(path: Path, opts: CsvOptions, header: list[str], mapping: dict[str, int]) -> str:
    from testbench.recording.ingest_csv import shown

    known = ", ".join(MAG_UNITS)
    given = {opts.units[k] for k in ("mag", *MAG_ROLES) if k in opts.units}
    if len(given) > 1:
        raise IngestError(f"--units: the magnetometer columns need one unit, got {', '.join(sorted(given))}")
    if given:
        unit = given.pop()
        if unit not in MAG_UNITS:
            raise IngestError(f"--units mag={unit}: expected one of {known}")
        return unit
    stated = {r: header_unit(header[i]) for r, i in mapping.items()}
    for r, i in mapping.items():
        text = _bracketed(header[i])
        if text is not None and stated[r] is None:
            raise IngestError(
                f"{path}: column {shown(header[i])} ({r}): unknown unit {shown(text)} "
                f"(known for mag: {known}); or give --units mag=UNIT"
            )
    found = set(stated.values()) - {None}
    if len(found) > 1:
        raise IngestError(
            f"{path}: the magnetometer columns state different units ({', '.join(sorted(map(str, found)))}); "
            "one unit for the three: give --units mag=UNIT"
        )
    bare = [r for r in MAG_ROLES if stated[r] is None]
    if bare:
        name = header[mapping[bare[0]]]
        why = "a unit on another magnetometer column says nothing about it" if found else "no default"
        raise IngestError(
            f"{path}: column {shown(name)} ({bare[0]}) is a magnetometer column without a unit ({why}: "
            f"uT and gauss differ by 100); give --units mag={'|'.join(MAG_UNITS)} or --mag none"
        )
    return str(found.pop())


def mag_values(
    path: Path, columns: list[NDArray[np.float64]], mag: MagColumns, header: list[str], report: IngestReport
) -> NDArray[np.float64] | None:
    """The (N, 3) field in tesla from the three parsed columns, checked (:func:`check_plausible_field`)
    and its saturated axes flagged in ``report`` (:func:`saturated_axes`); None without columns."""
    if not mag.mapping:
        return None
    assert mag.unit is not None
    raw = np.column_stack(columns)
    names = [header[mag.mapping[r]] for r in MAG_ROLES]
    check_plausible_field(path, raw, mag.unit, names)
    note_mag(report, mag, header, saturated_axes(raw))
    return raw * MAG_UNITS[mag.unit]


def note_mag(
    report: IngestReport, mag: MagColumns, header: list[str], saturated: dict[int, tuple[float, int]]
) -> None:
    """The ingest report's magnetometer unit and columns, and its ``saturated`` axes flagged (a note)."""
    assert mag.unit is not None
    names = [header[mag.mapping[r]] for r in MAG_ROLES]
    report.details["units"]["mag"] = mag.unit
    report.details["mapping"].update({r: header[i] for r, i in mag.mapping.items()})
    scale = MAG_UNITS[mag.unit]
    if saturated:
        report.details["mag_saturated"] = {
            MAG_ROLES[a]: {"value_T": v * scale, "samples": n} for a, (v, n) in saturated.items()
        }
        what = ", ".join(f"{names[a]} at {v:g} {mag.unit} on {n} samples" for a, (v, n) in saturated.items())
        report.notes.append(f"magnetometer saturated (flagged; testbench magcal leaves them out): {what}")


def check_plausible_field(path: Path, raw: NDArray[np.float64], unit: str, names: list[str]) -> None:
    """Refuse a median ``|B|`` outside :data:`FIELD_RANGE_UT` read in ``unit``, naming the unit."""
    field_in_range(path, float(np.median(np.linalg.norm(raw, axis=1))), unit, names)


def field_in_range(path: Path, med: float, unit: str, names: list[str]) -> None:
    """Refuse a median ``|B|`` ``med`` (read in ``unit``) outside :data:`FIELD_RANGE_UT`."""
    from testbench.recording.ingest_csv import shown

    lo, hi = FIELD_RANGE_UT
    med_ut = med * MAG_UNITS[unit] / 1e-6
    if lo <= med_ut <= hi:
        return
    fits = [u for u, s in MAG_UNITS.items() if u != unit and 25.0 <= med * s / 1e-6 <= 65.0]  # the Earth's
    fits = fits or [u for u, s in MAG_UNITS.items() if u != unit and lo <= med * s / 1e-6 <= hi]
    hint = f"; {' or '.join(fits)}? give --units mag=UNIT" if fits else "; a wrong unit or a broken sensor"
    raise IngestError(
        f"{path}: columns {shown(', '.join(names), quote=False)}: median |B| = {med:.4g} {unit} "
        f"= {med_ut:.4g} uT, outside the {lo:g} .. {hi:g} uT of a magnetometer on Earth "
        f"(25 .. 65 uT, with margin for hard iron): the unit {unit} is likely wrong{hint}"
    )


def saturated_axes(raw: NDArray[np.float64]) -> dict[int, tuple[float, int]]:
    """Axes whose maximum or minimum is held on many samples: axis -> (value, samples).

    A magnetometer slower than the IMU repeats each of its samples on several rows, so a value held
    on a few rows is normal; its extreme held on more than :data:`SATURATION_HOLD_FACTOR` times the
    column's median run of equal values (and at least :data:`SATURATION_MIN_SAMPLES`) is a clipped
    plateau: the field beyond the sensor's range.
    """
    out: dict[int, tuple[float, int]] = {}
    for a in range(raw.shape[1]):
        col = raw[:, a]
        if len(col) < 2:
            continue
        change = np.flatnonzero(np.diff(col) != 0)
        runs = np.diff(np.concatenate([[0], change + 1, [len(col)]]))
        hold = float(np.median(runs))
        for value in (float(col.max()), float(col.min())):
            count = int(np.count_nonzero(col == value))
            if count >= max(SATURATION_MIN_SAMPLES, SATURATION_HOLD_FACTOR * hold):
                out[a] = (value, count)
                break
    return out
