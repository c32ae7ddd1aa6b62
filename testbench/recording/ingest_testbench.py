"""A testbench MCAP as the input of ``testbench process`` (:func:`load_testbench`).

A ``simulate`` or ``run`` file carries the simulated truth: it is the reference (heading included:
our estimators share its nav frame). A ``process`` output (run metadata ``source = "recording"``)
has no simulated truth: its ``/attitude/reference`` (when it has one) is the reference, heading
offset removed as for any foreign reference.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from testbench.core.errors import McapFormatError
from testbench.core.samples import TRUTH_REFERENCE, Recording
from testbench.recording.channels import SOURCE_RECORDING
from testbench.recording.ingest import IngestError, IngestReport, Reference, timing


def load_testbench(
    path: Path, *, reference: str | None = None
) -> tuple[Recording, Reference | None, IngestReport]:
    """Read a testbench MCAP's recording (CRCs checked, a truncated file refused) and its reference."""
    from testbench.recording.reader import read_recording

    try:
        rec = read_recording(path)
    except McapFormatError as exc:
        raise IngestError(str(exc)) from None
    report = IngestReport(
        path=str(path), format="testbench", topic="/imu/raw", msgtype="testbench", time_source="log"
    )
    report.messages = len(rec)
    if len(rec) < 2:
        raise IngestError(f"{path}: fewer than 2 IMU samples")
    d = np.diff(rec.time_ns)
    if np.any(d <= 0):
        k = int(np.argmax(d <= 0)) + 1
        raise IngestError(f"{path}: sample {k} is not after the one before it (unsorted or repeated stamps)")
    report._dt = timing(rec.time_ns, report)
    foreign = rec.metadata.get("source") == SOURCE_RECORDING
    had = rec.truth == TRUTH_REFERENCE if foreign else rec.has_truth
    if reference not in (None, "imu", "truth", "reference", "none"):
        raise IngestError(
            "--reference: a testbench file has only its /attitude/truth or /attitude/reference "
            "(give none, truth or reference)"
        )
    if reference == "none" or not had:
        report.reference = "none"
        return rec, None, report
    report.reference = rec.metadata.get("reference", "") if foreign else "simulated truth (/attitude/truth)"
    valid = np.all(np.isfinite(rec.quaternion), axis=1)  # a processed file's reference: NaN where none
    if not valid.any():
        raise IngestError(f"{path}: its reference attitude has no finite sample")
    q = np.where(valid[:, None], rec.quaternion, [1.0, 0.0, 0.0, 0.0])  # never scored where not valid
    ref = Reference(report.reference, q, valid, heading_observable=not foreign)
    return rec, ref, report
