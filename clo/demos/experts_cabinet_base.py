"""Shared machinery of the cabinet experts: gripper orientation (finger axis, tilt towards a
horizontal direction), base driving, and the phase-machine base class."""
from __future__ import annotations

import mujoco
import numpy as np

from clo.demos.experts import base_xy, finger_axis, forward_dir, move_action, torso_action, world_to_base
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.spec import neutral_action

ROT_SCALE = 0.5  # radians per unit of rotation action


# ------------------------------------------------------------------ helpers
def desired_rotation(env: KitchenEnv, finger_dir, tilt: float = 0.0, tilt_dir=None) -> np.ndarray:
    """Grip-site rotation: pointing down, the fingertips tilted by ``tilt`` rad towards the
    horizontal ``tilt_dir`` (default: the robot's forward direction), finger axis along
    +-finger_dir (the sign closer to the current axis)."""
    f = np.array([finger_dir[0], finger_dir[1], 0.0], dtype=float)
    f /= np.linalg.norm(f)
    if f @ finger_axis(env) < 0:
        f = -f
    if tilt_dir is None:
        td = forward_dir(env)
    else:
        td = np.array([tilt_dir[0], tilt_dir[1], 0.0]) / np.linalg.norm(tilt_dir[:2])
    z = np.cos(tilt) * np.array([0.0, 0.0, -1.0]) + np.sin(tilt) * td
    x = -(f - (f @ z) * z)  # the grip site's x axis points opposite the finger axis
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _rot_err(env: KitchenEnv, target: np.ndarray) -> np.ndarray:
    cur = env.eef_xmat()
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (target @ cur.T).reshape(9))
    if q[0] < 0:
        q = -q
    angle = 2 * np.arccos(np.clip(q[0], -1.0, 1.0))
    return q[1:] / (np.linalg.norm(q[1:]) + 1e-12) * angle


def orient_action(env: KitchenEnv, a: np.ndarray, finger_dir, tilt: float = 0.0, gain: float = 1.0,
                  max_speed: float = 0.6, tilt_dir=None) -> np.ndarray:
    """Fill a[3:6] to turn the gripper towards :func:`desired_rotation`."""
    rotvec = world_to_base(env, _rot_err(env, desired_rotation(env, finger_dir, tilt, tilt_dir)))
    a[3:6] = np.clip(gain * rotvec / ROT_SCALE, -max_speed, max_speed)
    return a


def orient_error(env: KitchenEnv, finger_dir, tilt: float = 0.0, tilt_dir=None) -> float:
    return float(np.linalg.norm(_rot_err(env, desired_rotation(env, finger_dir, tilt, tilt_dir))))


def drive_action(env: KitchenEnv, goal_xy, gripper: float, gain: float = 3.0, max_speed: float = 0.8) -> np.ndarray:
    """Drive the mobile base towards a task-frame xy goal; the arm holds its pose relative to the base.

    This stays in arm mode (a[11] = -1): the base follows a[7:10] in either mode, and a base-mode
    action right after ``KitchenEnv.restore`` (whose controller reset leaves robosuite's OSC goal in
    world coordinates, read as base-frame ones in base mode) would throw the arm off in replays."""
    a = neutral_action()
    a[6] = gripper
    err = world_to_base(env, np.array([goal_xy[0], goal_xy[1], 0.0]) - np.r_[base_xy(env), 0.0])
    a[7:9] = np.clip(gain * err[:2], -max_speed, max_speed)
    return a


def rot_z(v, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    v = np.asarray(v, dtype=float)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


class CabinetExpertBase:
    """Phase bookkeeping with stall detection, arm moves with orientation and torso control, and
    base drives (the goal taken when a drive phase starts)."""


    torso = 0.0
    tilt = 0.0
    tilt_dir = None  # horizontal direction the fingertips lean towards (None: robot forward)

    def __init__(self, env: KitchenEnv):
        self.env = env
        self.phase = "approach"
        self.t = 0
        self._recent: list[np.ndarray] = []
        self._phase_steps = 0
        self._goal = None  # base goal of the current drive phase

    def stalled(self, eef: np.ndarray, window: int = 15, tol: float = 0.002) -> bool:
        """True when the end effector has moved less than tol over the last window steps."""
        self._recent = (self._recent + [np.array(eef)])[-window:]
        return len(self._recent) == window and np.linalg.norm(self._recent[-1] - self._recent[0]) < tol

    def goto(self, phase: str) -> None:
        self.phase = phase
        self._recent = []
        self._phase_steps = 0
        self._goal = None

    def move(self, target, gripper: float, finger_dir=(1.0, 0.0), gain: float = 1.5, max_speed: float = 1.0,
             rot_speed: float = 0.6):
        a = move_action(self.env, target, gripper=gripper, gain=gain, max_speed=max_speed)
        a[10] = torso_action(self.env, self.torso)
        return orient_action(self.env, a, finger_dir, self.tilt, max_speed=rot_speed, tilt_dir=self.tilt_dir)

    def drive(self, goal_of) -> np.ndarray:
        """Drive the base to ``goal_of()`` (taken when the drive phase starts), then approach."""
        if self._goal is None:
            self._goal = goal_of()
        goal = self._goal
        if np.all(np.abs(base_xy(self.env) - goal) < 0.015) or self._phase_steps > 120:
            self.goto("approach")
        return drive_action(self.env, goal, -1.0, gain=8.0)

    def act(self) -> np.ndarray:
        self.t += 1
        self._phase_steps += 1
        return self._act()

    def _act(self) -> np.ndarray:
        raise NotImplementedError
