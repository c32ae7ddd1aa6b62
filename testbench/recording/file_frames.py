"""The frames of a testbench file's messages (issue 24, item 2): :class:`FileFrames` and its
metadata record :data:`FRAMES_METADATA` (part of the channel contract,
:mod:`testbench.recording.channels`, which re-exports these names).

Like the contract it imports nothing of ``filters`` or the rest of ``testbench``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

#: ``frame_id`` of the body-frame messages of a file in our frames
#: (:data:`testbench.recording.channels.IMU_FRAME`).
IMU_FRAME = "imu"

#: Metadata record naming the frames a file's messages are in (:class:`FileFrames`), written first
#: in every file: a simulation is in ours, a processed recording in its input's.
FRAMES_METADATA = "testbench.frames"
#: Its keys.
META_BODY_FRAME = "body_frame"
META_NAV_FRAME = "nav_frame"
META_IMU_FRAME_ID = "imu_frame_id"
META_FRAMES = "frames"

_BODY_TEXT = {
    "rfu": "rfu (ours: x right, y forward, z up)",
    "flu": "flu (ROS REP-103: x forward, y left, z up)",
    "frd": "frd (aerospace: x forward, y right, z down)",
}
_NAV_TEXT = {"enu": "enu (x east, y north, z up)", "ned": "ned (x north, y east, z down)"}
_EULER_TEXT = {
    "rfu": "roll about body y, pitch about body x, heading about z (paper eq. (6)-(7))",
    "flu": "roll about x, pitch about y, yaw about z, C = Rz Ry Rx (REP-103 roll/pitch/yaw)",
    "frd": "roll about x, pitch about y, yaw about z, C = Rz Ry Rx (aerospace 3-2-1)",
}


@dataclass(frozen=True)
class FileFrames:
    """The frames of a file's messages (metadata record :data:`FRAMES_METADATA`).

    Every body vector (``/imu/raw``, ``/gyro/*``, ``gyro_bias``, ``/imu/<estimator>/data``) is in body
    frame :attr:`body` (:data:`filters.conventions.BODY_FRAMES`), every attitude (``/tf``,
    ``/attitude/*``, the Imu orientations) is ``q_body^nav`` of that body in nav frame :attr:`nav`,
    and the ``*_deg`` Euler fields follow that body frame's convention
    (:func:`filters.conventions.euler_in_frame`). ``imu_frame_id`` is the ``header.frame_id`` of
    the body-frame messages. A simulation is in ours (``rfu``, ``enu``, ``imu``); a processed
    recording in its input's (REP-103 for a ROS bag, ``imu_link`` or whatever its messages say).
    """

    body: str = "rfu"
    nav: str = "enu"
    imu_frame_id: str = IMU_FRAME

    @property
    def ours(self) -> bool:
        """Whether these are the testbench's own frames (then nothing is converted)."""
        return self.body in ("rfu", "ours") and self.nav == "enu"

    def metadata(self) -> dict[str, str]:
        """The :data:`FRAMES_METADATA` record of these frames (with a sentence for a human reader)."""
        text = (
            f"body {_BODY_TEXT.get(self.body, self.body)}; nav {_NAV_TEXT.get(self.nav, self.nav)}; "
            f"quaternions q_body^nav; Euler angles {_EULER_TEXT.get(self.body, '')}; "
            f"IMU frame_id {self.imu_frame_id}"
        )
        return {
            META_BODY_FRAME: self.body,
            META_NAV_FRAME: self.nav,
            META_IMU_FRAME_ID: self.imu_frame_id,
            META_FRAMES: text,
        }

    @classmethod
    def of(cls, metadata: Mapping[str, str]) -> FileFrames:
        """The frames a :data:`FRAMES_METADATA` record names (ours when the file has none: older files)."""
        return cls(
            metadata.get(META_BODY_FRAME) or "rfu",
            metadata.get(META_NAV_FRAME) or "enu",
            metadata.get(META_IMU_FRAME_ID) or IMU_FRAME,
        )
