"""The transform tree of the turntable: world -> base -> outer gimbal -> platform -> imu.

A :class:`FrameSpec` is one edge of the tree, fixed geometry plus an optional hinge. The MJCF loader
builds the list from the model (:func:`testbench.simulation.model.tf_frames`); the MCAP writer turns it
and the
recorded joint angles into ``foxglove.FrameTransform`` messages.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from filters.conventions import from_rotation, quat_multiply, rotation_class


@dataclass(frozen=True)
class FrameSpec:
    """Transform of ``child`` in ``parent``: ``T = (translation, rotation ⊗ exp(angle * axis))``.

    Attributes
    ----------
    parent, child : str
        Frame ids (``world``, ``base``, ``outer``, ``platform``, ``imu``).
    translation : (3,) float
        Child origin in the parent frame (m), constant.
    rotation : (4,) float
        Fixed part of the child's orientation in the parent frame, scalar first.
    joint : str or None
        Name of the hinge (``main`` / ``pitch``) that turns the child about ``axis``; None if fixed.
    axis : (3,) float
        Hinge axis in the child frame (unit vector); unused when ``joint`` is None.
    """

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    joint: str | None = None
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)

    def quaternions(self, angle: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """Child orientation in the parent (scalar first), for hinge angle(s) ``angle`` (rad)."""
        angle = np.atleast_1d(np.asarray(angle, dtype=np.float64))
        if self.joint is None:
            return np.tile(np.asarray(self.rotation, dtype=np.float64), (angle.size, 1))
        hinge = from_rotation(rotation_class().from_rotvec(angle[:, None] * np.asarray(self.axis)[None, :]))
        return quat_multiply(np.asarray(self.rotation, dtype=np.float64), hinge)
