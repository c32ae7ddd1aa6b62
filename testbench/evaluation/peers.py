"""Peer attitude estimators on our data, in our conventions: ahrs 0.4.0 ``Mahony``, ``Madgwick`` and
``EKF``, and x-io's Fusion AHRS (``imufusion``) with its acceleration rejection.

ahrs and imufusion are an optional extra (``pip install 'mems-turntable-testbench[peers]'``); they
are imported on first use and a missing install raises :class:`PeersUnavailable` ("install the
'peers' extra").

Convention mapping (read from ahrs 0.4.0's source and checked by experiment, tests/test_peers.py)
---------------------------------------------------------------------------------------------------
- **Quaternion**: ahrs is scalar first ``[w, x, y, z]`` (Hamilton) and its ``Quaternion.to_DCM()``
  is the matrix ``R`` with ``v_nav = R v_body``; all three filters propagate
  ``q <- q + dt/2 q ⊗ [0, omega_body]`` and predict the accelerometer as ``R^T a_ref``. So an ahrs
  quaternion is ``q_b^n`` -- the same as ours (not ``q_n^b``: conjugating the output puts the tilt
  of a 20 deg swing off by tens of degrees).
- **Navigation frame / gravity sign**: without a magnetometer the only frame information these
  filters use is ``a_ref``, the direction the normalised accelerometer is expected to point in the
  navigation frame when at rest: ``+z`` hard-coded in ``Mahony.updateIMU`` and
  ``Madgwick.updateIMU``; for ``EKF`` it is set by ``frame``: ``'NED'`` gives ``a_ref = (0, 0, +1)``,
  ``'ENU'`` gives ``(0, 0, -1)`` (ahrs' ENU expects an accelerometer that reads the *gravity vector*,
  -g on z when level). Our accelerometer reads the specific force, +g on body z when level, in the
  z-up ENU frame, so the data go in unchanged and the EKF runs with ``frame='NED'`` -- in ahrs' IMU
  mode that label only selects ``a_ref = +z``, which is our ENU convention. (Equivalent, and
  tested to give the same output: ``frame='ENU'`` with the accelerometer negated; or a real
  ENU->NED / RFU->FRD remap of both frames *with* the accelerometer negated.)
- **Body frame**: ahrs needs none beyond right-handedness; ours (x right, y forward, z up) goes in
  as is. Mapping to NED/FRD (swap x/y, negate z) *without* also flipping ``a_ref`` turns the
  filters upside down -- one of the wrong adapters the tests reject.
- **Heading** is unobservable without a magnetometer: it starts at the initial quaternion's
  heading and follows the gyro. Roll and pitch (``C = Rz Rx Ry``, :mod:`filters.conventions`) do
  not depend on heading, so they are comparable with the truth.
- **Timing**: ``Q[0] = q0``, then ``Q[k] = update(Q[k-1], gyro[k], accel[k])`` -- ahrs' own batch
  loop, reproduced here bit for bit. Mahony and Madgwick compare ``accel[k]`` with the *a-priori*
  ``Q[k-1]`` (explicit form), so on a moving table their tilt lags by about one sample of rotation
  (``|omega| dt``, 0.25 deg at 5 deg/s and 20 Hz); the EKF corrects the predicted state and does
  not lag.
- **Initial quaternion**: default from the first accelerometer sample with our own
  :func:`filters.conventions.tilt_from_accel` (roll, pitch, heading 0) -- numerically the same as
  ahrs' ``acc2q`` for these filters -- or the given ``q0``.
- **Zero-gyro trap** (ahrs 0.4.0): ``Mahony.updateIMU`` and ``Madgwick.updateIMU`` return the
  quaternion unchanged when ``|gyro| == 0`` exactly, so on a noise-free static record they never
  correct; the adapter leaves that behaviour as it is (it is the peer's), and starts them from the
  accelerometer tilt.

x-io Fusion (``imufusion`` 1.3.3, filter ``"fusion"``; read from Fusion's C source, FusionAhrs.c)
---------------------------------------------------------------------------------------------------
- **Units**: gyroscope in **deg/s**, accelerometer in **g** (``FusionAhrsUpdate``): the adapter
  converts (``gyro`` rad/s -> deg/s, ``accel / 9.80665``). Only the accelerometer's direction
  enters the attitude (it is normalised before the feedback), so the g scale is not critical.
- **Frames**: ``CONVENTION_ENU``: Fusion's gravity direction in the sensor frame is the third
  column of ``R^T`` (``HalfGravity``, the same for NWU and ENU), i.e. the accelerometer is expected
  to read **+1 g on sensor z when level** -- our specific force, unchanged. Its quaternion rotates
  sensor into Earth axes (``q_b^n``, scalar first), as ours; body axes go in as they are
  (:data:`AHRS_FRAMES`, the same :class:`FrameMap` as the ahrs peers; tests check a static tilt and
  rotations about both table axes against the truth, and that a wrong mapping fails).
- **Settings** (:data:`FUSION_SETTINGS`, overridable through ``params``): x-io's values
  "appropriate for most applications": ``gain`` 0.5, ``acceleration_rejection`` 10 deg (the
  accelerometer is ignored while its inclination differs from the estimate by more than that),
  ``rejection_timeout`` 5 s (acceleration recovery), ``magnetic_rejection`` 0 (no magnetometer),
  ``gyroscope_range`` 0 (angular-rate recovery off: the adapter does not know the part's range).
- **Timing and start**: as the ahrs peers: ``Q[0] = q0`` (``set_quaternion``), then each sample
  ``update_no_magnetometer(gyro[k], accel[k])``, explicit form (accel[k] against the a-priori
  attitude). Fusion's own *startup* stays on: for the first 3 s its gain ramps from 10 down to
  ``gain`` with rejection disabled and heading held at 0 (it is the peer's behaviour; the default
  20 s warm-up excludes it from the scores). Fusion computes in single precision.

Per-sample time steps (issue 24: real clocks)
---------------------------------------------------------------------------------------------------
``dt`` is a scalar (uniform sampling: the filters run at their fixed rate, ``frequency = 1 / dt``,
exactly as before -- the fast path, the same bits) or one step per sample, ``dt[k]`` the interval
ending at sample ``k`` (as :mod:`filters` takes it). Per sample, each library is stepped the way it
offers: ahrs' ``updateIMU(q, gyr, acc, dt=dt[k])`` / ``EKF.update(q, gyr, acc, dt=dt[k])``, and
imufusion's ``set_sample_period(dt[k])`` before each ``update_no_magnetometer`` (Fusion's
``FusionAhrsSetSamplePeriod``, meant "to compensate for gyroscope sample clock errors"); the
compiled kernels take the same steps. The *nominal* interval -- ahrs' ``frequency`` (unused when
``dt`` is given per call) and Fusion's ``sample_rate`` (its startup ramp and rejection timeout count
samples of that rate, as in the C) -- is ``dt[0]`` of the first chunk: the recording's median
interval as :func:`testbench.recording.ingest.timing` sets it, so it does not depend on how the
recording is chunked. A gap (a step far above the median) is integrated over as the library
itself would (one first-order step of length ``dt[k]``: the peers have no gap handling of their own,
unlike the CF/ACF's ``max_dt``); tests/test_peer_clocks.py checks each peer against its library
stepped sample by sample on a +-20 % jittered record, and that the nominal dt there is measurably
worse than the per-sample one.

Implementation (``implementation=``, default ``"compiled"``)
---------------------------------------------------------------------------------------------------
By default the ahrs peers run as a **compiled re-implementation** of ahrs 0.4.0's update methods
(:mod:`testbench.evaluation.peer_kernels`, numba): the same batch loop, the same operations in the
same order, the filter's constructor parameters read back from a real ahrs object (so every
keyword ahrs accepts, and its validation, apply). tests/test_peer_kernels.py checks it against the
ahrs objects to rounding (quaternion, Mahony's bias and the EKF's covariance, every sample: the
kernels follow NumPy's OpenBLAS summation orders, bit for bit on the build they were written on; see
the kernels' docstring). ``implementation="ahrs"``
calls the ahrs objects one sample at a time as before (about 100x slower; for tests and
``testbench bench``). A state the kernels do not model (a non-float Mahony ``b0``, an EKF ``P``
that is not 4x4) falls back to the ahrs path (:attr:`PeerFilter.implementation` says which ran).
For ``"fusion"``, ``"compiled"`` runs :mod:`testbench.evaluation.fusion_kernel`, a numba
transcription of imufusion 1.3.3's C update in single precision (its state carried across
chunks), tested against imufusion's ``Ahrs`` to its float32 rounding (tests/test_fusion_kernel.py; 0.3 ms
against about 12 ms for 8,600 per-sample library calls); ``"ahrs"`` calls imufusion one sample
at a time. imufusion is still needed for ``"compiled"``: the adapter builds its object to
validate the settings, so a missing install or a bad setting fails the same way in both.

Outputs are :class:`testbench.core.results.EstimateTrack` with ``filter`` = ``"mahony"`` /
``"madgwick"`` / ``"ekf"`` / ``"fusion"``, ``gyro_source = "raw"``, ``kp`` and ``alpha`` zero,
``motion_class`` -1; ``bias`` is Mahony's integral-term gyro bias estimate after each sample (ahrs
keeps it in ``Mahony.b``), zero for Madgwick, the EKF and Fusion (their IMU modes estimate no bias).
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from filters.conventions import (
    STANDARD_GRAVITY,
    canonical,
    dcm_to_quat,
    euler_to_quat,
    quat_conjugate,
    quat_to_dcm,
    quat_via_dcm,
    tilt_from_accel,
)
from testbench.core.errors import TestbenchError
from testbench.core.results import RAW, EstimateTrack
from testbench.evaluation import fusion_kernel, peer_kernels

FloatArray = NDArray[np.float64]

#: The ahrs 0.4.0 peers.
AHRS_PEERS: tuple[str, ...] = ("mahony", "madgwick", "ekf")
#: x-io's Fusion AHRS (``imufusion``).
FUSION = "fusion"
#: Peer names (``EstimateTrack.filter`` values), in leaderboard order.
PEERS: tuple[str, ...] = (*AHRS_PEERS, FUSION)
#: ``implementation`` values of :class:`PeerFilter`: the compiled kernels (default) or ahrs' objects.
COMPILED = "compiled"
AHRS_OBJECTS = "ahrs"
IMPLEMENTATIONS: tuple[str, ...] = (COMPILED, AHRS_OBJECTS)
#: Fusion's settings (``imufusion.AhrsSettings`` keywords but ``sample_rate`` and ``convention``):
#: x-io's values "appropriate for most applications" (Fusion README), magnetometer and angular-rate
#: recovery off. ``params`` of :class:`PeerFilter` override them.
FUSION_SETTINGS: dict[str, float] = {
    "gain": 0.5,
    "acceleration_rejection": 10.0,
    "magnetic_rejection": 0.0,
    "rejection_timeout": 5.0,
    "gyroscope_range": 0.0,
}


class PeersUnavailable(TestbenchError):
    """ahrs is not installed."""


def _ahrs_filters() -> Any:
    try:
        from ahrs import filters
    except ImportError:
        raise PeersUnavailable(
            "peer estimators need the 'ahrs' package: install the 'peers' extra "
            "(pip install 'mems-turntable-testbench[peers]', i.e. ahrs==0.4.0)"
        ) from None
    return filters


def _imufusion() -> Any:
    try:
        import imufusion
    except ImportError:
        raise PeersUnavailable(
            "the 'fusion' peer needs the 'imufusion' package: install the 'peers' extra "
            "(pip install 'mems-turntable-testbench[peers]', i.e. imufusion==1.3.3)"
        ) from None
    return imufusion


class _FusionStep:
    """Fusion's AHRS behind ahrs' step signature ``q_next = step(q_prev, gyro, accel)``.

    Fusion keeps its quaternion itself (``q_prev`` is its own last output, or the start set with
    :meth:`start`); gyro goes in as deg/s and the accelerometer in g (its units, FusionAhrs.c).
    :meth:`__call__` steps the imufusion object (``implementation="ahrs"``); :meth:`run_into` runs
    the compiled transcription (:mod:`testbench.evaluation.fusion_kernel`) on its own copy of the
    state. The imufusion object is built in both cases (its import and its settings' validation).
    """

    def __init__(self, dt: float, params: Mapping[str, Any]) -> None:
        imf = _imufusion()
        settings = {**FUSION_SETTINGS, **params}
        unknown = set(settings) - set(FUSION_SETTINGS)
        if unknown:
            known = ", ".join(FUSION_SETTINGS)
            raise ValueError(f"unknown fusion setting(s) {sorted(unknown)} (known: {known})")
        self.ahrs = imf.Ahrs()
        self.ahrs.set_settings(
            imf.AhrsSettings(sample_rate=1.0 / dt, convention=imf.CONVENTION_ENU, **settings)
        )
        f32 = np.float32  # AhrsSettings' "f" arguments: (float) of the double
        self._gain = f32(float(settings["gain"]))
        self._settings = fusion_kernel.fusion_settings(
            f32(1.0 / dt),
            self._gain,
            f32(float(settings["gyroscope_range"])),
            f32(float(settings["acceleration_rejection"])),
            f32(float(settings["rejection_timeout"])),
        )
        self._state: FloatArray | None = None
        self.started = False

    def start(self, q0: FloatArray) -> None:
        self.ahrs.set_quaternion(np.asarray(q0, dtype=np.float64))
        self._state = fusion_kernel.initial_state(q0, self._settings[5])
        self.started = True

    def __call__(
        self, prev: FloatArray, gyro: FloatArray, accel: FloatArray, dt: float | None = None
    ) -> FloatArray:
        """One update; ``dt`` (s), when given, is set first with ``set_sample_period`` (Fusion's
        ``FusionAhrsSetSamplePeriod``, "called before each update to compensate for gyroscope
        sample clock errors")."""
        if not self.started:
            self.start(prev)
        if dt is not None:
            self.ahrs.set_sample_period(dt)
        self.ahrs.update_no_magnetometer(np.degrees(gyro), accel / STANDARD_GRAVITY)
        return np.asarray(self.ahrs.get_quaternion(), dtype=np.float64)

    def run_into(
        self,
        gyro: FloatArray,
        accel: FloatArray,
        q_out: FloatArray,
        first: int,
        dts: FloatArray | None = None,
    ) -> None:
        """``q_out[k]`` for ``k >= first`` with the compiled kernel: the chunk's units converted at
        once (elementwise, the same values as :meth:`__call__`) and cast to float32 as imufusion
        casts its arguments; the state carries over to the next chunk. ``dts`` (N,): a sample
        period per sample (cast to float32 as ``set_sample_period``'s ``float`` argument); None:
        the settings' period."""
        if self._state is None:
            raise RuntimeError("_FusionStep.run_into before start()")
        period, rate, over_on, over_thr, rejection, timeout = self._settings
        periods = np.array([period] if dts is None else dts, dtype=np.float32)
        fusion_kernel.fusion_imu(
            np.degrees(gyro).astype(np.float32),
            (accel / STANDARD_GRAVITY).astype(np.float32),
            self._state,
            periods,
            self._gain,
            rate,
            over_on,
            over_thr,
            rejection,
            timeout,
            q_out,
            first,
        )


@dataclass(frozen=True)
class FrameMap:
    """How our data are presented to ahrs, and how its quaternion comes back.

    ``body`` (3x3) maps our body axes to the peer's (``v' = body @ v``), ``nav`` our navigation
    axes to the peer's; ``accel_sign`` multiplies the accelerometer (``-1``: the peer wants the
    gravity vector); ``ekf_frame`` is the EKF's ``frame`` argument. The peer's quaternion
    ``q'_b'^n'`` is converted back as ``C_b^n = nav^T C' body`` (or conjugated first when
    ``peer_quaternion_is_nav_to_body``).
    """

    body: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    nav: tuple[tuple[float, ...], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    accel_sign: float = 1.0
    ekf_frame: str = "NED"
    peer_quaternion_is_nav_to_body: bool = False


_EYE3 = np.eye(3)

#: The mapping found for ahrs 0.4.0 (see the module docstring): identity, EKF ``frame='NED'``.
AHRS_FRAMES = FrameMap()


def _check_inputs(
    gyro: ArrayLike, accel: ArrayLike, dt: float | ArrayLike
) -> tuple[FloatArray, FloatArray, float | FloatArray]:
    """Checked ``(gyro, accel, dt)``: ``dt`` a float (uniform) or a float64 (N,) array (per sample,
    every entry finite and > 0, the first bad one named)."""
    g = np.asarray(gyro, dtype=np.float64)
    a = np.asarray(accel, dtype=np.float64)
    if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
        raise ValueError(f"gyro and accel must both be (N, 3), got {g.shape} and {a.shape}")
    if g.shape[0] < 1:
        raise ValueError("need at least one sample")
    if not (np.isfinite(g).all() and np.isfinite(a).all()):
        raise ValueError("gyro and accel must be finite")
    if np.ndim(dt) == 0:
        h = float(dt)  # type: ignore[arg-type]
        if not (h > 0.0 and math.isfinite(h)):
            raise ValueError(f"dt must be finite and > 0, got {h}")
        return g, a, h
    d = np.ascontiguousarray(dt, dtype=np.float64)
    if d.shape != (g.shape[0],):
        raise ValueError(f"dt must be a scalar or have shape ({g.shape[0]},), got {d.shape}")
    bad = ~(np.isfinite(d) & (d > 0.0))
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"dt[{k}] = {float(d[k])!r} is not finite and > 0 (seconds)")
    return g, a, d


def initial_quaternion(accel0: ArrayLike) -> FloatArray:
    """``q_b^n`` with the accelerometer's roll and pitch (ours, :func:`tilt_from_accel`) and heading 0."""
    roll, pitch = tilt_from_accel(np.asarray(accel0, dtype=np.float64))
    return euler_to_quat([roll, pitch, 0.0])


def _in_peer_frames(q_init: ArrayLike, body: ArrayLike, nav: ArrayLike, conjugate: bool) -> FloatArray:
    """Our start ``q_b^n`` as the peer's quaternion: ``C' = nav C body^T`` (conjugated if it wants)."""
    tb = np.asarray(body, dtype=np.float64)
    tn = np.asarray(nav, dtype=np.float64)
    q = np.asarray(q_init, dtype=np.float64)
    q0_p = dcm_to_quat(tn @ quat_to_dcm(q / np.linalg.norm(q)) @ tb.T)
    return quat_conjugate(q0_p) if conjugate else q0_p


@functools.lru_cache(maxsize=16)
def _start_in_peer_frames(
    accel0: bytes, body: tuple[float, ...], nav: tuple[float, ...], conjugate: bool
) -> FloatArray:
    """:func:`_in_peer_frames` of :func:`initial_quaternion` of the first accelerometer sample (its
    bytes; the frames flattened): every peer of a run starts from it, so it is computed once."""
    start = initial_quaternion(np.frombuffer(accel0, dtype=np.float64))
    q0_p = _in_peer_frames(start, np.reshape(body, (3, 3)), np.reshape(nav, (3, 3)), conjugate)
    q0_p.setflags(write=False)
    return q0_p


class PeerFilter:
    """One peer kept alive across chunks: feeding consecutive chunks equals one batch call.

    The ahrs filter object (Mahony's bias integral, the EKF's covariance) and the last quaternion
    carry over, so :meth:`run` on consecutive chunks gives, bit for bit, what one call on the
    concatenation gives -- which is ahrs' own batch loop, ``Q[0] = q0``, ``Q[k] = update(Q[k-1], ...)``.

    Parameters
    ----------
    peer : {"mahony", "madgwick", "ekf", "fusion"}
    q0 : (4,) array_like, optional
        Initial ``q_b^n`` (ours); default :func:`initial_quaternion` of the first accelerometer sample.
    params : mapping, optional
        Extra keyword arguments of the ahrs constructor (``k_P``, ``k_I`` for Mahony, ``gain`` for
        Madgwick, ``noises`` for the EKF, ...; defaults are ahrs'), or Fusion settings
        (:data:`FUSION_SETTINGS` keys).
    frames : FrameMap
        The convention mapping; anything but :data:`AHRS_FRAMES` is for tests of wrong adapters.
    implementation : {"compiled", "ahrs"}
        ``"compiled"`` (default): :mod:`testbench.evaluation.peer_kernels`, tested equal to ahrs (see
        the module docstring); ``"ahrs"``: ahrs' own objects, one Python call per sample.

    Attributes
    ----------
    implementation : str
        The implementation that runs (``"ahrs"`` when a compiled run was asked for a state the
        kernels do not model; known after the first chunk).
    """

    def __init__(
        self,
        peer: str,
        *,
        q0: ArrayLike | None = None,
        params: Mapping[str, Any] | None = None,
        frames: FrameMap = AHRS_FRAMES,
        implementation: str = COMPILED,
    ) -> None:
        if peer not in PEERS:
            raise ValueError(f"unknown peer {peer!r} (known: {', '.join(PEERS)})")
        if implementation not in IMPLEMENTATIONS:
            known = ", ".join(IMPLEMENTATIONS)
            raise ValueError(f"unknown implementation {implementation!r} (known: {known})")
        self.implementation = implementation
        self.peer = peer
        self.frames = frames
        self.params = dict(params or {})
        self.q0 = None if q0 is None else np.asarray(q0, dtype=np.float64)
        self._filter: Any = None
        self._step: Any = None
        self._dt: float | None = None
        self._q_last: FloatArray | None = None  # peer frames
        self._state: FloatArray | None = None  # compiled: Mahony's b (3,) or the EKF's P (4, 4)

    def _build(self, dt: float) -> None:
        self._dt = dt
        if self.peer == FUSION:
            self._filter = self._step = _FusionStep(dt, self.params)
            return
        af = _ahrs_filters()
        freq = 1.0 / dt
        if self.peer == "mahony":
            self._filter = af.Mahony(frequency=freq, **self.params)
            self._step = self._filter.updateIMU
        elif self.peer == "madgwick":
            self._filter = af.Madgwick(frequency=freq, **self.params)
            self._step = self._filter.updateIMU
        else:
            params = self.params
            if self.implementation == COMPILED and "magnetic_ref" not in params:
                # unused without a magnetometer; the default would evaluate the WMM (~3 ms a filter)
                params = {"magnetic_ref": 0.0, **params}
            self._filter = af.EKF(frequency=freq, frame=self.frames.ekf_frame, **params)
            self._step = self._filter.update
        if self.implementation == COMPILED:
            self._state = self._compiled_state()
            if self._state is None:
                self.implementation = AHRS_OBJECTS

    def _compiled_state(self) -> FloatArray | None:
        """The kernel's mutable state, from the ahrs object (None: not modelled, use the object)."""
        f = self._filter
        if self.peer == "mahony":
            b = np.asarray(f.b)
            return b.copy() if b.dtype == np.float64 and b.shape == (3,) else None
        if self.peer == "madgwick":
            return np.zeros(0)
        p = np.asarray(f.P)
        ok = p.dtype == np.float64 and p.shape == (4, 4) and f.mag is None
        return np.ascontiguousarray(p, dtype=np.float64).copy() if ok else None

    def _run_compiled(
        self, g: FloatArray, a: FloatArray, q: FloatArray, b: FloatArray, first: int, dts: FloatArray | None
    ) -> None:
        """``q[k]`` (and Mahony's ``b[k]``) for ``k >= first`` with the compiled kernels; the
        parameters are the ahrs object's own attributes (what its update method reads). ``dts``:
        the per-sample steps, or None for the filter's own ``Dt`` (uniform sampling)."""
        f = self._filter
        prev = q[0] if first else self._q_last
        two = peer_kernels.POW_TWO
        steps = np.array([float(f.Dt)]) if dts is None else dts
        if self.peer == "mahony":
            peer_kernels.mahony_imu(
                prev, g, a, self._state, float(f.k_P), float(f.k_I), steps, two, q, b, first
            )
        elif self.peer == "madgwick":
            peer_kernels.madgwick_imu(prev, g, a, float(f.gain), steps, two, q, first)
        else:
            a_ref = np.asarray(f.a_ref, dtype=np.float64)
            noise = (float(f.g_noise), float(f.noises[1]))  # var_gyr, var_acc (R = var_acc I_3)
            peer_kernels.ekf_imu(prev, g, a, self._state, *noise, a_ref, steps, two, q, first)

    def run(self, gyro: ArrayLike, accel: ArrayLike, dt: float | ArrayLike) -> EstimateTrack:
        """Estimate the next chunk: an :class:`EstimateTrack` in our conventions (``kp``, ``alpha``
        zero, ``motion_class`` -1: the peers have no adaptive rules)."""
        q, bias = self.run_arrays(gyro, accel, dt)
        n = q.shape[0]
        return EstimateTrack(
            name=self.peer,
            filter=self.peer,
            gyro_source=RAW,
            quaternion=q,
            bias=bias,
            kp=np.zeros(n),
            alpha=np.zeros(n),
            motion_class=np.full(n, -1, dtype=np.int8),
        )

    def run_arrays(
        self, gyro: ArrayLike, accel: ArrayLike, dt: float | ArrayLike
    ) -> tuple[FloatArray, FloatArray]:
        """Estimate the next chunk: our ``q_b^n`` (N, 4) and the gyro bias track (N, 3).

        ``dt`` (s): a scalar for uniform sampling (the filters' own fixed rate, ``frequency = 1 /
        dt``; a later chunk must keep it) or one step per sample (N,), ``dt[k]`` ending at sample
        ``k`` (the module docstring's "Per-sample time steps").
        """
        g, a, dt = _check_inputs(gyro, accel, dt)
        per_sample = not isinstance(dt, float)
        dts = dt if per_sample else None
        if self._filter is None:
            self._build(float(dt[0]) if per_sample else dt)  # type: ignore[index, arg-type]
        elif not per_sample and dt != self._dt:
            raise ValueError(
                f"dt changed from {self._dt} to {dt}: pass one dt per sample for a varying interval"
            )
        frames = self.frames
        tb = np.asarray(frames.body, dtype=np.float64)
        tn = np.asarray(frames.nav, dtype=np.float64)
        g_p = np.ascontiguousarray(g @ tb.T)
        a_p = np.ascontiguousarray(frames.accel_sign * (a @ tb.T))
        n = g.shape[0]
        q_p = np.empty((n, 4))
        b_p = np.zeros((n, 3))
        track_bias = self.peer == "mahony"
        first = 0
        if self._q_last is None:  # Q[0] = q0 in the peer's frames: C' = nav C body^T
            conj = bool(frames.peer_quaternion_is_nav_to_body)
            if self.q0 is None:  # from the first accelerometer sample: the same for every peer of a run
                key = (tuple(tb.ravel().tolist()), tuple(tn.ravel().tolist()), conj)
                q0_p = _start_in_peer_frames(a[0].tobytes(), *key).copy()
            else:
                q0_p = _in_peer_frames(self.q0, tb, tn, conj)
            q_p[0] = q0_p
            if self.peer == FUSION:
                self._step.start(q0_p)
            if track_bias:
                b_p[0] = self._filter.b if self._state is None else self._state
            first = 1
        if self.peer == FUSION and self.implementation == COMPILED:
            self._step.run_into(g_p, a_p, q_p, first, dts)
        elif self.implementation == COMPILED:
            self._run_compiled(g_p, a_p, q_p, b_p, first, dts)
        else:
            prev = q_p[0] if first else self._q_last
            for k in range(first, n):  # ahrs' own _compute_all loop (same calls, same order)
                if dts is None:
                    q_p[k] = self._step(prev, g_p[k], a_p[k])
                else:  # the library's own per-call step: update(q, gyr, acc, dt=dt[k])
                    q_p[k] = self._step(prev, g_p[k], a_p[k], dt=float(dts[k]))
                prev = q_p[k]
                if track_bias:
                    b_p[k] = self._filter.b
        self._q_last = q_p[n - 1].copy()
        # back to ours: C_b^n = nav^T C' body
        if frames.peer_quaternion_is_nav_to_body:
            q_p = quat_conjugate(q_p)
        if np.array_equal(tn, _EYE3) and np.array_equal(tb, _EYE3):
            # identity frames: the einsum below would return C' itself, and C' (from unit quaternions)
            # passes dcm_to_quat's determinant and orthogonality checks: skip both (same bytes)
            q_ours = quat_via_dcm(q_p)
        else:
            q_ours = dcm_to_quat(np.einsum("ji,njk,kl->nil", tn, quat_to_dcm(q_p), tb))
        return canonical(q_ours), b_p @ tb  # bias: body' -> body, v = body^T v'


def run_ahrs(
    peer: str,
    gyro: ArrayLike,
    accel: ArrayLike,
    dt: float | ArrayLike,
    *,
    q0: ArrayLike | None = None,
    params: Mapping[str, Any] | None = None,
    frames: FrameMap = AHRS_FRAMES,
    implementation: str = COMPILED,
) -> tuple[FloatArray, FloatArray]:
    """The one adapter: run ``peer`` on our data and return our ``q_b^n`` and its bias track.

    Parameters
    ----------
    peer : {"mahony", "madgwick", "ekf", "fusion"}
    gyro, accel : (N, 3) array_like
        Body rate (rad/s) and specific force (m/s^2) in our body frame.
    dt : float or (N,) array_like
        Sample interval (s); ahrs gets ``frequency = 1 / dt``. Or one step per sample (s), ``dt[k]``
        ending at sample ``k`` (module docstring, "Per-sample time steps").
    q0, params, frames, implementation
        See :class:`PeerFilter`.

    Returns
    -------
    quaternion : (N, 4) ndarray
        Estimated ``q_b^n``, scalar first, ``w >= 0``.
    bias : (N, 3) ndarray
        Gyro bias estimate in our body frame (Mahony only; zeros otherwise).
    """
    return PeerFilter(peer, q0=q0, params=params, frames=frames, implementation=implementation).run_arrays(
        gyro, accel, dt
    )


def run_peer(
    peer: str,
    gyro: ArrayLike,
    accel: ArrayLike,
    dt: float | ArrayLike,
    *,
    q0: ArrayLike | None = None,
    params: Mapping[str, Any] | None = None,
    name: str | None = None,
    implementation: str = COMPILED,
) -> EstimateTrack:
    """Run one peer on our ``(gyro, accel, dt)`` and return its :class:`EstimateTrack`.

    ``name`` defaults to ``peer`` (``mahony``, ``madgwick``, ``ekf``, ``fusion``); see
    :func:`run_ahrs` for the other parameters.
    """
    track = PeerFilter(peer, q0=q0, params=params, implementation=implementation).run(gyro, accel, dt)
    track.name = name or peer
    return track


def run_peers(
    gyro: ArrayLike,
    accel: ArrayLike,
    dt: float | ArrayLike,
    *,
    peers: Sequence[str] = PEERS,
    q0: ArrayLike | None = None,
    params: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, EstimateTrack]:
    """All (or the named) peers on the same data: ``{name: EstimateTrack}``; ``params`` per peer."""
    params = params or {}
    return {p: run_peer(p, gyro, accel, dt, q0=q0, params=params.get(p)) for p in peers}


def peer_speed(
    gyro: ArrayLike | None = None,
    accel: ArrayLike | None = None,
    dt: float = 0.05,
    *,
    peers: Sequence[str] = PEERS,
    n_samples: int = 4000,
    repeats: int = 3,
    implementation: str = COMPILED,
) -> dict[str, float]:
    """Samples per second of each peer through :func:`run_peer` (best of ``repeats`` runs).

    Without data, a noise-free 20 deg / 5 deg/s swing about body y of ``n_samples`` samples at
    ``dt`` is used (every peer on the same data). For a leaderboard; the figure includes the
    adapter's frame conversion and, for ``implementation="compiled"``, the ahrs constructor that
    supplies the parameters (the first call also compiles or loads the numba kernels).
    """
    if gyro is None or accel is None:
        gyro, accel = _swing_data(n_samples, dt)
    g, a, dt = _check_inputs(gyro, accel, dt)
    out: dict[str, float] = {}
    for p in peers:
        best = float("inf")
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            run_peer(p, g, a, dt, implementation=implementation)
            best = min(best, time.perf_counter() - t0)
        out[p] = g.shape[0] / best
    return out


def _swing_data(n: int, dt: float) -> tuple[FloatArray, FloatArray]:
    """Noise-free paper swing (roll about body y, 20 deg amplitude, 5 deg/s peak)."""
    from filters.conventions import euler_to_rotation

    t = np.arange(n) * dt
    amp = np.deg2rad(20.0)
    w = np.deg2rad(5.0) / amp
    euler = np.zeros((n, 3))
    euler[:, 0] = amp * np.sin(w * t)
    rot = euler_to_rotation(euler)
    gyro = np.zeros((n, 3))
    if n > 1:
        gyro[1:] = (rot[:-1].inv() * rot[1:]).as_rotvec() / dt
        gyro[0] = gyro[1]
    accel = rot.inv().apply(np.tile([0.0, 0.0, STANDARD_GRAVITY], (n, 1)))
    return gyro, accel


__all__ = [
    "AHRS_FRAMES",
    "AHRS_OBJECTS",
    "AHRS_PEERS",
    "COMPILED",
    "FUSION",
    "FUSION_SETTINGS",
    "IMPLEMENTATIONS",
    "PEERS",
    "FrameMap",
    "PeerFilter",
    "PeersUnavailable",
    "initial_quaternion",
    "peer_speed",
    "run_ahrs",
    "run_peer",
    "run_peers",
]
