"""The result of one experiment run: the recording plus every denoiser's and estimator's output.

A :class:`RunResult` is what ``testbench run`` scores and writes to MCAP, and what the MCAP reader
gives back for ``testbench report`` -- array for array, so a report from the file equals the run's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from filters.conventions import euler_error, quat_to_euler
from testbench.core.samples import Recording

FloatArray = NDArray[np.float64]

#: Name of the gyro stream that is the IMU's own output (not a denoiser).
RAW = "raw"


@dataclass
class EstimateTrack:
    """One attitude estimator's output on one recording (one row per IMU sample).

    Attributes
    ----------
    name : str
        Lower-case estimator name used in configs, MCAP topics and reports (``cf``, ``rwrls_acf``).
    filter : str
        ``cf`` (fixed-gain complementary filter) or ``acf`` (adaptive).
    gyro_source : str
        ``raw`` or the name of the denoiser whose output fed the filter.
    quaternion : (N, 4)
        Estimated ``q_b^n``, scalar first.
    bias : (N, 3)
        Gyro bias estimate (rad/s).
    kp : (N,)
        Proportional gain used at each sample (0 at the initialisation sample).
    alpha : (N,)
        eq. (10) ``| |a|/g - 1 |`` (g) of each sample.
    motion_class : (N,) int8
        0 static/uniform, 1 low, 2 high acceleration (ACF); -1 for the CF and at initialisation.
    flags : (N,) uint16
        :class:`filters.Flag` bits of each sample (hostile input: invalid gyro or accelerometer,
        saturation, gaps, re-initialisation); zero for the ahrs peers.
    """

    name: str
    filter: str
    gyro_source: str
    quaternion: FloatArray
    bias: FloatArray
    kp: FloatArray
    alpha: FloatArray
    motion_class: NDArray[np.int8]
    flags: NDArray[np.uint16] | None = None

    def __post_init__(self) -> None:
        if self.flags is None:
            self.flags = np.zeros(len(self.quaternion), dtype=np.uint16)

    @cached_property
    def euler(self) -> FloatArray:
        """Estimated ``[roll, pitch, heading]`` (rad)."""
        return quat_to_euler(self.quaternion)


@dataclass
class RunResult:
    """Everything one experiment produced.

    Attributes
    ----------
    recording : Recording
        Truth and raw IMU data.
    denoised : dict of str to (N, 3) arrays
        Denoised gyro streams by denoiser name (``rls``, ``rwrls``).
    estimates : dict of str to EstimateTrack
        Attitude estimates by estimator name.
    settings : dict of str to str
        Estimator and scoring settings (JSON text values), recorded as MCAP metadata.
    """

    recording: Recording
    denoised: dict[str, FloatArray] = field(default_factory=dict)
    estimates: dict[str, EstimateTrack] = field(default_factory=dict)
    settings: dict[str, str] = field(default_factory=dict)

    @classmethod
    def concatenate(cls, parts: list[RunResult]) -> RunResult:
        """Join the results of consecutive chunks of one run."""
        if not parts:
            raise ValueError("no chunks to concatenate")
        first = parts[0]
        if len(parts) == 1:  # one chunk (a sweep's runs): its arrays as they are, no copies
            return cls(
                recording=first.recording,
                denoised=dict(first.denoised),
                estimates=dict(first.estimates),
                settings=dict(first.settings),
            )
        rec = Recording.concatenate([p.recording for p in parts])
        denoised = {k: np.concatenate([p.denoised[k] for p in parts]) for k in first.denoised}
        estimates = {}
        for name, track in first.estimates.items():
            tracks = [p.estimates[name] for p in parts]
            estimates[name] = EstimateTrack(
                name=name,
                filter=track.filter,
                gyro_source=track.gyro_source,
                **{
                    f: np.concatenate([getattr(t, f) for t in tracks])
                    for f in ("quaternion", "bias", "kp", "alpha", "motion_class", "flags")
                },
            )
            if all("euler" in t.__dict__ for t in tracks):  # every chunk's cached angles (the MCAP
                # writer's): joined, not computed again (quat_to_euler is row by row: the same bits)
                estimates[name].__dict__["euler"] = np.concatenate([t.euler for t in tracks])
        return cls(recording=rec, denoised=denoised, estimates=estimates, settings=dict(first.settings))

    def gyro(self, source: str) -> FloatArray:
        """The gyro stream ``source``: ``raw`` or a denoiser's output."""
        if source == RAW:
            return self.recording.gyro
        return self.denoised[source]

    def attitude_error(self, name: str) -> FloatArray:
        """Estimate minus truth ``[roll, pitch, heading]`` (rad, wrapped) of estimator ``name``."""
        return euler_error(self.estimates[name].euler, self.recording.euler)
