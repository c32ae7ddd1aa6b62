"""Kalibr ``imu.yaml`` interop: load an IMU model from a Kalibr noise file, export any model to one.

The format (ethz-asl/kalibr wiki "IMU Noise Model"; sample ``working_directory/imu.yaml`` of the
Kalibr repository; parsed there by ``kalibr_common/ConfigReader.py`` ``ImuParameters``) is one flat
YAML mapping::

    accelerometer_noise_density: 1.86e-03   # m/s^2/sqrt(Hz)   white noise, continuous time
    accelerometer_random_walk:   4.33e-04   # m/s^3/sqrt(Hz)   bias random walk
    gyroscope_noise_density:     1.87e-04   # rad/s/sqrt(Hz)   white noise, continuous time
    gyroscope_random_walk:       2.66e-05   # rad/s^2/sqrt(Hz) bias random walk
    rostopic:                    /imu0      # the IMU's sensor_msgs/Imu topic
    update_rate:                 500.0      # Hz, for the discretisation of the values above

Mapping to :class:`~testbench.simulation.imu_model.SensorModel` (one Kalibr scalar <-> x, y, z alike)
-----------------------------------------------------------------------------------------------------
=================================  ===============================  ====================================
Kalibr key                         testbench field                  why the units agree
=================================  ===============================  ====================================
``gyroscope_noise_density``        ``gyro.noise_density``           both continuous-time white-noise
``accelerometer_noise_density``    ``accel.noise_density``          densities: Kalibr discretises
                                                                    ``sigma_d = sigma / sqrt(dt)``, ours
                                                                    ``sigma = N sqrt(f_out)`` -- equal.
``gyroscope_random_walk``          ``gyro.random_walk``             both are the *bias* random walk
``accelerometer_random_walk``      ``accel.random_walk``            (Brownian bias): Kalibr
                                                                    ``b_k = b_{k-1} + sigma_b sqrt(dt)
                                                                    w_k``, ours ``r_k = r_{k-1} + K
                                                                    sqrt(dt) w_k`` (see
                                                                    :mod:`~.imu_model`). rad/s^2/
                                                                    sqrt(Hz) = rad/s/sqrt(s) (IEEE 952
                                                                    rate random walk, ADEV ``K`` at
                                                                    tau = 3 s).
``update_rate``                    ``ImuModel.output_rate_hz``      Hz
``rostopic``                       (none)                           kept only in :class:`KalibrImu`
=================================  ===============================  ====================================

On **load** every other error term is zero (no bias instability, turn-on bias, scale factor,
cross-axis, g-sensitivity, range, quantisation, anti-alias filter, latency, temperature terms,
Earth rate): Kalibr's model has exactly white noise plus a random-walk bias per axis.

On **export** per-axis values become one scalar per sensor: the **max over axes** by default
(conservative: Kalibr's own advice is to inflate rather than understate the noise), or the RMS
over axes with ``reduce="rms"``. The file then carries ``# WARNING:`` comment lines when axes
differ, when terms Kalibr cannot represent are dropped (listed by name), and when a random walk
is zero (Kalibr's ``ImuParameters`` rejects ``*_random_walk <= 0`` and ``*_noise_density <= 0``;
we write the true 0 and leave the choice of a floor to the user).

Reader
------
:func:`parse_kalibr_yaml` reads any valid YAML with PyYAML's safe loader (Kalibr reads these files
with PyYAML too): block or flow style (``{gyroscope_noise_density: 1.0e-4, ...}``), comments,
quoting, anchors. It must be one flat mapping with unique keys (PyYAML would silently keep the last
of a repeated key; this loader refuses it). A nested table is rejected with a clear message
(Kalibr's *results* file ``imu-*.yaml`` nests the same keys under ``imu0:``; read the flat input
file instead). ``1e-3`` is accepted as a number (YAML 1.2) although YAML 1.1 reads it as a string;
the writer always emits a YAML-1.1-safe float (``1.0e-05``, never ``1e-05``).

Round trips
-----------
- Text: ``format_kalibr_yaml(parse_kalibr_yaml(t)) == t`` for every file this module writes (the
  leading comment block is kept in :attr:`KalibrImu.comments`).
- Model: ``imu_model_to_kalibr_yaml(load(imu_model_to_kalibr_yaml(m)))`` is the first export with
  the ``# WARNING`` lines about differing axes and dropped terms removed (the reloaded model no
  longer has them); it is identical whenever the export was lossless, and the second export is a
  fixed point (export -> load -> export gives identical text).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Literal

import yaml

from testbench.core.errors import ConfigError
from testbench.core.validate import is_number_text
from testbench.simulation.imu_model import ImuModel, SensorModel

Reduce = Literal["max", "rms"]

#: Kalibr's numeric keys, in the order this module writes them, with their units.
KALIBR_UNITS: dict[str, str] = {
    "accelerometer_noise_density": "m/s^2/sqrt(Hz)",
    "accelerometer_random_walk": "m/s^3/sqrt(Hz)",
    "gyroscope_noise_density": "rad/s/sqrt(Hz)",
    "gyroscope_random_walk": "rad/s^2/sqrt(Hz)",
    "update_rate": "Hz",
}
#: Every key Kalibr's ``ImuParameters`` reads from ``imu.yaml``.
KALIBR_KEYS: tuple[str, ...] = (*KALIBR_UNITS, "rostopic")

DEFAULT_ROSTOPIC = "/imu0"

_PLAIN_SAFE = re.compile(r"^[A-Za-z0-9_/.\-]+$")


class KalibrFormatError(ConfigError):
    """A Kalibr ``imu.yaml`` that this reader cannot use; ``key`` names the file (and line)."""


@dataclass(frozen=True)
class KalibrImu:
    """The content of one Kalibr ``imu.yaml`` (SI units, one scalar per sensor).

    Attributes
    ----------
    accelerometer_noise_density : float
        m/s^2/sqrt(Hz).
    accelerometer_random_walk : float
        m/s^3/sqrt(Hz) (bias random walk).
    gyroscope_noise_density : float
        rad/s/sqrt(Hz).
    gyroscope_random_walk : float
        rad/s^2/sqrt(Hz) (bias random walk).
    update_rate : float
        Hz.
    rostopic : str
        The IMU topic of the bag Kalibr reads.
    comments : tuple of str
        Leading comment lines (without the ``#`` and one following space), written back verbatim.
    extra : dict of str to str
        Other flat keys found in the file (Kalibr ignores them too), as raw text.
    """

    accelerometer_noise_density: float
    accelerometer_random_walk: float
    gyroscope_noise_density: float
    gyroscope_random_walk: float
    update_rate: float
    rostopic: str = DEFAULT_ROSTOPIC
    comments: tuple[str, ...] = ()
    extra: dict[str, str] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for key in KALIBR_UNITS:
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise KalibrFormatError(key, f"expected a number, got {type(v).__name__}")
            v = float(v)
            if not math.isfinite(v) or v < 0.0:
                raise KalibrFormatError(key, f"must be a finite number >= 0, got {v!r}")
            object.__setattr__(self, key, v)
        if self.update_rate <= 0.0:
            raise KalibrFormatError("update_rate", f"must be > 0, got {self.update_rate!r}")
        if not isinstance(self.rostopic, str) or not self.rostopic or "\n" in self.rostopic:
            raise KalibrFormatError("rostopic", f"expected a one-line string, got {self.rostopic!r}")
        object.__setattr__(self, "comments", tuple(self.comments))


# --------------------------------------------------------------------------------------------------
# Text <-> KalibrImu
# --------------------------------------------------------------------------------------------------


class _DuplicateKey(Exception):
    def __init__(self, line: int, key: object) -> None:
        super().__init__(line, key)
        self.line, self.key = line, key


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader that refuses a repeated key (YAML says keys are unique; PyYAML keeps the last)."""


def _unique_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise _DuplicateKey(key_node.start_mark.line + 1, key)
        seen.add(key)
    return loader.construct_mapping(node, deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def _leading_comments(text: str) -> list[str]:
    """The comment lines before the first content line (without ``#`` and one following space)."""
    out = []
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped or stripped == "---":
            continue
        if not stripped.startswith("#"):
            break
        c = stripped[1:]
        out.append(c[1:] if c.startswith(" ") else c)
    return out


def _scalar_texts(text: str) -> dict[str, str]:
    """The source text of each top-level scalar value (``1_0`` as written, before YAML resolves it)."""
    try:
        node = yaml.compose(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except yaml.YAMLError:
        return {}
    if not isinstance(node, yaml.MappingNode):
        return {}
    return {
        str(k.value): str(v.value)
        for k, v in node.value
        if isinstance(k, yaml.ScalarNode) and isinstance(v, yaml.ScalarNode)
    }


def parse_kalibr_yaml(text: str, source: str = "imu.yaml") -> KalibrImu:
    """Parse the text of a Kalibr ``imu.yaml`` (PyYAML, any valid YAML: block or flow style).

    Parameters
    ----------
    text : str
        File content.
    source : str
        Name used in error messages (``KalibrFormatError.key`` is ``source:line`` or the key).

    Returns
    -------
    KalibrImu

    Raises
    ------
    KalibrFormatError
        Invalid YAML, a document that is not one mapping, missing or duplicate key, a value that is
        not a finite number >= 0, a nested table (Kalibr's results file ``imu-*.yaml`` nests the
        keys under ``imu0:``; read the flat input file instead).
    """
    try:
        doc = yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except _DuplicateKey as e:
        raise KalibrFormatError(f"{source}:{e.line}", f"duplicate key {e.key!r}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"{source}:{mark.line + 1}" if mark is not None else source
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise KalibrFormatError(where, f"not valid YAML: {problem}") from None
    if not isinstance(doc, dict):
        raise KalibrFormatError(source, f"expected a mapping of Kalibr keys, got {type(doc).__name__}")
    for key, v in doc.items():
        if isinstance(v, dict):
            raise KalibrFormatError(
                f"{source}: {key}",
                "nested YAML is not supported: this reads Kalibr's flat imu.yaml (the calibration "
                "results file imu-*.yaml nests the same keys under 'imu0:')",
            )
        if isinstance(v, list):
            raise KalibrFormatError(f"{source}: {key}", f"unsupported YAML value {v!r} (flat scalars only)")
    missing = [k for k in KALIBR_KEYS if k not in doc]
    if missing:
        raise KalibrFormatError(source, f"missing key(s): {', '.join(missing)}")
    nums: dict[str, float] = {}
    texts = _scalar_texts(text)
    for key in KALIBR_UNITS:
        raw = doc[key]
        # YAML 1.1 (PyYAML) reads 1e-3 (no mantissa dot) as a string: accept it as YAML 1.2 does; its
        # resolver (and float()) also read 1_0 as 10: the scalar's own text must be a strict number
        written = texts.get(key, str(raw))
        if isinstance(raw, bool) or not isinstance(raw, int | float | str) or not is_number_text(written):
            v = math.nan
        else:
            v = float(written)
        if not math.isfinite(v):
            raise KalibrFormatError(f"{source}: {key}", f"expected a number (finite), got {raw!r}")
        if v < 0.0:
            raise KalibrFormatError(f"{source}: {key}", f"must be a finite number >= 0, got {raw!r}")
        nums[key] = v
    topic = doc["rostopic"]
    extra = {str(k): str(v) for k, v in doc.items() if k not in KALIBR_KEYS}
    try:
        return KalibrImu(**nums, rostopic=str(topic), comments=tuple(_leading_comments(text)), extra=extra)
    except KalibrFormatError as e:
        raise KalibrFormatError(f"{source}: {e.key}", e.problem) from None


def yaml_float(x: float) -> str:
    """Shortest exact text of ``x`` that YAML 1.1 (PyYAML, hence Kalibr) also reads as a float.

    Python's ``repr`` round-trips exactly; YAML 1.1 additionally needs a ``.`` in the mantissa
    (``1e-05`` would load as a *string* in PyYAML), so ``1e-05`` becomes ``1.0e-05``.
    """
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"not a finite number: {x!r}")
    s = repr(x)
    if "e" in s:
        mant, exp = s.split("e")
        if "." not in mant:
            mant += ".0"
        if exp[0] not in "+-":
            exp = "+" + exp
        s = f"{mant}e{exp}"
    return s


def format_kalibr_yaml(k: KalibrImu) -> str:
    """The ``imu.yaml`` text of ``k``: its comment lines, then the six keys with unit comments.

    Key order follows Kalibr's sample file (accelerometer, gyroscope, rostopic, update_rate);
    floats are written exactly (:func:`yaml_float`); ``extra`` keys are not written.
    """
    lines = [f"# {c}" if c else "#" for c in k.comments]
    width = max(len(key) for key in KALIBR_KEYS) + 1
    vals: list[tuple[str, str, str]] = []
    for key in ("accelerometer_noise_density", "accelerometer_random_walk"):
        vals.append((key, yaml_float(getattr(k, key)), KALIBR_UNITS[key]))
    for key in ("gyroscope_noise_density", "gyroscope_random_walk"):
        vals.append((key, yaml_float(getattr(k, key)), KALIBR_UNITS[key]))
    topic = k.rostopic if _PLAIN_SAFE.match(k.rostopic) else "'" + k.rostopic.replace("'", "''") + "'"
    vals.append(("rostopic", topic, "IMU topic"))
    vals.append(("update_rate", yaml_float(k.update_rate), "Hz (for discretization of the values above)"))
    vwidth = max(len(v) for _, v, _ in vals)
    for key, v, unit in vals:
        lines.append(f"{(key + ':').ljust(width)} {v.ljust(vwidth)}  # {unit}")
    return "\n".join(lines) + "\n"


def read_kalibr_yaml(path: str | os.PathLike[str]) -> KalibrImu:
    """Read and parse a Kalibr ``imu.yaml`` file (:class:`KalibrFormatError` naming the file)."""
    from testbench.core.errors import TestbenchError
    from testbench.core.outputs import read_bounded

    p = Path(path)
    try:  # a regular file of at most MAX_YAML_BYTES (a device, a FIFO, a huge scalar: refused unread)
        text = read_bounded(p, MAX_YAML_BYTES, what="Kalibr imu.yaml").decode("utf-8")
    except UnicodeDecodeError as exc:
        raise KalibrFormatError(str(p), f"cannot read Kalibr imu.yaml: {exc}") from None
    except TestbenchError as exc:
        raise KalibrFormatError(str(p), str(exc)) from None
    return parse_kalibr_yaml(text, source=p.name)


#: Largest Kalibr imu.yaml read (a real one is under 1 KiB; YAML parsing is slow on big scalars).
MAX_YAML_BYTES = 1 << 20


def write_kalibr_yaml(k: KalibrImu, path: str | os.PathLike[str]) -> Path:
    """Write ``k`` to ``path`` atomically (temporary file in the same directory + ``os.replace``)."""
    p = Path(path)
    text = format_kalibr_yaml(k)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent or ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


# --------------------------------------------------------------------------------------------------
# KalibrImu <-> ImuModel
# --------------------------------------------------------------------------------------------------


def imu_model_from_kalibr(k: KalibrImu, name: str = "kalibr") -> ImuModel:
    """The :class:`ImuModel` of a Kalibr noise file: white noise + bias random walk, nothing else.

    Every other term is zero / disabled (see the module docstring); ``output_rate_hz`` is
    ``update_rate`` (to simulate it, the physics rate must be a multiple of it).
    """
    gyro = SensorModel(noise_density=k.gyroscope_noise_density, random_walk=k.gyroscope_random_walk)
    accel = SensorModel(noise_density=k.accelerometer_noise_density, random_walk=k.accelerometer_random_walk)
    return ImuModel(name=name, gyro=gyro, accel=accel, output_rate_hz=k.update_rate)


def kalibr_imu_table(k: KalibrImu, name: str = "kalibr") -> dict[str, Any]:
    """The config ``[imu]`` table equivalent to :func:`imu_model_from_kalibr` (the ``ideal`` preset
    plus overrides), so that a run built from a Kalibr file records a re-creatable config."""
    return {
        "preset": "ideal",
        "name": name,
        "output_rate_hz": k.update_rate,
        "gyro": {"noise_density": k.gyroscope_noise_density, "random_walk": k.gyroscope_random_walk},
        "accel": {
            "noise_density": k.accelerometer_noise_density,
            "random_walk": k.accelerometer_random_walk,
        },
    }


def load_kalibr(path: str | os.PathLike[str], name: str | None = None) -> ImuModel:
    """Read a Kalibr ``imu.yaml`` into an :class:`ImuModel` (name defaults to ``kalibr-<file stem>``)."""
    return imu_model_from_kalibr(read_kalibr_yaml(path), name or f"kalibr-{Path(path).stem}")


def _reduce(v: Sequence[float], how: Reduce) -> float:
    if how == "max":
        return float(max(v))
    if how == "rms":
        return math.sqrt(sum(x * x for x in v) / len(v))
    raise ValueError(f"reduce must be 'max' or 'rms', got {how!r}")


def _dropped_terms(m: SensorModel) -> list[str]:
    """Non-default fields of ``m`` that Kalibr's noise model cannot represent."""
    ref = SensorModel()
    out = []
    for f in fields(SensorModel):
        n = f.name
        if n in ("noise_density", "random_walk", "bias_instability_tau_s", "filter_order"):
            continue  # kept; or meaningless without bias_instability / bandwidth_hz
        if getattr(m, n) != getattr(ref, n):
            out.append(n)
    return out


def kalibr_from_imu_model(
    model: ImuModel, *, reduce: Reduce = "max", rostopic: str = DEFAULT_ROSTOPIC
) -> KalibrImu:
    """Kalibr noise parameters of ``model``, with the export's warnings as comment lines.

    Parameters
    ----------
    model : ImuModel
        Any model (a preset, a config's effective model, a loaded Kalibr file).
    reduce : {"max", "rms"}
        How per-axis values become Kalibr's one scalar per sensor: the max over axes (default,
        conservative) or the root mean square over axes.
    rostopic : str
        Topic written to the file.
    """
    if reduce not in ("max", "rms"):
        raise ValueError(f"reduce must be 'max' or 'rms', got {reduce!r}")
    comments = [
        f"Kalibr IMU noise model (imu.yaml) of testbench IMU model '{model.name}'.",
        f"Per-axis values -> one scalar per sensor: {'max' if reduce == 'max' else 'RMS'} over x, y, z.",
    ]
    values: dict[str, float] = {}
    zero_terms = []
    for part, prefix in (("accel", "accelerometer"), ("gyro", "gyroscope")):
        sensor: SensorModel = getattr(model, part)
        for fname, kname in (("noise_density", "noise_density"), ("random_walk", "random_walk")):
            v = getattr(sensor, fname)
            values[f"{prefix}_{kname}"] = _reduce(v, reduce)
            if len(set(v)) > 1:
                axes = ", ".join(f"{a} {x:.4g}" for a, x in zip("xyz", v, strict=True))
                comments.append(f"WARNING: {part} {fname} differs between axes ({axes}); written: {reduce}.")
        dropped = _dropped_terms(sensor)
        if dropped:
            comments.append(f"WARNING: {part} terms dropped (not in Kalibr's model): {', '.join(dropped)}.")
        for kname in ("noise_density", "random_walk"):
            if values[f"{prefix}_{kname}"] == 0.0:
                zero_terms.append(f"{prefix}_{kname}")
    if model.earth_rate:
        comments.append("WARNING: Earth rate dropped (not in Kalibr's model).")
    if zero_terms:
        comments.append(
            f"WARNING: {', '.join(zero_terms)} = 0: Kalibr rejects values <= 0; set a floor before use."
        )
    return KalibrImu(**values, update_rate=model.output_rate_hz, rostopic=rostopic, comments=tuple(comments))


def imu_model_to_kalibr_yaml(
    model: ImuModel, *, reduce: Reduce = "max", rostopic: str = DEFAULT_ROSTOPIC
) -> str:
    """``imu.yaml`` text of ``model`` (:func:`kalibr_from_imu_model` + :func:`format_kalibr_yaml`)."""
    return format_kalibr_yaml(kalibr_from_imu_model(model, reduce=reduce, rostopic=rostopic))


def export_kalibr(
    model: ImuModel,
    path: str | os.PathLike[str],
    *,
    reduce: Reduce = "max",
    rostopic: str = DEFAULT_ROSTOPIC,
) -> Path:
    """Write ``model`` as a Kalibr ``imu.yaml`` to ``path`` (atomic); returns the path."""
    return write_kalibr_yaml(kalibr_from_imu_model(model, reduce=reduce, rostopic=rostopic), path)


__all__ = [
    "DEFAULT_ROSTOPIC",
    "KALIBR_KEYS",
    "KALIBR_UNITS",
    "KalibrFormatError",
    "KalibrImu",
    "export_kalibr",
    "format_kalibr_yaml",
    "imu_model_from_kalibr",
    "imu_model_to_kalibr_yaml",
    "kalibr_from_imu_model",
    "kalibr_imu_table",
    "load_kalibr",
    "parse_kalibr_yaml",
    "read_kalibr_yaml",
    "write_kalibr_yaml",
    "yaml_float",
]
