"""Shared machinery of the sink experts: gripper orientation control (finger axis and tilt),
phase bookkeeping with stall detection, arm moves with torso control, and base driving."""
from __future__ import annotations

import mujoco
import numpy as np

from clo.demos.experts import base_xy, finger_axis, forward_dir, move_action, torso_action, world_to_base
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.spec import neutral_action

ROT_SCALE = 0.5          # radians per unit of rotation action
BASE_SPEED_GAIN = 2.0    # extra base velocity action per metre of position error


def desired_rotation(env: KitchenEnv, finger_dir, tilt: float = 0.0) -> np.ndarray:
    """Grip-site rotation: pointing down, tilted by ``tilt`` rad towards the robot's forward
    direction, with the finger axis along +-finger_dir (the sign closer to the current axis)."""
    f = np.array([finger_dir[0], finger_dir[1], 0.0], dtype=float)
    f /= np.linalg.norm(f)
    if f @ finger_axis(env) < 0:
        f = -f
    z = np.cos(tilt) * np.array([0.0, 0.0, -1.0]) + np.sin(tilt) * forward_dir(env)
    x = -(f - (f @ z) * z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def orient_action(env: KitchenEnv, a: np.ndarray, finger_dir, tilt: float = 0.0, gain: float = 1.0,
                  max_speed: float = 0.6) -> np.ndarray:
    """Fill a[3:6] to turn the gripper towards :func:`desired_rotation`."""
    cur = env.eef_xmat()
    # The grip site's x axis points opposite the finger axis (left - right finger) and z down.
    err = desired_rotation(env, finger_dir, tilt) @ cur.T
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, err.reshape(9))
    if q[0] < 0:
        q = -q
    angle = 2 * np.arccos(np.clip(q[0], -1.0, 1.0))
    axis = q[1:] / (np.linalg.norm(q[1:]) + 1e-12)
    rotvec = world_to_base(env, axis * angle)
    a[3:6] = np.clip(gain * rotvec / ROT_SCALE, -max_speed, max_speed)
    return a


def orient_error(env: KitchenEnv, finger_dir, tilt: float = 0.0) -> float:
    """Rotation angle (rad) from the current grip-site rotation to :func:`desired_rotation`."""
    cur = env.eef_xmat()
    err = desired_rotation(env, finger_dir, tilt) @ cur.T
    return float(np.arccos(np.clip((np.trace(err) - 1) / 2, -1.0, 1.0)))


class SinkExpertBase:
    """Shared machinery: phase bookkeeping, stall detection, arm moves with orientation and torso
    control, and base driving."""

    tilt = 0.0    # gripper tilt towards the robot's forward direction (rad)
    torso = 0.0   # torso height the expert holds (raising the shoulder extends the reach at counter height)

    def __init__(self, env: KitchenEnv):
        self.env = env
        self.phase = "approach"
        self.t = 0
        self._recent: list[np.ndarray] = []
        self._phase_steps = 0

    def stalled(self, eef: np.ndarray, window: int = 15, tol: float = 0.002) -> bool:
        """True when the end effector has moved less than tol over the last window steps."""
        self._recent = (self._recent + [eef])[-window:]
        return len(self._recent) == window and np.linalg.norm(self._recent[-1] - self._recent[0]) < tol

    def drive_action(self, goal_xy, gripper: float) -> np.ndarray:
        """Drive the mobile base towards a task-frame xy goal. The base velocity acts in arm mode too;
        arm mode ([11] = -1) is kept so that the arm's goal is re-anchored at its achieved pose every
        step (in base mode the OSC keeps a remembered goal, which a state replay cannot restore)."""
        a = neutral_action()
        a[6] = gripper
        b = base_xy(self.env)
        err = world_to_base(self.env, np.array([goal_xy[0] - b[0], goal_xy[1] - b[1], 0.0]))
        # the base barely moves for commands below ~0.3 (joint friction): use a floor on the speed
        e = err[:2]
        a[7:9] = np.where(np.abs(e) > 0.008, np.sign(e) * np.clip(0.4 + BASE_SPEED_GAIN * np.abs(e), 0.4, 0.8), 0.0)
        a[10] = torso_action(self.env, self.torso)
        return a

    def goto(self, phase: str) -> None:
        self.phase = phase
        self._recent = []
        self._phase_steps = 0

    def move(self, target, gripper: float, finger_dir=(1.0, 0.0), gain: float = 1.5, max_speed: float = 1.0):
        a = move_action(self.env, target, gripper=gripper, gain=gain, max_speed=max_speed)
        a[10] = torso_action(self.env, self.torso)
        return orient_action(self.env, a, finger_dir, self.tilt)

    def act(self) -> np.ndarray:
        self.t += 1
        self._phase_steps += 1
        return self._act()

    def _act(self) -> np.ndarray:
        raise NotImplementedError


