"""Users' own attitude estimators on the bench: Python callables, installed entry points, programs.

An experiment names a user's estimator like one of ours (``experiments/README.md``)::

    [estimators.mine]
    filter = "my_package.my_module:make_filter"   # any importable callable ("module:attribute")
    gyro = "raw"                                  # or a denoiser's name, as for ours
    options = { gain = 0.1 }                      # keyword arguments of the callable
    body_frame = "flu"                            # optional: the object's conventions (below)

    [estimators.fw]
    filter = "program"                            # an external program (software in the loop)
    command = ["./build/my_ahrs", "--gain", "0.1"]
    protocol = "binary"                           # or "text" (docs/program_protocol.md)

``filter = "NAME"`` where NAME is an entry point of group :data:`ENTRY_POINT_GROUP`
(``testbench.estimators``) of an installed distribution loads that callable; the shipped filter
kinds (``cf``, ``acf``, ``onboard``, the peers) take precedence over entry points of the same name.

The object contract
-------------------
The callable is called once per run (a fresh object for every run, replica and sweep point) with
``options`` as keyword arguments, plus ``gravity=<the experiment's gravity>`` when its signature
has a ``gravity`` parameter that ``options`` does not set. The object must have
``run(gyro, accel, dt)``:

- ``gyro`` (N, 3) rad/s and ``accel`` (N, 3) m/s^2 (the specific force: +g up at rest), float64,
  in the object's body frame, **read-only** (a filter that writes into its input fails);
- ``dt``: a float (s), or an (N,) float64 array of sample intervals for a recording with uneven
  time stamps (``testbench process``);
- returns an (N, 4) real floating array of unit quaternions, or an object whose ``quaternion`` is
  one. Optional attributes of that object are carried to the MCAP's ``/filter/<name>/state``:
  ``bias`` (N, 3) rad/s in the object's body frame (else zeros, as for the peers without one),
  ``kp`` (N,), ``alpha`` (N,), ``motion_class`` (N,) int (else 0, 0 and -1).

The bench calls ``run`` on **consecutive chunks** of one recording (2,048 samples each), so the
object must carry its state from one call to the next, as every estimator of ``filters`` does
(``update(gyro, accel, dt)`` per sample is not used by the bench). This is checked before a run
starts: a fresh object run on 96 samples of a synthetic rotating recording in one call and in two
calls must agree within :data:`CHUNK_TOLERANCE` rad (else: one line, exit 2).

Conventions: each of ``body_frame`` (``rfu`` alias ``ours``, ``flu``, ``frd``), ``nav_frame``
(``enu``, ``ned``), ``quaternion_order`` (``wxyz``, ``xyzw``) and ``quaternion_maps``
(``body_to_nav``, ``nav_to_body``) is taken from the TOML key, else from the object's attribute of
that name, else ours (``rfu``, ``enu``, ``wxyz``, ``body_to_nav``). The inputs are mapped into the
object's body frame and its quaternions back into ours exactly (:mod:`filters.conventions`); in our
own convention they pass unchanged (the same bits).

Checks (each one line naming the estimator, exit 2, before or instead of any output): the import,
a missing attribute, options the callable does not take, a construction that raises, a missing or
non-callable ``run``, an exception inside ``run``, a return value of the wrong type, shape or
dtype, a non-finite quaternion or one whose norm is off 1 by more than :data:`NORM_TOLERANCE`.

A plugin is the user's own code and runs with the user's rights inside the testbench process (a
program: as a child process), like a test does; import only what you trust.

Where the module comes from: ``module:attribute`` is imported as usual (installed packages,
``PYTHONPATH``); if that fails because the module is not found, it is imported again with the
experiment file's directory and then the current directory on ``sys.path`` (so ``my_filter.py``
beside ``my.toml`` just works). The file it came from is recorded in the run's settings.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.metadata
import inspect
import json
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.conventions import (
    BODY_FRAME_ALIASES,
    BODY_FRAMES,
    NAV_FRAMES,
    QUATERNION_MAPS,
    QUATERNION_ORDERS,
    body_frame_name,
    body_from_ours,
    body_to_ours,
    is_our_convention,
    quaternion_to_ours,
)
from testbench.core.errors import ConfigError, TestbenchError
from testbench.core.validate import REQUIRED, number, string, take_keys

FloatArray = NDArray[np.float64]

#: Entry point group of installed estimators (``filter = "<entry point name>"``).
ENTRY_POINT_GROUP = "testbench.estimators"
#: ``filter = "program"``: an external program (:mod:`testbench.evaluation.program_filter`).
PROGRAM = "program"
#: Largest accepted ``| |q| - 1 |`` of a returned quaternion (float32 output is well inside it).
NORM_TOLERANCE = 1e-6
#: Largest accepted difference (rad, quaternion components) between one call and two on the probe.
CHUNK_TOLERANCE = 1e-9
#: The convention keys, their accepted values and ours.
CONVENTIONS: dict[str, tuple[tuple[str, ...], str]] = {
    "body_frame": ((*BODY_FRAMES, *BODY_FRAME_ALIASES), "rfu"),
    "nav_frame": (tuple(NAV_FRAMES), "enu"),
    "quaternion_order": (QUATERNION_ORDERS, "wxyz"),
    "quaternion_maps": (QUATERNION_MAPS, "body_to_nav"),
}
#: Program protocols and the default time limit (s) of a program: the time spent waiting for its
#: answers, summed over the run (:mod:`testbench.evaluation.program_filter`).
PROTOCOLS = ("text", "binary")
DEFAULT_TIMEOUT_S = 60.0


class PluginError(TestbenchError):
    """A user's estimator failed: the message names it (``estimator 'mine': ...``). Exit 2."""

    def __init__(self, name: str, problem: str) -> None:
        self.name = name
        self.problem = problem
        super().__init__(f"estimator {name!r}: {problem}")

    def __reduce__(self) -> tuple[type, tuple[str, str]]:  # picklable across worker processes
        return (type(self), (self.name, self.problem))


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0][:300]}" if text else type(exc).__name__


def entry_point_names() -> dict[str, importlib.metadata.EntryPoint]:
    """The installed estimators: entry point name -> entry point (group :data:`ENTRY_POINT_GROUP`)."""
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def is_plugin_filter(value: str) -> bool:
    """Whether ``filter = value`` names a user's estimator (an import path, ``program`` or an entry point)."""
    return ":" in value or value == PROGRAM or value in entry_point_names()


@dataclass(frozen=True)
class PluginSpec:
    """One configured user estimator (``[estimators.<name>]`` with a plugin ``filter``).

    ``options`` is the JSON text of the keyword arguments (a frozen, comparable record of them);
    ``conventions`` the TOML's convention keys (the object's own attributes fill the rest when it
    is built); ``search_path`` the experiment's directory (the import fallback); ``source`` the file
    the callable was found in (provenance; empty for a program).
    """

    name: str
    filter: str
    gyro: str = "raw"
    options: str = "{}"
    conventions: tuple[tuple[str, str], ...] = ()
    command: tuple[str, ...] = ()
    protocol: str = "text"
    timeout_s: float = DEFAULT_TIMEOUT_S
    search_path: str = ""
    source: str = ""

    def build(self, gravity: float) -> PluginFilter:
        """A fresh object behind the conventions adapter (a program is started on its first chunk)."""
        if self.filter == PROGRAM:
            from testbench.evaluation.program_filter import ProgramFilter

            obj: Any = ProgramFilter(
                self.name,
                list(self.command),
                protocol=self.protocol,
                timeout_s=self.timeout_s,
                cwd=self.search_path or None,
            )
        else:
            factory, _ = load_factory(self.name, self.filter, self.search_path)
            obj = construct(self.name, factory, json.loads(self.options), gravity)
        return PluginFilter(self.name, obj, dict(self.conventions))


def _import_attribute(target: str, search_path: str) -> tuple[Any, str]:
    module_name, _, attr = target.partition(":")
    if not module_name or not attr:
        raise ValueError(f"expected 'module:attribute', got {target!r}")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is None or not module_name.startswith(exc.name):
            raise
        extra = [p for p in (search_path, str(Path.cwd())) if p and p not in sys.path]
        sys.path[:0] = extra
        try:
            module = importlib.import_module(module_name)
        finally:
            for p in extra:
                if p in sys.path:
                    sys.path.remove(p)
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise AttributeError(f"module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj, str(getattr(module, "__file__", "") or "")


def load_factory(name: str, target: str, search_path: str = "") -> tuple[Callable[..., Any], str]:
    """The callable ``filter = target`` names (``module:attribute`` or an entry point) and its file."""
    try:
        if ":" in target:
            factory, source = _import_attribute(target, search_path)
        else:
            eps = entry_point_names()
            if target not in eps:
                raise LookupError(
                    f"no installed estimator {target!r} (entry point group {ENTRY_POINT_GROUP})"
                )
            factory, source = _import_attribute(eps[target].value, search_path)
    except Exception as exc:  # the user's import: any error is theirs to fix
        raise PluginError(name, f"cannot load {target!r}: {_first_line(exc)}") from None
    if not callable(factory):
        raise PluginError(name, f"{target!r} is a {type(factory).__name__}, not a callable")
    return factory, source


def check_options(name: str, factory: Callable[..., Any], options: Mapping[str, Any], gravity: float) -> dict:
    """The keyword arguments ``factory`` is called with: ``options`` (checked against its
    signature), plus ``gravity`` when it takes one that ``options`` does not set."""
    kwargs = dict(options)
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin without a signature: let the call decide
        return kwargs
    if "gravity" in sig.parameters and "gravity" not in kwargs:
        kwargs["gravity"] = gravity
    try:
        sig.bind(**kwargs)
    except TypeError as exc:
        raise PluginError(
            name, f"options do not fit {getattr(factory, '__name__', 'the callable')}(): {exc}"
        ) from None
    return kwargs


def construct(name: str, factory: Callable[..., Any], options: Mapping[str, Any], gravity: float) -> Any:
    """``factory(**options)`` (see :func:`check_options`), checked to have a callable ``run``."""
    kwargs = check_options(name, factory, options, gravity)
    try:
        obj = factory(**kwargs)
    except Exception as exc:
        raise PluginError(name, f"constructing it raised {_first_line(exc)}") from None
    if not callable(getattr(obj, "run", None)):
        raise PluginError(name, f"the object {type(obj).__name__} has no run(gyro, accel, dt) method")
    return obj


def resolve_conventions(name: str, given: Mapping[str, str], obj: Any) -> dict[str, str]:
    """Each convention: the TOML's value, else the object's attribute, else ours; all checked."""
    out = {}
    for key, (allowed, ours) in CONVENTIONS.items():
        value = given.get(key, getattr(obj, key, ours))
        if not isinstance(value, str) or value not in allowed:
            raise PluginError(name, f"{key} = {value!r} is not one of {', '.join(allowed)}")
        out[key] = body_frame_name(value) if key == "body_frame" else value
    return out


@dataclass(frozen=True)
class PluginOutput:
    """:class:`~testbench.evaluation.estimators.AttitudeOutput` of a user's estimator (our conventions)."""

    quaternion: FloatArray
    bias: FloatArray
    kp: FloatArray
    alpha: FloatArray
    motion_class: NDArray[np.int8]
    flags: NDArray[np.uint16] | None = field(default=None)


def _float_array(name: str, value: Any, what: str, shape: tuple[int, ...]) -> FloatArray:
    """``value`` as float64 of ``shape``: a real floating (or, for diagnostics, integer) array."""
    a = np.asarray(value)
    if a.dtype.kind not in "fiu" or (what == "quaternion" and a.dtype.kind != "f"):
        raise PluginError(name, f"run() returned a {what} of dtype {a.dtype}, expected real floating numbers")
    if a.shape != shape:
        raise PluginError(name, f"run() returned a {what} of shape {a.shape}, expected {shape}")
    return np.asarray(a, dtype=np.float64)


class PluginFilter:
    """A user's object behind the conventions adapter and the output checks (module docstring).

    ``run`` maps our inputs into the object's body frame (read-only arrays), calls its ``run``,
    checks what comes back and returns our conventions; ``close`` closes an object that has
    ``close`` (a program: waits for its exit and checks it).
    """

    def __init__(self, name: str, obj: Any, conventions: Mapping[str, str]) -> None:
        self.name = name
        self.obj = obj
        self.conventions = resolve_conventions(name, conventions, obj)
        c = self.conventions
        self.identity = is_our_convention(
            c["body_frame"], c["nav_frame"], c["quaternion_order"], c["quaternion_maps"]
        )

    def _inputs(self, gyro: Any, accel: Any) -> tuple[FloatArray, FloatArray]:
        body = self.conventions["body_frame"]
        g = np.asarray(gyro, dtype=np.float64)
        a = np.asarray(accel, dtype=np.float64)
        if body != "rfu":
            g, a = body_from_ours(g, body), body_from_ours(a, body)
        g, a = g.view(), a.view()  # read-only views: the bank's arrays feed other estimators too
        g.flags.writeable = False
        a.flags.writeable = False
        return g, a

    def run(self, gyro: Any, accel: Any, dt: float | FloatArray) -> PluginOutput:
        """One chunk through the user's ``run``; raises :class:`PluginError` on anything wrong."""
        g, a = self._inputs(gyro, accel)
        n = len(g)
        if np.ndim(dt):
            dt = np.asarray(dt, dtype=np.float64).view()
            dt.flags.writeable = False
        try:
            out = self.obj.run(g, a, dt)
        except PluginError:
            raise
        except TestbenchError as exc:  # a program's own one-line error
            raise PluginError(self.name, str(exc)) from None
        except Exception as exc:
            raise PluginError(self.name, f"run() raised {_first_line(exc)}") from None
        q_raw = out if isinstance(out, np.ndarray | list | tuple) else getattr(out, "quaternion", None)
        if q_raw is None:
            raise PluginError(
                self.name, f"run() returned a {type(out).__name__}: expected an (N, 4) array or .quaternion"
            )
        q = _float_array(self.name, q_raw, "quaternion", (n, 4))
        if not np.isfinite(q).all():
            k = int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])
            raise PluginError(self.name, f"run() returned a non-finite quaternion at sample {k} of the chunk")
        off = np.abs(np.sqrt(np.einsum("ij,ij->i", q, q)) - 1.0)
        if n and off.max() > NORM_TOLERANCE:
            k = int(np.argmax(off))
            raise PluginError(
                self.name,
                f"run() returned a quaternion of norm {np.sqrt(q[k] @ q[k]):.9g} at sample {k} of the chunk "
                f"(unit within {NORM_TOLERANCE:g} expected)",
            )
        c = self.conventions
        if not self.identity:
            q = quaternion_to_ours(
                q,
                body=c["body_frame"],
                nav=c["nav_frame"],
                order=c["quaternion_order"],
                maps=c["quaternion_maps"],
            )
        extras = {} if isinstance(out, np.ndarray | list | tuple) else out
        bias = getattr(extras, "bias", None)
        bias = np.zeros((n, 3)) if bias is None else _float_array(self.name, bias, "bias", (n, 3))
        if c["body_frame"] != "rfu":
            bias = body_to_ours(bias, c["body_frame"])

        def scalar_track(key: str, default: float) -> FloatArray:
            v = getattr(extras, key, None)
            return np.full(n, default) if v is None else _float_array(self.name, v, key, (n,))

        return PluginOutput(
            quaternion=q,
            bias=bias,
            kp=scalar_track("kp", 0.0),
            alpha=scalar_track("alpha", 0.0),
            motion_class=scalar_track("motion_class", -1.0).astype(np.int8),
        )

    def abort(self) -> None:
        """Stop the object without checking it: ``kill()`` if it has one (a program), else nothing."""
        kill = getattr(self.obj, "kill", None)
        if callable(kill):
            with contextlib.suppress(Exception):
                kill()

    def close(self) -> None:
        """Close the object if it has ``close`` (a program: its exit is checked)."""
        close = getattr(self.obj, "close", None)
        if callable(close):
            try:
                close()
            except PluginError:
                raise
            except TestbenchError as exc:
                raise PluginError(self.name, str(exc)) from None
            except Exception as exc:
                raise PluginError(self.name, f"close() raised {_first_line(exc)}") from None


def probe_recording(n: int = 96, dt: float = 0.01, gravity: float = 9.80665) -> tuple[FloatArray, FloatArray]:
    """Gyro and accelerometer of a body turning about all three axes (rates up to 0.5 rad/s) with its
    specific force consistent with the rotation: the data of the chunking probe."""
    from filters.conventions import nav_to_body
    from filters.kinematics import integrate_gyro

    t = np.arange(n) * dt
    rate = np.stack([0.3 * np.sin(2.0 * t), 0.5 * np.cos(1.3 * t), 0.2 + 0.0 * t], axis=1)
    q = integrate_gyro((1.0, 0.0, 0.0, 0.0), rate, dt)  # the exact exponential map of each step's rate
    accel = nav_to_body(q, np.tile([0.0, 0.0, gravity], (n, 1)))
    return rate, accel


def check_chunking(name: str, build: Callable[[], PluginFilter], gravity: float) -> None:
    """Refuse an object whose ``run`` does not carry state across calls (module docstring)."""
    gyro, accel = probe_recording(gravity=gravity)
    dt = 0.01
    whole = build().run(gyro, accel, dt).quaternion
    parts = build()
    half = len(gyro) // 2
    split = np.concatenate([
        parts.run(gyro[:half], accel[:half], dt).quaternion,
        parts.run(gyro[half:], accel[half:], dt).quaternion,
    ])  # fmt: skip
    # sign-free difference: q and -q are one attitude
    diff = np.minimum(np.abs(whole - split).max(axis=1), np.abs(whole + split).max(axis=1))
    if diff.max() > CHUNK_TOLERANCE:
        k = int(np.argmax(diff > CHUNK_TOLERANCE))
        raise PluginError(
            name,
            f"run() does not carry its state across calls: on a {len(gyro)}-sample probe, two calls differ "
            f"from one from sample {k} on (by up to {diff.max():.3g}); keep the filter state in the object "
            "(the bench feeds consecutive chunks)",
        )


def plugin_spec_from_table(
    name: str,
    table: Mapping[str, Any],
    path: str,
    gyro_streams: tuple[str, ...],
    base_dir: Path | None,
    gravity: float,
) -> PluginSpec:
    """Validate ``[estimators.<name>]`` of a user's estimator and build it once (the import, the
    options, the object, its conventions and, for a Python object, the chunking probe), so a bad
    plugin is refused before anything runs."""
    kind = string(table.get("filter"), f"{path}.filter")
    program = kind == PROGRAM
    allowed: dict[str, Any] = {"filter": REQUIRED, "gyro": "raw", **{k: None for k in CONVENTIONS}}
    if program:
        allowed.update(command=REQUIRED, protocol="text", timeout_s=DEFAULT_TIMEOUT_S)
    else:
        allowed["options"] = {}
    v = take_keys(table, allowed, path)
    gyro = string(v["gyro"], f"{path}.gyro")
    if gyro not in gyro_streams:
        raise ConfigError(f"{path}.gyro", f"unknown gyro stream {gyro!r} (known: {', '.join(gyro_streams)})")
    conventions = []
    for key, (choices, _) in CONVENTIONS.items():
        if v[key] is not None:
            value = string(v[key], f"{path}.{key}")
            if value not in choices:
                raise ConfigError(f"{path}.{key}", f"expected one of {', '.join(choices)}, got {value!r}")
            conventions.append((key, value))
    search = str(base_dir.resolve()) if base_dir is not None else ""
    if program:
        command = v["command"]
        if not isinstance(command, list) or not command or not all(isinstance(c, str) and c for c in command):
            raise ConfigError(f"{path}.command", "expected a list of strings: the program and its arguments")
        protocol = string(v["protocol"], f"{path}.protocol")
        if protocol not in PROTOCOLS:
            raise ConfigError(f"{path}.protocol", f"expected one of {', '.join(PROTOCOLS)}, got {protocol!r}")
        timeout = number(v["timeout_s"], f"{path}.timeout_s", positive=True)
        from testbench.evaluation.program_wire import startup_problem

        problem = startup_problem(command[0], search or None)
        if problem is not None:
            raise ConfigError(f"{path}.command", f"program {command[0]!r}{problem}")
        if "/" in command[0]:  # the user's program is an input: no output may replace it
            from testbench.core.outputs import note_input

            note_input(Path(search or ".") / command[0])  # an absolute command[0] stays itself
        spec = PluginSpec(
            name=name, filter=kind, gyro=gyro, conventions=tuple(conventions), command=tuple(command),
            protocol=protocol, timeout_s=timeout, search_path=search,
        )  # fmt: skip
        resolve_conventions(name, dict(conventions), object())
        return spec
    options = v["options"]
    if not isinstance(options, Mapping):
        raise ConfigError(
            f"{path}.options", f"expected a table of keyword arguments, got {type(options).__name__}"
        )
    try:
        options_json = json.dumps(options, sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{path}.options", f"not representable as JSON: {exc}") from None
    factory, source = load_factory(name, kind, search)
    spec = PluginSpec(
        name=name, filter=kind, gyro=gyro, options=options_json, conventions=tuple(conventions),
        search_path=search, source=source,
    )  # fmt: skip
    check_chunking(name, lambda: spec.build(gravity), gravity)
    return spec
