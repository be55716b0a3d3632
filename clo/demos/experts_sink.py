"""Scripted experts for the sink tasks (privileged state: joint values, site and body positions).

Same style as :class:`clo.demos.experts.OpenDrawerExpert`: a phase machine over ``move_action``
with stall detection. Besides the arm position deltas the experts use the rotation deltas
([3:6], to keep the gripper vertical and turn the finger axis) and, when the object or the
container stands out of the arm's reach, the mobile base (forward/side velocity [7:9], kept in
arm mode) and the torso ([10]).
"""
from __future__ import annotations

import mujoco
import numpy as np

from clo.demos.experts import base_xy, grasp_finger_axis, move_action, torso_action, world_to_base
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.spec import neutral_action

ROT_SCALE = 0.5          # radians per unit of rotation action
BASE_SPEED_GAIN = 2.0    # extra base velocity action per metre of position error
FAUCET_REACH = 0.72      # the faucet experts drive forward until the knob is this far ahead (y)
MAX_BASE_Y = -0.27       # ... but keep the base front >= 0.10 m from the counter (base at y <= -0.27)
REACH = 0.72             # horizontal distance from the base origin the pick-place experts reach without driving


def _finger_axis(env: KitchenEnv) -> np.ndarray:
    d = env.sim.data
    v = np.array(d.get_body_xpos("gripper0_right_leftfinger")) - np.array(d.get_body_xpos("gripper0_right_rightfinger"))
    v[2] = 0.0
    return v / (np.linalg.norm(v) + 1e-9)


def _forward(env: KitchenEnv) -> np.ndarray:
    """The robot's forward direction in the world (horizontal unit vector)."""
    x = np.array(env.sim.data.get_body_xmat("robot0_base")).reshape(3, 3)[:, 0]
    x[2] = 0.0
    return x / np.linalg.norm(x)


def desired_rotation(env: KitchenEnv, finger_dir, tilt: float = 0.0) -> np.ndarray:
    """Grip-site rotation: pointing down, tilted by ``tilt`` rad towards the robot's forward
    direction, with the finger axis along +-finger_dir (the sign closer to the current axis)."""
    f = np.array([finger_dir[0], finger_dir[1], 0.0], dtype=float)
    f /= np.linalg.norm(f)
    if f @ _finger_axis(env) < 0:
        f = -f
    z = np.cos(tilt) * np.array([0.0, 0.0, -1.0]) + np.sin(tilt) * _forward(env)
    x = -(f - (f @ z) * z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def orient_action(env: KitchenEnv, a: np.ndarray, finger_dir, tilt: float = 0.0, gain: float = 1.0,
                  max_speed: float = 0.6) -> np.ndarray:
    """Fill a[3:6] to turn the gripper towards :func:`desired_rotation`."""
    cur = np.array(env.sim.data.get_site_xmat("gripper0_right_grip_site")).reshape(3, 3)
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
    cur = np.array(env.sim.data.get_site_xmat("gripper0_right_grip_site")).reshape(3, 3)
    err = desired_rotation(env, finger_dir, tilt) @ cur.T
    return float(np.arccos(np.clip((np.trace(err) - 1) / 2, -1.0, 1.0)))


class _SinkExpert:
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
        """Drive the mobile base towards a world xy goal. The base velocity acts in arm mode too;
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


class _FaucetExpert(_SinkExpert):
    """Turn the finger axis along y (across the lever). On: grasp the knob and lift it along its
    arc. Off: straddle the knob with the open fingers and press it down with the palm."""

    direction = 0.0  # +1 lift (on), -1 press (off)
    tilt = 0.2       # as in the start pose: the far faucet is easier to reach with a forward tilt
    torso = 0.15

    def _act(self) -> np.ndarray:
        env = self.env
        st = env.task_state()
        knob = np.array(st["knob_pos"])
        eef = env.eef_pos()
        fdir = (0.0, 1.0)
        r = env.sink.knob_radius
        above = knob + np.array([0.0, 0.0, 0.055])
        if self.phase == "approach" and self.t == 1:
            # the faucet stands at the back of the sink: if it is far, drive a little closer
            b = base_xy(env)
            self.base_goal = np.array([b[0], min(MAX_BASE_Y, knob[1] - FAUCET_REACH)])
            if self.base_goal[1] > b[1] + 0.01:
                self.goto("drive")
        if self.phase == "drive":
            if abs(base_xy(env)[1] - self.base_goal[1]) < 0.01 or self._phase_steps > 60:
                self.goto("approach")
            return self.drive_action(self.base_goal, -1.0)
        if self.phase == "approach":
            xy_ok = np.linalg.norm((eef - above)[:2]) < 0.006 and abs(eef[2] - above[2]) < 0.015
            if xy_ok and orient_error(env, fdir, self.tilt) < 0.08:
                self.goto("descend")
            return self.move(above, -1.0, fdir, gain=1.5)
        if self.direction > 0:
            # lift: the open fingers close on the knob from its front and back (the pinch axis is
            # the hinge axis, so the knob turns freely in the grip), then the hand lifts it
            if self.phase == "descend":
                if np.linalg.norm(eef - knob) < 0.006:
                    self.goto("grasp")
                elif self._phase_steps > 20 and self.stalled(eef):
                    # landed on the knob instead of around it: back up and line up again
                    self.goto("approach" if eef[2] > knob[2] + 0.01 else "grasp")
                return self.move(knob, -1.0, fdir, gain=1.2, max_speed=0.6)
            if self.phase == "grasp":
                if self._phase_steps >= 10:
                    self.goto("push")
                return self.move(knob, 1.0, fdir, gain=1.0, max_speed=0.3)
            if eef[2] > knob[2] + 0.03 and self._phase_steps > 10:
                self.goto("approach")  # the knob slipped out of the grip: open and try again
            target = knob + np.array([0.0, 0.0, 0.05])
            return self.move(target, 1.0, fdir, gain=1.0, max_speed=0.5)
        # press: lower the palm onto the knob top and keep pressing down
        if self.phase == "descend":
            near = knob + np.array([0.0, 0.0, 0.045 + r])
            if np.linalg.norm(eef - near) < 0.01:
                self.goto("push")
            return self.move(near, -1.0, fdir, gain=1.2, max_speed=0.6)
        target = knob + np.array([0.0, 0.0, -0.06])
        return self.move(target, -1.0, fdir, gain=1.0, max_speed=0.5)


class TurnOnSinkFaucetExpert(_FaucetExpert):
    direction = 1.0
    tilt = 0.0  # the knob is low at q = 0; a vertical hand keeps both fingertips level with it


class TurnOffSinkFaucetExpert(_FaucetExpert):
    direction = -1.0


class _PickPlaceExpert(_SinkExpert):
    """Approach above the object, descend, close, lift, (drive the base if the goal is out of
    reach), carry, lower, open, retreat upwards until the gripper is > 0.25 m from the object."""

    carry_clear = 0.10  # object bottom above the worktop while carrying

    def __init__(self, env: KitchenEnv):
        super().__init__(env)
        self.spec = next(o for o in env.layout.objects if o.name == "obj")
        self.hh = self.spec.half_height
        self.place = None
        self.base_goal = None
        self.fdir = None

    # subclasses provide these
    def slide_target(self, obj: np.ndarray) -> np.ndarray | None:
        """Where to move the grasped object (centre) before lifting it; None: lift straight up."""
        return None

    def place_target(self) -> np.ndarray:
        raise NotImplementedError

    def place_height(self) -> float:
        raise NotImplementedError

    def base_goal_for(self, p: np.ndarray) -> np.ndarray | None:
        """Base xy to drive to so that world point p is within reach (None: no driving needed).
        The base moves forward (never closer than MAX_BASE_Y) and sideways towards p."""
        b = base_xy(self.env)
        d = p[:2] - b
        if np.hypot(*d) <= REACH:
            return None
        gy = float(np.clip(p[1] - 0.60, b[1], MAX_BASE_Y))
        room = np.sqrt(max((REACH - 0.04) ** 2 - (p[1] - gy) ** 2, 0.0))
        gx = float(p[0] - np.sign(d[0]) * min(abs(d[0]), room))
        return np.array([gx, gy])

    def grasp_axis(self) -> tuple[float, float]:
        """Finger axis for the grasp: world x for round objects; for a box, the box axis (x or y)
        closest to world x whose half-size fits between the fingers."""
        if self.spec.shape != "box":
            axis = grasp_finger_axis(self.env, "obj")  # a mug: fingers clear of the handle
            return (1.0, 0.0) if axis is None else (float(axis[0]), float(axis[1]))
        w, x, y, z = self.env.sim.data.get_body_xquat(self.env.objects[self.env._obj_index("obj")].root_body)
        yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        axes = [(np.array([np.cos(yaw), np.sin(yaw)]), self.spec.size[0]),
                (np.array([-np.sin(yaw), np.cos(yaw)]), self.spec.size[1])]
        axes = [a for a in axes if a[1] <= 0.032] or axes
        best = max(axes, key=lambda a: abs(a[0][0]))[0]
        return (float(best[0]), float(best[1]))

    def move(self, target, gripper: float, finger_dir=None, gain: float = 1.5, max_speed: float = 1.0):
        if finger_dir is None:
            if self.fdir is None or self.phase in ("approach", "descend"):
                self.fdir = self.grasp_axis()
            finger_dir = self.fdir
        return super().move(target, gripper, finger_dir, gain, max_speed)

    def finger_gap(self) -> float:
        return float(self.env.sim.data.get_joint_qpos("gripper0_right_finger_joint1"))

    def _act(self) -> np.ndarray:
        env = self.env
        eef = env.eef_pos()
        obj = env.obj_pos("obj")
        top = env.sink.top_z
        # the palm sits ~0.035 m above the grip site: grip tall objects near their top
        grasp_z = max(obj[2] - 0.005, obj[2] + self.hh - 0.038)
        carry_z = top + self.hh + self.carry_clear  # object centre height while carrying
        if self.phase == "approach":
            if self.base_goal is None:
                goal = self.base_goal_for(obj)
                self.base_goal = False if goal is None else goal
                if goal is not None:
                    self.goto("drive_to_obj")
                    return self.drive_action(goal, -1.0)
            above = np.array([obj[0], obj[1], max(obj[2] + self.hh + 0.05, grasp_z + 0.06)])
            xy_err = np.linalg.norm((eef - above)[:2])
            if xy_err < 0.005 and abs(eef[2] - above[2]) < 0.02 and orient_error(env, self.grasp_axis(), self.tilt) < 0.06:
                self.goto("descend")
            return self.move(above, -1.0, gain=1.5)
        if self.phase == "drive_to_obj":
            if np.linalg.norm(base_xy(env) - self.base_goal) < 0.01 or self._phase_steps > 120:
                self.goto("approach")
            return self.drive_action(self.base_goal, -1.0)
        if self.phase == "descend":
            target = np.array([obj[0], obj[1], grasp_z])
            if np.linalg.norm(eef - target) < 0.008:
                self.goto("close")
            elif self._phase_steps > 15 and self.stalled(eef):
                # stuck on the object's rim: line up again from above; else close where we are
                self.goto("approach" if eef[2] > grasp_z + 0.02 else "close")
            return self.move(target, -1.0, gain=1.2, max_speed=0.5)
        if self.phase == "close":
            if self._phase_steps >= 12:
                if self.finger_gap() < 0.004:  # closed on nothing: open and try again
                    self.goto("reopen")
                else:
                    self.grip_off = eef[2] - obj[2]
                    self.lift_xy = eef[:2].copy()
                    slide = self.slide_target(obj)
                    if slide is not None:
                        self.lift_xy = slide[:2]
                        self.slide_goal = slide + np.array([0.0, 0.0, self.grip_off])
                        self.goto("slide")
                    else:
                        self.goto("lift")
            return self.move(np.array([obj[0], obj[1], grasp_z]), 1.0, gain=1.0, max_speed=0.3)
        if self.phase == "reopen":
            if self._phase_steps >= 8:
                self.goto("approach")
            return self.move(eef + np.array([0.0, 0.0, 0.03]), -1.0, gain=1.0, max_speed=0.3)
        held = self.phase in ("slide", "lift", "drive_to_goal", "carry", "lower")
        if held and self.phase != "lower" and (eef[2] - obj[2]) > self.grip_off + 0.05:
            self.goto("reopen")  # dropped it on the way: pick it up again
            return self.move(eef, -1.0)
        if self.phase == "slide":
            # low over the basin floor, away from under the spout, before lifting out
            if np.linalg.norm(eef - self.slide_goal) < 0.015 or (self._phase_steps > 20 and self.stalled(eef)):
                self.goto("lift")
            return self.move(self.slide_goal, 1.0, gain=1.5, max_speed=0.6)
        if self.phase == "lift":
            target = np.array([self.lift_xy[0], self.lift_xy[1], carry_z + self.grip_off])
            if eef[2] > target[2] - 0.02:
                self.place = self.place_target()
                goal = self.base_goal_for(self.place)
                self.base_goal = goal
                self.goto("drive_to_goal" if goal is not None else "carry")
            return self.move(target, 1.0, gain=1.5, max_speed=0.8)
        if self.phase == "drive_to_goal":
            if np.linalg.norm(base_xy(env) - self.base_goal) < 0.01 or self._phase_steps > 120:
                self.goto("carry")
            return self.drive_action(self.base_goal, 1.0)
        if self.phase == "carry":
            target = np.array([self.place[0], self.place[1], carry_z + self.grip_off])
            if np.linalg.norm((eef - target)[:2]) < 0.012 and abs(eef[2] - target[2]) < 0.03:
                self.goto("lower")
            return self.move(target, 1.0, gain=1.5, max_speed=0.8)
        if self.phase == "lower":
            target = np.array([self.place[0], self.place[1], self.place_height() + self.grip_off])
            if np.linalg.norm(eef - target) < 0.008 or (self._phase_steps > 10 and self.stalled(eef, 8, 0.002)):
                self.goto("release")
            return self.move(target, 1.0, gain=1.2, max_speed=0.5)
        if self.phase == "release":
            if self._phase_steps >= 10:
                self.goto("retreat")
            return self.move(eef, -1.0, gain=0.5)
        target = np.array([eef[0], eef[1], max(obj[2] + 0.32, top + 0.30)])
        return self.move(target, -1.0, gain=1.5, max_speed=0.8)


class PickPlaceCounterToSinkExpert(_PickPlaceExpert):
    def place_target(self) -> np.ndarray:
        """A point in the front half of the basin, on the object's side, clear of the sink distractor."""
        env = self.env
        lo, hi = env.sink.basin_region()
        lo, hi = np.array(lo), np.array(hi)
        side = -1.0 if env.layout.meta["obj_side"] == "left" else 1.0
        r = self.spec.size[0]
        cx = (lo[0] + hi[0]) / 2
        x = cx + side * max(0.0, (hi[0] - lo[0]) / 2 - r - 0.06)
        y = lo[1] + r + 0.05
        return np.array([x, y, 0.0])

    def place_height(self) -> float:
        return self.env.sink.floor_z + self.hh + 0.02


class PickPlaceSinkToCounterExpert(_PickPlaceExpert):
    def slide_target(self, obj: np.ndarray) -> np.ndarray:
        """The object's x, near the basin's front wall, just above the floor: the wrist then clears
        the spout outlet, which hangs over the back of the basin, when lifting out."""
        lo, hi = self.env.sink.basin_region()
        r = np.hypot(*self.spec.size[:2]) if self.spec.shape == "box" else self.spec.size[0]
        return np.array([obj[0], max(lo[1] + r + 0.03, min(obj[1], lo[1] + 0.10)),
                         self.env.sink.floor_z + self.hh + 0.03])

    def place_target(self) -> np.ndarray:
        c = self.env.obj_pos("container")
        return np.array([c[0], c[1], 0.0])

    def place_height(self) -> float:
        c = next(o for o in self.env.layout.objects if o.name == "container")
        return self.env.obj_pos("container")[2] + c.half_height + self.hh + 0.005


SINK_EXPERTS = {
    "TurnOffSinkFaucet": TurnOffSinkFaucetExpert,
    "TurnOnSinkFaucet": TurnOnSinkFaucetExpert,
    "PickPlaceCounterToSink": PickPlaceCounterToSinkExpert,
    "PickPlaceSinkToCounter": PickPlaceSinkToCounterExpert,
}
