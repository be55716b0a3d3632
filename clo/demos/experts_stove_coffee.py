"""Scripted experts for the stove and coffee-machine tasks. They read privileged simulator state
(joint values, site, geom and body positions); policies never can.

- TurnOnStove: a front-face knob: the closed fingertips come down beside the target knob's lever
  fin and push it sideways, which twists the knob about its axis, until the knob is past 0.35
  rad; a knob on top of the slab: pinch its cap and twist the wrist. When the knob is too close
  to the base for the arm to fold down to it (Panda elbow limit), the base first backs off.
- CoffeeSetupMug: a forward-tilted top grasp of the mug (fingers across the mug, the hand behind
  and above it, so the hand stays in front of the dispenser head), drive the base when the mug
  is out of reach (base velocity in arm mode, see :func:`drive_action`), lift, carry, slide the
  mug in under the dispenser, lower, release, retreat.
- StartCoffeeMachine: a button on the head's front: fingertips tilted forward, line up in front
  of it, push until the latch flips; a button on top: fingertips down, press from above; then
  back off beyond 0.15 m.
"""
from __future__ import annotations

import numpy as np

from clo.demos.experts import base_xy, move_action, orient, rot_error, target_rot, torso_action, world_to_base
from clo.demos.experts_knob import KnobTwistExpert
from clo.demos.grasp import plan_grasp
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.spec import neutral_action

BASE_SPEED_GAIN = 3.0
REACH = 0.70             # horizontal distance from the base origin the experts work at without driving
MACHINE_LATERAL = 0.06   # CoffeeSetupMug: the base at most this far beside the receptacle (along x)


# ------------------------------------------------------------------ helpers
def drive_action(env: KitchenEnv, goal_xy, gripper: float) -> np.ndarray:
    """Base velocity towards a task-frame xy goal, zero arm deltas. Commands below ~0.25 barely move
    the base (wheel friction), so the command magnitude has a floor.

    The base moves in arm mode too (a[11] = -1), with the arm carried along. Base mode (a[11] > 0)
    is avoided on purpose: in it robosuite's OSC updates its goal from its previous *desired*
    goal, controller memory outside the MuJoCo state, so a state-by-state replay (which resets
    the controller goal to the achieved pose) diverges at the first base-mode step."""
    a = neutral_action()
    a[6] = gripper
    err = world_to_base(env, np.r_[np.asarray(goal_xy, float) - base_xy(env), 0.0])[:2]
    n = np.linalg.norm(err)
    if n > 1e-6:
        a[7:9] = err / n * float(np.clip(2 * BASE_SPEED_GAIN * n, 0.35, 1.0))
    return a


def back_off_goal(env: KitchenEnv, p: np.ndarray, min_reach: float):
    """Base position (task-frame xy) at least ``min_reach`` (horizontally) from p, backing straight
    off along the robot's heading; None when the base is far enough already."""
    b = base_xy(env)
    fwd = env.body_xmat("robot0_base")[:2, 0]
    d = p[:2] - b
    along = float(d @ fwd)
    lat = float(np.linalg.norm(d - along * fwd))
    need = np.sqrt(max(min_reach ** 2 - lat ** 2, 0.0))
    if along >= need - 0.005:
        return None
    return b - (need - along) * fwd


class _Expert:
    pitch = 0.0
    torso = 0.0

    def __init__(self, env: KitchenEnv):
        self.env = env
        self.phase = "approach"
        self.t = 0
        self._phase_steps = 0
        self._recent: list[np.ndarray] = []

    def goto(self, phase: str) -> None:
        self.phase = phase
        self._phase_steps = 0
        self._recent = []

    def stalled(self, eef, window: int = 15, tol: float = 0.002) -> bool:
        self._recent = (self._recent + [np.array(eef)])[-window:]
        return len(self._recent) == window and np.linalg.norm(self._recent[-1] - self._recent[0]) < tol

    def rot(self) -> np.ndarray:
        return target_rot(self.env, self.pitch)

    def move(self, target, gripper: float, gain: float = 1.5, max_speed: float = 1.0) -> np.ndarray:
        a = move_action(self.env, target, gripper=gripper, gain=gain, max_speed=max_speed)
        a[10] = torso_action(self.env, self.torso)
        return orient(self.env, a, self.rot())

    def rot_err(self) -> float:
        return float(np.linalg.norm(rot_error(self.env, self.rot())))

    def act(self) -> np.ndarray:
        self.t += 1
        self._phase_steps += 1
        return self._act()

    def _act(self) -> np.ndarray:
        raise NotImplementedError


# ------------------------------------------------------------------ stove
class TurnOnStoveExpert(_Expert):
    """Push the target knob's lever fin sideways with the closed fingertips until the knob is on."""

    pitch = 0.35      # fingertips ahead of the hand: the hand stays clear of the cooktop edge
    side = 0.042      # fingertip centre beside the fin centre before the push
    contact = 0.030   # fingertip height above the knob axis while pushing
    goal_q = 0.65     # push until the knob has turned this far
    MIN_REACH = 0.48  # closer than this (horizontally, base origin to fingertips) the elbow folds to its limit

    def __init__(self, env: KitchenEnv):
        super().__init__(env)
        st = env.task_state()
        knob = np.array(st["knob_pos"])
        base_x = base_xy(env)[0]
        # push towards the robot's centre line (the arm reaches across, not away)
        self.dir = 1.0 if base_x >= knob[0] else -1.0

    def base_goal_for(self, p: np.ndarray):
        return back_off_goal(self.env, p, self.MIN_REACH)

    def _act(self) -> np.ndarray:
        env = self.env
        st = env.task_state()
        knob = np.array(st["knob_pos"])
        fin_y = np.array(st["fin_tip_pos"])[1]
        q = abs(st["knob_q"])
        eef = env.eef_pos()
        start = np.array([knob[0] - self.dir * self.side, fin_y, knob[2] + self.contact])
        if self.phase == "approach" and self.t == 1:
            self.base_goal = self.base_goal_for(start)
            if self.base_goal is not None:
                self.goto("back_off")
        if self.phase == "back_off":  # too close to fold the arm down to the knob: back the base off
            if np.linalg.norm(self.base_goal - base_xy(env)) < 0.012 or self._phase_steps > 60:
                self.goto("approach")
            return drive_action(env, self.base_goal, 1.0)
        if self.phase == "approach":
            above = start + np.array([0.0, 0.0, 0.07])
            if np.linalg.norm(eef - above) < 0.015 and self.rot_err() < 0.08:
                self.goto("descend")
            return self.move(above, 1.0, gain=1.5)
        if self.phase == "descend":
            if np.linalg.norm(eef - start) < 0.006 or (self._phase_steps > 20 and self.stalled(eef)):
                self.goto("push")
            return self.move(start, 1.0, gain=1.2, max_speed=0.5)
        if self.phase == "push":
            if q >= self.goal_q:
                self.goto("retreat")
            elif self._phase_steps > 25 and self.stalled(eef, 12, 0.001):
                self.goto("approach")  # slipped over or got stuck: try again from above
            target = np.array([knob[0] + self.dir * 0.03, fin_y, knob[2] + self.contact])
            return self.move(target, 1.0, gain=1.0, max_speed=0.4)
        target = np.array([eef[0] - self.dir * 0.0, knob[1] - 0.10, knob[2] + 0.15])
        return self.move(target, 1.0, gain=1.5)


class TurnOnStoveTopKnobExpert(KnobTwistExpert):
    """A knob on top of the slab: pinch its cap (fingers along the knob row) and twist it
    counter-clockwise until it is past 0.35 rad (:mod:`clo.demos.experts_knob`)."""

    fdir = (1.0, 0.0)

    def knob_pos(self) -> np.ndarray:
        return self.env.site_pos(self.env.stove.knob_site(self.env.knob))

    def knob_q(self) -> float:
        return self.env.knob_q()

    def done(self, q: float) -> bool:
        return abs(q) >= TurnOnStoveExpert.goal_q

    def base_goal(self, knob: np.ndarray):
        return back_off_goal(self.env, knob, TurnOnStoveExpert.MIN_REACH)


def stove_expert(env: KitchenEnv):
    """The expert for the case's knob panel."""
    return (TurnOnStoveTopKnobExpert if env.stove.knob_panel == "top" else TurnOnStoveExpert)(env)


# ------------------------------------------------------------------ coffee machine
class CoffeeSetupMugExpert(_Expert):
    """Tilted top grasp, (drive,) lift, carry to a point in front of the dispenser, slide in,
    lower onto the drip tray, release, retreat backwards and up."""

    pitch = 0.6
    torso = 0.10
    grip_below_top = 0.014   # grip site below the mug top rim (the tilted hand touches the rim deeper)
    carry_clear = 0.04       # mug bottom above the worktop while carrying
    stage_back = 0.13        # staging point in front of the receptacle site
    GRASP_PHASES = ("approach", "drive_to_mug", "descend", "close")  # before the mug is held

    def __init__(self, env: KitchenEnv):
        super().__init__(env)
        self.hh = env.layout.meta["mug_half_height"]
        self.base_goal = None
        self.grip_yaw = 0.0   # the planned finger axis, from the robot's lateral axis (held once grasped)

    def rot(self) -> np.ndarray:
        """Pitched forward, the fingers along the planned axis (:mod:`clo.demos.grasp`: clear of
        the handle)."""
        if self.phase in self.GRASP_PHASES:
            lat = self.env.body_xmat("robot0_base")[:2, 1]
            axis = plan_grasp(self.env, "obj_mug").finger_axis
            a = np.arctan2(axis[1], axis[0]) - np.arctan2(lat[1], lat[0])
            self.grip_yaw = float((a + np.pi / 2) % np.pi - np.pi / 2)
        return target_rot(self.env, self.pitch, self.grip_yaw)

    def base_goal_for(self, p: np.ndarray):
        """Base x to drive to so that task-frame point p is within reach (None: no driving needed)."""
        d = p[:2] - base_xy(self.env)
        if np.hypot(*d) <= REACH:
            return None
        dx_max = np.sqrt(max(REACH ** 2 - d[1] ** 2, 0.05))
        return float(p[0] - np.sign(d[0]) * (dx_max - 0.05))

    def machine_goal(self, site: np.ndarray):
        """Base x for carrying the mug in: within reach of the receptacle and at most
        MACHINE_LATERAL beside it (further out the forearm crosses a wide head's front corner)."""
        b = float(base_xy(self.env)[0])
        goal = self.base_goal_for(site)
        x = b if goal is None else goal
        dx = float(site[0] - x)
        if abs(dx) > MACHINE_LATERAL:
            x = float(site[0] - np.sign(dx) * MACHINE_LATERAL)
        return None if abs(x - b) < 0.01 else x

    def drive_action(self, goal_x: float, gripper: float) -> np.ndarray:
        return drive_action(self.env, [goal_x, base_xy(self.env)[1]], gripper)

    def _drive(self, gripper: float, then: str) -> np.ndarray:
        if abs(base_xy(self.env)[0] - self.base_goal) < 0.012 or self._phase_steps > 80:
            self.goto(then)
        return self.drive_action(self.base_goal, gripper)

    def _act(self) -> np.ndarray:
        env = self.env
        eef = env.eef_pos()
        mug = env.mug_pos()
        site = env.receptacle_pos()
        top = env.layout.objects[0].pos[2] - self.hh  # worktop surface under the mug at step 0
        grasp = np.array([mug[0], mug[1], mug[2] + self.hh - self.grip_below_top])
        if self.phase in self.GRASP_PHASES:
            return self._grasp(eef, mug, grasp)
        off = eef[2] - mug[2]                            # measured: where the held mug actually hangs
        carry_z = top + self.carry_clear + self.hh + off
        return self._place(eef, mug, site, carry_z)

    def _grasp(self, eef: np.ndarray, mug: np.ndarray, grasp: np.ndarray) -> np.ndarray:
        """Approach (driving the base if the mug is out of reach), descend and close on the mug."""
        if self.phase == "approach":
            if self.base_goal is None:
                goal = self.base_goal_for(mug)
                self.base_goal = goal if goal is not None else False
                if goal is not None:
                    self.goto("drive_to_mug")
                    return self.drive_action(goal, -1.0)
            above = grasp + np.array([0.0, 0.0, 0.09])
            if np.linalg.norm(eef - above) < 0.012 and self.rot_err() < 0.06:
                self.goto("descend")
            return self.move(above, -1.0, gain=1.5)
        if self.phase == "drive_to_mug":
            return self._drive(-1.0, "approach")
        if self.phase == "descend":
            if np.linalg.norm(eef - grasp) < 0.006 or (self._phase_steps > 20 and self.stalled(eef)):
                self.goto("close")
            return self.move(grasp, -1.0, gain=1.2, max_speed=0.5)
        if self._phase_steps >= 12:  # close
            self.goto("lift")
        return self.move(grasp, 1.0, gain=1.0, max_speed=0.3)

    def _place(self, eef: np.ndarray, mug: np.ndarray, site: np.ndarray, carry_z: float) -> np.ndarray:
        """Lift, (drive,) carry out in front of the dispenser, slide in, lower, release, retreat."""
        if self.phase == "lift":
            return self._lift(eef, site, carry_z)
        if self.phase == "drive_to_machine":
            return self._drive(1.0, "out")
        if self.phase in ("out", "stage", "insert"):
            return self._carry_in(eef, mug, site, carry_z)
        return self._set_down(eef, mug, site)

    def _lift(self, eef: np.ndarray, site: np.ndarray, carry_z: float) -> np.ndarray:
        """Straight up to the carry height; then drive (if the machine is out of reach) or go out."""
        target = np.array([eef[0], eef[1], carry_z])
        if eef[2] > carry_z - 0.01:
            goal = self.machine_goal(site)
            self.base_goal = goal if goal is not None else False
            self.goto("drive_to_machine" if goal is not None else "out")
        return self.move(target, 1.0, gain=1.5, max_speed=0.6)

    def _carry_in(self, eef: np.ndarray, mug: np.ndarray, site: np.ndarray, carry_z: float) -> np.ndarray:
        """At the carry height: out (towards the robot, clear of the machine), to the staging point
        in front of the receptacle, then slide in until the mug is over the receptacle."""
        grip_off = eef - mug  # the held mug's offset from the grip site
        stage_y = site[1] - self.stage_back
        if self.phase == "out":   # come forward (towards the robot) clear of the machine
            target = np.array([eef[0], min(eef[1], stage_y), carry_z])
            if eef[1] < stage_y + 0.01:
                self.goto("stage")
            return self.move(target, 1.0, gain=1.5, max_speed=0.6)
        if self.phase == "stage":
            target = np.array([site[0] + grip_off[0], stage_y, carry_z])
            if np.linalg.norm(eef - target) < 0.012:
                self.goto("insert")
            return self.move(target, 1.0, gain=1.5, max_speed=0.6)
        target = np.array([site[0] + grip_off[0], site[1] + grip_off[1], carry_z])  # insert
        if np.linalg.norm((mug - site)[:2]) < 0.008 or (self._phase_steps > 30 and self.stalled(eef)):
            self.goto("lower")
        return self.move(target, 1.0, gain=1.2, max_speed=0.4)

    def _set_down(self, eef: np.ndarray, mug: np.ndarray, site: np.ndarray) -> np.ndarray:
        """Lower onto the drip tray, release, retreat backwards and up."""
        grip_off = eef - mug  # the held mug's offset from the grip site
        if self.phase == "lower":
            target = np.array([site[0] + grip_off[0], site[1] + grip_off[1], site[2] + self.hh + 0.004 + grip_off[2]])
            if np.linalg.norm(eef - target) < 0.005 or (self._phase_steps > 10 and self.stalled(eef, 8, 0.002)):
                self.goto("release")
            return self.move(target, 1.0, gain=1.0, max_speed=0.3)
        if self.phase == "release":
            if self._phase_steps >= 10:
                self.goto("retreat")
            return self.move(eef, -1.0, gain=0.5)
        target = np.array([eef[0], site[1] - 0.32, site[2] + 0.20])
        return self.move(target, -1.0, gain=1.5, max_speed=0.6)


class StartCoffeeMachineExpert(_Expert):
    """Fingertips tilted forward, line up in front of the start button, push until the latch
    flips, then back off beyond 0.15 m."""

    pitch = 0.6

    def _act(self) -> np.ndarray:
        env = self.env
        spec = env.coffee_machine
        btn = env.geom_pos(spec.start_button)
        front = btn - np.array([0.0, spec.button_half[1], 0.0])
        eef = env.eef_pos()
        if self.phase == "approach":
            out = front + np.array([0.0, -0.16, 0.0])
            if np.linalg.norm(eef - out) < 0.03:
                self.goto("align")
            return self.move(out, 1.0, gain=1.5)
        if self.phase == "align":
            pre = front + np.array([0.0, -0.06, 0.0])
            if env.turned_on:
                self.goto("retreat")
            elif np.linalg.norm(eef - pre) < 0.012 and self.rot_err() < 0.08:
                self.goto("press")
            return self.move(pre, 1.0, gain=1.5)
        if self.phase == "press":
            if env.turned_on:
                self.goto("retreat")
            elif self._phase_steps > 10 and self.stalled(eef, 10, 0.001):
                self.goto("align")
            return self.move(front + np.array([0.0, 0.03, 0.0]), 1.0, gain=1.0, max_speed=0.3)
        return self.move(front + np.array([0.0, -0.22, 0.06]), 1.0, gain=1.5)


class StartCoffeeTopButtonExpert(_Expert):
    """A button on top of the head: the closed fingertips pointing down, line up above it, press
    down until the latch flips, then back off up and towards the robot."""

    torso = 0.30  # the head's top is up to 1.42 m high

    def _act(self) -> np.ndarray:
        env = self.env
        btn = env.geom_pos(env.coffee_machine.start_button)
        top = btn + np.array([0.0, 0.0, env.coffee_machine.button_size[2]])
        eef = env.eef_pos()
        if env.turned_on and self.phase != "retreat":
            self.goto("retreat")
        if self.phase == "approach":
            pre = top + np.array([0.0, 0.0, 0.05])
            # a tall machine's top is near the arm's height limit: aligned in xy is enough
            if np.linalg.norm((eef - pre)[:2]) < 0.01 and eef[2] > top[2] + 0.015 and self.rot_err() < 0.1:
                self.goto("press")
            return self.move(pre, 1.0, gain=1.5)
        if self.phase == "press":
            if self._phase_steps > 10 and self.stalled(eef, 10, 0.001):
                self.goto("approach")
            return self.move(top + np.array([0.0, 0.0, -0.03]), 1.0, gain=1.0, max_speed=0.3)
        return self.move(top + np.array([0.0, -0.15, 0.15]), 1.0, gain=1.5)


def start_coffee_expert(env: KitchenEnv):
    """The expert for the case's button placement."""
    top = env.coffee_machine.button_place == "top"
    return (StartCoffeeTopButtonExpert if top else StartCoffeeMachineExpert)(env)


STOVE_COFFEE_EXPERTS = {
    "TurnOnStove": stove_expert,
    "CoffeeSetupMug": CoffeeSetupMugExpert,
    "StartCoffeeMachine": start_coffee_expert,
}
