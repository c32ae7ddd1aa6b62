"""A pose topic as the reference of a streamed ROS bag (:mod:`testbench.recording.ingest_ros_stream`).

The whole-file reader (:func:`testbench.recording.ingest.build_recording`) checks the pose topic's
quaternions (some message, finite, unit), notes a constant one, sorts its messages by time (a
repeated time keeps its first), slerps them onto the IMU stamps
(:func:`~testbench.recording.ingest.interpolate_reference`) and refuses a topic that does not
overlap the IMU samples. Streamed:

- **Pass 1** (:class:`PoseScan`): the same checks from the messages block by block, holding
  nothing per message: the count, the first non-finite block, the first non-unit message, whether
  every quaternion is the first one, the first and last stamp, and whether the stamps increase
  strictly in the bag's order (then sorting and dropping repeats change nothing; otherwise the bag
  is read whole, the reason noted).
- **Pass 2** (:class:`PoseCarry`): the pose messages are gathered as they come, interleaved with
  the IMU's, and each IMU chunk is slerped onto once the carry holds a pose stamped after the
  chunk's last sample (or every pose is read): the window from the last pose strictly before the
  chunk's first sample (the topic's first pose if none is) to the first pose after its last, at
  least two poses. Slerp is computed per
  sample from the two poses around it (scipy's ``Slerp``: the interval's relative rotation and the
  fraction of its time), so the window gives the same bits as the whole topic; outside the topic's
  time range the ends are held and the samples invalid, as there. The carry holds the poses between
  two chunks plus the topic's lag behind the IMU in the bag's order.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from filters.conventions import attitude_to_ours
from testbench.recording.ingest import interpolate_reference
from testbench.recording.ingest_ros import pose_row, stamp_ns

#: Pose messages gathered into one block of pass 1.
POSE_BLOCK = 1 << 12


@dataclass
class PoseScan:
    """Pass 1's statistics of the reference topic ``topic`` (module docstring)."""

    topic: str
    msgtype: str
    time: str
    count: int = 0
    first_bad: int | None = None  # the first message not finite or not a unit quaternion
    first: NDArray[np.float64] | None = None
    constant: bool = True
    increasing: bool = True
    first_stamp: int | None = None
    last_stamp: int | None = None
    _rows: list[tuple[float, float, float, float]] = field(default_factory=list)
    _stamps: list[int] = field(default_factory=list)

    def add(self, msg: Any, log_ns: int) -> None:
        self._rows.append(pose_row(self.msgtype, msg))
        self._stamps.append(stamp_ns(msg) if self.time == "header" else int(log_ns))
        if len(self._rows) == POSE_BLOCK:
            self.flush()

    def flush(self) -> None:
        if not self._rows:
            return
        q = np.asarray(self._rows, dtype=np.float64).reshape(-1, 4)
        t = np.asarray(self._stamps, dtype=np.int64)
        self._rows, self._stamps = [], []
        bad = ~np.isfinite(q).all(axis=1) | (np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-3)
        if self.first_bad is None and np.any(bad):
            self.first_bad = self.count + int(np.argmax(bad))
        if self.first is None:
            self.first = q[0].copy()
        self.constant = self.constant and bool(np.all(q == self.first))
        joined = t if self.last_stamp is None else np.concatenate([[self.last_stamp], t])
        self.increasing = self.increasing and bool(np.all(np.diff(joined) > 0))
        if self.first_stamp is None:
            self.first_stamp = int(t[0])
        self.last_stamp = int(t[-1])
        self.count += len(t)


class PoseCarry:
    """Pass 2's poses (normalised as the whole-file reader normalises them) carried between IMU chunks."""

    def __init__(self, scan: PoseScan, body: str, nav: str) -> None:
        self.scan, self.body, self.nav = scan, body, nav
        self.t: list[int] = []
        self.q: list[NDArray[np.float64]] = []
        self.read = 0

    def add(self, msg: Any, log_ns: int) -> None:
        q = np.asarray([pose_row(self.scan.msgtype, msg)], dtype=np.float64)
        self.q.append(q[0] / np.linalg.norm(q, axis=1)[0])
        self.t.append(stamp_ns(msg) if self.scan.time == "header" else int(log_ns))
        self.read += 1

    def ready(self, last: int) -> bool:
        """Whether the chunk ending at stamp ``last`` can be slerped onto (module docstring): every
        pose read, or two carried and the last after ``last``."""
        return self.read == self.scan.count or (len(self.t) >= 2 and self.t[-1] > last)

    def on(self, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
        """The reference on the chunk's stamps ``t_ns`` in our frames, NaN outside the topic's range
        (as the whole-file reader's Recording); the poses before the next window are let go."""
        stamps = np.asarray(self.t, dtype=np.int64)
        n = len(stamps)
        # the last pose strictly before the first sample (scipy's Slerp puts a sample on pose k on
        # the interval k-1..k at fraction 1: a window starting at pose k would give it pose k's bits)
        j0 = max(int(np.searchsorted(stamps, t_ns[0], side="left")) - 1, 0)
        after = int(np.searchsorted(stamps, t_ns[-1], side="right"))  # the poses at or before the last
        j1 = min(after + 1, n)
        if n >= 2:  # two poses at least, as the whole topic has (one pose: held, as there)
            j0 = min(j0, n - 2)
            j1 = max(j1, j0 + 2)
        q_ref, valid = interpolate_reference(t_ns, stamps[j0:j1], np.asarray(self.q[j0:j1]))
        q = attitude_to_ours(q_ref, self.body, self.nav)
        q[~valid] = np.nan
        keep = min(max(after - 1, 0), max(n - 2, 0))  # the next chunk's window starts there or later
        del self.t[:keep], self.q[:keep]
        return q


def carried(
    blocks: Iterator[Any], carry: PoseCarry, stamps: Any
) -> Iterator[tuple[Any, NDArray[np.float64]]]:
    """The IMU chunks ``blocks`` (read as the poses arrive into ``carry``) with the reference on
    each, in order, each as soon as the carry can give it; ``stamps(block)`` a chunk's stamps."""
    pending: list[Any] = []
    for block in blocks:
        pending.append(block)
        while pending and carry.ready(int(stamps(pending[0])[-1])):
            head = pending.pop(0)
            yield head, carry.on(stamps(head))
    for head in pending:  # every pose read: the rest can be given
        yield head, carry.on(stamps(head))
