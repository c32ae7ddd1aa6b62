"""A Mahony-style attitude filter (explicit complementary filter on SO(3)) in plain numpy.

It is written the way a ROS user writes one: body frame REP-103 (x forward, y left, z up),
navigation frame ENU, quaternions scalar last ``[x, y, z, w]`` rotating body vectors into the
navigation frame. It says so in four attributes, and the testbench maps its data accordingly.

Per sample (``dt`` s, the interval since the previous sample): the error between the measured and
the predicted up direction drives a proportional and an integral (gyro bias) correction of the
rate, then the quaternion is advanced by the exact exponential of the corrected rate averaged over
the interval (the trapezoid rule: a gyro sample is the rate at its instant, not over the interval
before it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MahonyFilter"]


class MahonyFilter:
    """``MahonyFilter(kp=1.0, ki=0.1)``; ``run(gyro, accel, dt)`` -> an object with ``quaternion``
    (N, 4) ``[x, y, z, w]`` and ``bias`` (N, 3) rad/s; the state carries over between calls."""

    body_frame = "flu"
    nav_frame = "enu"
    quaternion_order = "xyzw"
    quaternion_maps = "body_to_nav"

    def __init__(self, kp: float = 1.0, ki: float = 0.1) -> None:
        self.kp = float(kp)
        self.ki = float(ki)
        self.q: np.ndarray | None = None  # [w, x, y, z] inside
        self.b = np.zeros(3)
        self.last_gyro: np.ndarray | None = None

    @staticmethod
    def _from_accel(a: np.ndarray) -> np.ndarray:
        """The quaternion that tilts z onto the measured up direction (heading 0)."""
        u = a / np.linalg.norm(a)
        z = np.array([0.0, 0.0, 1.0])
        axis = np.cross(u, z)
        s = np.linalg.norm(axis)
        if s < 1e-12:
            return np.array([1.0, 0.0, 0.0, 0.0])
        ang = np.arctan2(s, u @ z)
        return np.concatenate([[np.cos(ang / 2)], np.sin(ang / 2) * axis / s])

    def run(self, gyro, accel, dt):
        gyro = np.asarray(gyro, dtype=float)
        accel = np.asarray(accel, dtype=float)
        n = len(gyro)
        dts = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
        out_q = np.empty((n, 4))
        out_b = np.empty((n, 3))
        for k in range(n):
            if self.q is None:
                self.q = self._from_accel(accel[k])
                self.last_gyro = gyro[k]
            w, x, y, z = self.q
            # predicted up direction in the body frame: third row of C_b^n
            v = np.array([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z])
            a = accel[k] / np.linalg.norm(accel[k])
            e = np.cross(a, v)
            self.b = self.b - self.ki * e * dts[k]
            rate = 0.5 * (gyro[k] + self.last_gyro)  # trapezoid over the interval
            self.last_gyro = gyro[k]
            omega = rate - self.b + self.kp * e
            ang = np.linalg.norm(omega) * dts[k]
            if ang > 0:
                axis = omega / np.linalg.norm(omega)
                dq = np.concatenate([[np.cos(ang / 2)], np.sin(ang / 2) * axis])
                p = self.q
                self.q = np.array(
                    [
                        p[0] * dq[0] - p[1:] @ dq[1:],
                        *(p[0] * dq[1:] + dq[0] * p[1:] + np.cross(p[1:], dq[1:])),
                    ]
                )
                self.q /= np.linalg.norm(self.q)
            out_q[k] = self.q[[1, 2, 3, 0]]
            out_b[k] = self.b
        return _Result(out_q, out_b)


class _Result:
    def __init__(self, quaternion: np.ndarray, bias: np.ndarray) -> None:
        self.quaternion = quaternion
        self.bias = bias
