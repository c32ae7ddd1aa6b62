"""What a streamed input shares, whether a CSV (:class:`~testbench.recording.ingest_csv_stream.CsvStream`)
or a ROS bag (:class:`~testbench.recording.ingest_ros_stream.RosStream`): the protocol
``testbench process`` reads both through (:class:`StreamedInput`), and the check that pass 2 reads
the stamps pass 1 read (:func:`stamps_crc`).

A streamed input is read twice. Pass 1 checks it as the whole-file reader would and keeps only
statistics. Pass 2 (:meth:`StreamedInput.chunks`) reads the samples again, chunk by chunk. Its
:attr:`~StreamedInput.recording` is a *skeleton* with no memory per sample: its length, the first
stamp broadcast (not the stamps), the metadata and broadcast NaN rows -- what the sinks' headers and
the scorer read.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from testbench.core.samples import Recording
from testbench.recording.ingest import IngestReport, Reference


def stamps_crc(t_ns: NDArray[np.int64], crc: int) -> int:
    """The running CRC-32 of the stamps' int64 (little-endian) bytes, block by block: pass 2
    refuses a file whose stamps are not the ones pass 1 checked (the file changed while read)."""
    return zlib.crc32(np.ascontiguousarray(t_ns, dtype="<i8").tobytes(), crc)


@dataclass(kw_only=True)
class StreamedInput:
    """A checked input, read again chunk by chunk (the module docstring).

    Attributes
    ----------
    path : Path
        The input.
    report : IngestReport
        The ingest report, filled as the whole-file reader fills it.
    recording : Recording
        The skeleton (the module docstring).
    uniform_dt : float or None
        The clock's one interval (s) when it is uniform, else None (each sample's own).
    pass1_crc : int
        :func:`stamps_crc` of every stamp, as pass 1 read them.
    last_stamp : int
        The last sample's stamp (ns).
    reference : Reference or None
        The input's own reference (the Imu orientation, a pose topic, quaternion columns) as
        :attr:`Reference.in_chunks`: its values are each chunk's ``quaternion``, the Reference
        itself holds none; None without one.
    """

    path: Path
    report: IngestReport
    recording: Recording
    uniform_dt: float | None
    pass1_crc: int
    last_stamp: int
    reference: Reference | None = None

    def __len__(self) -> int:
        return len(self.recording)

    def scored_any(self, warmup_s: float) -> bool:
        """Whether a sample is scored after ``warmup_s``: ``np.any`` of
        :func:`~testbench.evaluation.recording_report.scored_mask` on the whole recording, for a
        reference (if any) that covers every sample."""
        return self.last_stamp - int(self.recording.time_ns[0]) >= int(round(warmup_s * 1e9))

    def dt(self, t_ns: NDArray[np.int64], before: int | None) -> float | NDArray[np.float64]:
        """The estimators' ``dt`` of the samples stamped ``t_ns``: the scalar of a uniform clock, else
        each sample's interval from the one ``before`` it (the first sample of the input, ``before``
        None: the median), as :func:`~testbench.recording.intervals.timing`."""
        if self.uniform_dt is not None:
            return self.uniform_dt
        if before is None:
            return np.concatenate([[self.report.dt_median_s], np.diff(t_ns) / 1e9])
        return np.diff(np.concatenate([[before], t_ns])) / 1e9

    def chunks(self, size: int) -> Iterator[tuple[Recording, float | NDArray[np.float64]]]:
        """Pass 2: the samples as chunks of ``size`` (the last shorter) with their ``dt``.

        Raises
        ------
        IngestError
            If the input changed since pass 1.
        """
        raise NotImplementedError(f"{type(self).__name__} does not read chunks")
