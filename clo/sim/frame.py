"""The task frame: where a task's own coordinates sit in the world.

Tasks build their scenes in the task frame (x along the counter run of the task's fixture, the
fixture's front face at y = 0 facing -y, z up, the robot at y < 0 facing +y). The kitchen layout
places that frame in the world with a translation and a yaw about world z (multiples of 90
degrees in RoboCasa's axis-aligned kitchens). Pure numpy, no simulator.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _snap(v: float) -> float:
    """cos/sin of a multiple of 90 degrees exactly (0, +-1), so axis-aligned boxes stay aligned."""
    r = round(v)
    return float(r) if abs(v - r) < 1e-12 else float(v)


def yaw_matrix(yaw: float) -> np.ndarray:
    c, s = _snap(np.cos(yaw)), _snap(np.sin(yaw))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quat_yaw(quat_wxyz) -> float:
    """Yaw (ZYX Euler, about z) of a wxyz quaternion."""
    w, x, y, z = quat_wxyz
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def yaw_quat(yaw: float) -> np.ndarray:
    """The wxyz quaternion of a rotation by ``yaw`` about z."""
    return np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])


@dataclass(frozen=True)
class TaskFrame:
    """World pose of the task frame: origin ``pos`` (world) and ``yaw`` about world z."""

    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    rot: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "pos", tuple(float(v) for v in self.pos))
        object.__setattr__(self, "rot", yaw_matrix(self.yaw))

    @classmethod
    def from_pose(cls, pose) -> TaskFrame:
        """From a Layout's ``frame`` record ``[x, y, z, yaw]``."""
        x, y, z, yaw = (float(v) for v in pose)
        return cls((x, y, z), yaw)

    def pose(self) -> list[float]:
        return [*self.pos, float(self.yaw)]

    def to_world(self, vec) -> np.ndarray:
        """A direction (3-vector) from the task frame to the world."""
        return self.rot @ np.asarray(vec, dtype=float)

    def to_task(self, vec) -> np.ndarray:
        """A direction (3-vector) from the world to the task frame."""
        return self.rot.T @ np.asarray(vec, dtype=float)

    def point_to_world(self, p) -> np.ndarray:
        return self.rot @ np.asarray(p, dtype=float) + np.asarray(self.pos)

    def point_to_task(self, p) -> np.ndarray:
        return self.rot.T @ (np.asarray(p, dtype=float) - np.asarray(self.pos))

    def mat_to_task(self, mat) -> np.ndarray:
        """A world rotation matrix (3x3) expressed in the task frame."""
        return self.rot.T @ np.asarray(mat, dtype=float).reshape(3, 3)

    def xy_to_world(self, xy) -> list[float]:
        """A task-frame point on the floor (x, y) in world (x, y)."""
        return [float(v) for v in self.point_to_world([xy[0], xy[1], 0.0])[:2]]


IDENTITY = TaskFrame()
