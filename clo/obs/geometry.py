"""Rotation conversions between MuJoCo's conventions and the observation's (quaternions ``xyzw``)."""
from __future__ import annotations

import mujoco
import numpy as np


def quat_wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.array([q[1], q[2], q[3], q[0]])


def mat_to_quat_xyzw(mat: np.ndarray) -> np.ndarray:
    """A 3x3 rotation matrix as a unit quaternion ``(x, y, z, w)``."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.asarray(mat, dtype=float).reshape(9))
    return quat_wxyz_to_xyzw(q)


def quat_xyzw_to_mat(q) -> np.ndarray:
    """A quaternion ``(x, y, z, w)`` as a 3x3 rotation matrix."""
    x, y, z, w = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
