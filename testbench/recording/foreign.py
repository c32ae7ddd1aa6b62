"""A recording from elsewhere (a CSV, a ROS bag) as a :class:`~testbench.core.samples.Recording`.

One place for what the whole-file reader (:func:`~testbench.recording.ingest.build_recording`) and
the two streamed readers (:mod:`~testbench.recording.ingest_csv_stream`,
:mod:`~testbench.recording.ingest_ros_stream`) build alike: the truth a recording does not have (NaN
rows that hold no memory per sample), its metadata, and the Recording around its IMU samples and its
reference.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from testbench.core.samples import TRUTH_NONE, TRUTH_REFERENCE, Recording
from testbench.recording import channels as ch

if TYPE_CHECKING:
    from testbench.recording.ingest import IngestReport


def absent(n: int, width: int) -> NDArray[np.float64]:
    """``(n, width)`` NaN (truth a recording does not have) as a read-only broadcast of one row:
    no memory per sample (a day-long log would otherwise hold gigabytes of NaN)."""
    return np.broadcast_to(np.full(width, np.nan), (n, width))


def recording_metadata(path: Path, report: IngestReport, has_reference: bool) -> dict[str, str]:
    """The metadata of a recording read from ``path`` (``report``: what its reader found)."""
    return {
        "experiment": path.stem,
        "source": ch.SOURCE_RECORDING,
        "input": str(path),
        "input_format": report.format,
        "topic": report.topic or "",
        "time_source": report.time_source,
        "reference": report.reference,
        "truth": TRUTH_REFERENCE if has_reference else TRUTH_NONE,
    }


def foreign_recording(
    t_ns: NDArray[np.int64],
    gyro: NDArray[np.float64],
    accel: NDArray[np.float64],
    metadata: dict[str, str],
    quaternion: NDArray[np.float64] | None = None,
    mag: NDArray[np.float64] | None = None,
) -> Recording:
    """The recording of samples stamped ``t_ns`` (in our frames and units): its reference
    ``quaternion`` (the truth kind from ``metadata``: :func:`recording_metadata`) and magnetometer,
    every other truth array an :func:`absent` NaN row."""
    n = len(t_ns)
    return Recording(
        time_ns=t_ns,
        quaternion=absent(n, 4) if quaternion is None else quaternion,
        body_rate=absent(n, 3),
        specific_force=absent(n, 3),
        joint_angle=absent(n, 2),
        joint_rate=absent(n, 2),
        joint_reference=absent(n, 2),
        gyro=gyro,
        accel=accel,
        metadata=metadata,
        truth=metadata["truth"],
        magnetic_field=None if mag is None else absent(n, 3),
        mag=mag,
    )
