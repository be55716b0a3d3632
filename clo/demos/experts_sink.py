"""Scripted experts for the sink tasks (privileged state: joint values, site and body positions).

Same style as :class:`clo.demos.experts.OpenDrawerExpert`: a phase machine over ``move_action``
with stall detection. Besides the arm position deltas the experts use the rotation deltas
([3:6], to keep the gripper vertical and turn the finger axis) and, when the object or the
container stands out of the arm's reach, the mobile base (forward/side velocity [7:9], kept in
arm mode) and the torso ([10]).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from clo.demos.experts import base_xy
from clo.demos.experts_knob import KnobTwistExpert
from clo.demos.experts_sink_base import SinkExpertBase, orient_error
from clo.demos.grasp import plan_grasp
from clo.sim.kitchen_env import KitchenEnv

FAUCET_REACH = 0.72      # the faucet experts drive forward until the knob is this far ahead (y)
MAX_BASE_Y = -0.27       # ... but keep the base front >= 0.10 m from the counter (base at y <= -0.27)
REACH = 0.72             # horizontal distance from the base origin the pick-place experts reach without driving


class _Now(NamedTuple):
    """What a pick-place phase reads this step: the end effector, the object, heights (world z)."""

    eef: np.ndarray
    obj: np.ndarray
    top: float       # worktop surface
    grasp_z: float   # grip-site height for the grasp
    carry_z: float   # object centre height while carrying


class _FaucetExpert(SinkExpertBase):
    """Turn the finger axis along y (across the lever). On: grasp the knob and lift it along its
    arc. Off: straddle the knob with the open fingers and press it down with the palm."""

    direction = 0.0  # +1 lift (on), -1 press (off)
    tilt = 0.2       # as in the start pose: the far faucet is easier to reach with a forward tilt
    torso = 0.15
    FDIR = (0.0, 1.0)  # finger axis along y, across the lever

    def _act(self) -> np.ndarray:
        env = self.env
        st = env.task_state()
        knob = np.array(st["knob_pos"])
        eef = env.eef_pos()
        if self.phase == "approach" and self.t == 1:
            self._plan_drive(knob)
        if self.phase == "drive":
            return self._drive()
        if self.phase == "approach":
            return self._approach(eef, knob)
        if self.direction > 0:
            return self._lift_knob(eef, knob)
        return self._press_knob(eef, knob)

    def _plan_drive(self, knob: np.ndarray) -> None:
        """The faucet stands at the back of the sink: if it is far, drive a little closer."""
        b = base_xy(self.env)
        self.base_goal = np.array([b[0], min(MAX_BASE_Y, knob[1] - FAUCET_REACH)])
        if self.base_goal[1] > b[1] + 0.01:
            self.goto("drive")

    def _drive(self) -> np.ndarray:
        if abs(base_xy(self.env)[1] - self.base_goal[1]) < 0.01 or self._phase_steps > 60:
            self.goto("approach")
        return self.drive_action(self.base_goal, -1.0)

    def _approach(self, eef: np.ndarray, knob: np.ndarray) -> np.ndarray:
        above = knob + np.array([0.0, 0.0, 0.055])
        xy_ok = np.linalg.norm((eef - above)[:2]) < 0.006 and abs(eef[2] - above[2]) < 0.015
        if xy_ok and orient_error(self.env, self.FDIR, self.tilt) < 0.08:
            self.goto("descend")
        return self.move(above, -1.0, self.FDIR, gain=1.5)

    def _lift_knob(self, eef: np.ndarray, knob: np.ndarray) -> np.ndarray:
        """On: the open fingers close on the knob from its front and back (the pinch axis is the
        hinge axis, so the knob turns freely in the grip), then the hand lifts it."""
        fdir = self.FDIR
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

    def _press_knob(self, eef: np.ndarray, knob: np.ndarray) -> np.ndarray:
        """Off: lower the palm onto the knob top and keep pressing down."""
        if self.phase == "descend":
            near = knob + np.array([0.0, 0.0, 0.045 + self.env.sink.knob_radius])
            if np.linalg.norm(eef - near) < 0.01:
                self.goto("push")
            return self.move(near, -1.0, self.FDIR, gain=1.2, max_speed=0.6)
        target = knob + np.array([0.0, 0.0, -0.06])
        return self.move(target, -1.0, self.FDIR, gain=1.0, max_speed=0.5)


class TurnOnSinkFaucetExpert(_FaucetExpert):
    direction = 1.0
    tilt = 0.0  # the knob is low at q = 0; a vertical hand keeps both fingertips level with it


class TurnOffSinkFaucetExpert(_FaucetExpert):
    direction = -1.0


class _FaucetKnobExpert(KnobTwistExpert):
    """A knob handle: drive closer like the lever experts, pinch the cap across y, twist."""

    torso = 0.15
    fdir = (0.0, 1.0)
    ON_Q, OFF_Q = 0.47, 0.15  # twist until the handle is this far on (lift) or back (off)
    REACH = 0.66              # the knob is lower than a lever's: drive until it is this far ahead
    BEYOND = 0.05             # base this far beyond the knob, away from the spout (along x)

    def knob_pos(self) -> np.ndarray:
        return self.env.site_pos(self.env.sink.knob_site)

    def knob_q(self) -> float:
        return self.env.handle_q()

    def done(self, q: float) -> bool:
        return q >= self.ON_Q if self.direction > 0 else q <= self.OFF_Q

    def base_goal(self, knob: np.ndarray):
        """Closer, and lined up with the knob a little beyond it, so that the forearm comes in
        from the front, clear of the spout (which stands beside the knob)."""
        b, side = base_xy(self.env), self.env.sink.knob_side
        goal = np.array([knob[0] + side * self.BEYOND, min(MAX_BASE_Y, knob[1] - self.REACH, b[1] + 0.15)])
        return goal if np.linalg.norm(goal - b) > 0.01 else None


class TurnOnFaucetKnobExpert(_FaucetKnobExpert):
    direction = 1.0


class TurnOffFaucetKnobExpert(_FaucetKnobExpert):
    direction = -1.0


def faucet_expert(lever: type, knob: type):
    """The expert for the case's handle type."""
    def make(env: KitchenEnv):
        return (knob if env.sink.handle_type == "knob" else lever)(env)
    make.__name__ = lever.__name__
    return make


class _PickPlaceExpert(SinkExpertBase):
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
        """Base xy to drive to so that task-frame point p is within reach (None: no driving needed).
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
        """Finger axis for the grasp (:mod:`clo.demos.grasp`: across a box side that fits, across
        a lying bottle's axis, clear of a mug's handle; otherwise the task frame's x)."""
        axis = plan_grasp(self.env, "obj").finger_axis
        return (float(axis[0]), float(axis[1]))

    def grasp_xy(self) -> np.ndarray:
        """Where the fingers close (xy): the middle of the grasp section (a lying bottle's body)."""
        return plan_grasp(self.env, "obj").point[:2]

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
        eef, obj, top = env.eef_pos(), env.obj_pos("obj"), env.sink.top_z
        # the palm sits ~0.035 m above the grip site: grip tall objects near their top
        grasp_z = max(obj[2] - 0.005, obj[2] + self.hh - 0.038)
        carry_z = top + self.hh + self.carry_clear  # object centre height while carrying
        now = _Now(eef, obj, top, grasp_z, carry_z)
        if self.phase in HELD_PHASES and self.phase != "lower" and (eef[2] - obj[2]) > self.grip_off + 0.05:
            self.goto("reopen")  # dropped it on the way: pick it up again
            return self.move(eef, -1.0)
        return PHASES.get(self.phase, _PickPlaceExpert._retreat)(self, now)

    # ------------------------------------------------------------ phases (one step each)
    def _approach(self, now: _Now) -> np.ndarray:
        if self.base_goal is None:
            goal = self.base_goal_for(now.obj)
            self.base_goal = False if goal is None else goal
            if goal is not None:
                self.goto("drive_to_obj")
                return self.drive_action(goal, -1.0)
        obj, eef = now.obj, now.eef
        above = np.r_[self.grasp_xy(), max(obj[2] + self.hh + 0.05, now.grasp_z + 0.06)]
        xy_err = np.linalg.norm((eef - above)[:2])
        if xy_err < 0.005 and abs(eef[2] - above[2]) < 0.02 and orient_error(self.env, self.grasp_axis(), self.tilt) < 0.06:
            self.goto("descend")
        return self.move(above, -1.0, gain=1.5)

    def _drive_to_obj(self, now: _Now) -> np.ndarray:
        if np.linalg.norm(base_xy(self.env) - self.base_goal) < 0.01 or self._phase_steps > 120:
            self.goto("approach")
        return self.drive_action(self.base_goal, -1.0)

    def _descend(self, now: _Now) -> np.ndarray:
        eef, grasp_z = now.eef, now.grasp_z
        target = np.r_[self.grasp_xy(), grasp_z]
        if np.linalg.norm(eef - target) < 0.008:
            self.goto("close")
        elif self._phase_steps > 15 and self.stalled(eef):
            # stuck on the object's rim: line up again from above; else close where we are
            self.goto("approach" if eef[2] > grasp_z + 0.02 else "close")
        return self.move(target, -1.0, gain=1.2, max_speed=0.5)

    def _close(self, now: _Now) -> np.ndarray:
        eef, obj = now.eef, now.obj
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
        return self.move(np.r_[self.grasp_xy(), now.grasp_z], 1.0, gain=1.0, max_speed=0.3)

    def _reopen(self, now: _Now) -> np.ndarray:
        if self._phase_steps >= 8:
            self.goto("approach")
        return self.move(now.eef + np.array([0.0, 0.0, 0.03]), -1.0, gain=1.0, max_speed=0.3)

    def _slide(self, now: _Now) -> np.ndarray:
        # low over the basin floor, away from under the spout, before lifting out
        if np.linalg.norm(now.eef - self.slide_goal) < 0.015 or (self._phase_steps > 20 and self.stalled(now.eef)):
            self.goto("lift")
        return self.move(self.slide_goal, 1.0, gain=1.5, max_speed=0.6)

    def _lift(self, now: _Now) -> np.ndarray:
        target = np.array([self.lift_xy[0], self.lift_xy[1], now.carry_z + self.grip_off])
        if now.eef[2] > target[2] - 0.02:
            self.place = self.place_target()
            goal = self.base_goal_for(self.place)
            self.base_goal = goal
            self.goto("drive_to_goal" if goal is not None else "carry")
        return self.move(target, 1.0, gain=1.5, max_speed=0.8)

    def _drive_to_goal(self, now: _Now) -> np.ndarray:
        if np.linalg.norm(base_xy(self.env) - self.base_goal) < 0.01 or self._phase_steps > 120:
            self.goto("carry")
        return self.drive_action(self.base_goal, 1.0)

    def _carry(self, now: _Now) -> np.ndarray:
        eef = now.eef
        target = np.array([self.place[0], self.place[1], now.carry_z + self.grip_off])
        if np.linalg.norm((eef - target)[:2]) < 0.012 and abs(eef[2] - target[2]) < 0.03:
            self.goto("lower")
        return self.move(target, 1.0, gain=1.5, max_speed=0.8)

    def _lower(self, now: _Now) -> np.ndarray:
        eef = now.eef
        target = np.array([self.place[0], self.place[1], self.place_height() + self.grip_off])
        if np.linalg.norm(eef - target) < 0.008 or (self._phase_steps > 10 and self.stalled(eef, 8, 0.002)):
            self.goto("release")
        return self.move(target, 1.0, gain=1.2, max_speed=0.5)

    def _release(self, now: _Now) -> np.ndarray:
        if self._phase_steps >= 10:
            self.goto("retreat")
        return self.move(now.eef, -1.0, gain=0.5)

    def _retreat(self, now: _Now) -> np.ndarray:
        eef = now.eef
        target = np.array([eef[0], eef[1], max(now.obj[2] + 0.32, now.top + 0.30)])
        return self.move(target, -1.0, gain=1.5, max_speed=0.8)


# The pick-place phase machine: phase -> its step (any other phase, i.e. "retreat", retreats).
PHASES = {name: getattr(_PickPlaceExpert, f"_{name}") for name in (
    "approach", "drive_to_obj", "descend", "close", "reopen", "slide", "lift", "drive_to_goal", "carry",
    "lower", "release")}
HELD_PHASES = ("slide", "lift", "drive_to_goal", "carry", "lower")  # the object is in the hand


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
    "TurnOffSinkFaucet": faucet_expert(TurnOffSinkFaucetExpert, TurnOffFaucetKnobExpert),
    "TurnOnSinkFaucet": faucet_expert(TurnOnSinkFaucetExpert, TurnOnFaucetKnobExpert),
    "PickPlaceCounterToSink": PickPlaceCounterToSinkExpert,
    "PickPlaceSinkToCounter": PickPlaceSinkToCounterExpert,
}
