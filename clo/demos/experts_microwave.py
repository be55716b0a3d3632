"""Scripted experts for the microwave tasks. They read privileged simulator state; policies never can.

Pressing (TurnOnMicrowave, TurnOffMicrowave): raise the torso for a button high in a stack,
pitch the closed gripper forward so that the fingertips lead, line up in front of the button,
push into it until the latch flips, retreat more than 0.15 m. Opening (OpenMicrowave), the torso
raised for a high door: from above, hook the closed fingertips into the slot behind a bar or
into a recess's pocket, or lower open fingers round a knob's neck and pinch it (fingertips tilted
towards the door so the wrist clears the door face); then pull the hook point along the door's
arc around the hinge, turning the gripper with the door ([3:6]); the base ([7:9], arm mode)
keeps the shoulder 0.45 m behind the hook, because the hook comes towards the robot and
sideways as the door swings open.
"""
from __future__ import annotations

import numpy as np

from clo.demos.experts import move_action, orient, rot_error, target_rot, torso_action
from clo.sim.kitchen_env import KitchenEnv

BASE_SPEED = 0.037       # metres per control step of forward base motion per unit of base action
BASE_SIDE_SPEED = 0.025  # the same for sideways base motion
PRESS_PITCH = 0.6  # rad: fingertips tilted forward so they, not the hand, touch the button
REACH_Z = 1.15     # m: a target above this height raises the torso (by the difference, up to 0.30 m)


def reach_torso(z: float) -> float:
    """Torso height for reaching a target at height ``z`` (a microwave in a tall stack)."""
    return float(np.clip(z - REACH_Z, 0.0, 0.30))


class _Stall:
    def __init__(self):
        self._recent: list[np.ndarray] = []

    def __call__(self, eef: np.ndarray, window: int = 15, tol: float = 0.002) -> bool:
        """True when the end effector has moved less than tol over the last window steps."""
        self._recent = (self._recent + [np.array(eef)])[-window:]
        return len(self._recent) == window and np.linalg.norm(self._recent[-1] - self._recent[0]) < tol

    def reset(self):
        self._recent = []


class PressButtonExpert:
    """Approach in front of the button with the fingertips leading, push in until the latch flips,
    then back off beyond 0.15 m."""

    button = "start"
    want_on = True

    def __init__(self, env: KitchenEnv):
        self.env = env
        self.phase = "align"
        self.stalled = _Stall()
        self.tries = 0
        self._rot = target_rot(env, PRESS_PITCH)
        self.torso = reach_torso(env.button_pos(self.button)[2])

    def _done(self) -> bool:
        return self.env.turned_on == self.want_on

    def act(self) -> np.ndarray:
        a = self._arm_action()
        # the torso rises only once the hand is out in front: the hand starts right under a high
        # stack's door handle, and lifting it straight up would catch the handle
        if self.phase != "align":
            a[10] = torso_action(self.env, self.torso)
        return a

    def _arm_action(self) -> np.ndarray:
        env = self.env
        spec = env.microwave
        btn = env.button_pos(self.button)
        front = btn - np.array([0.0, spec.button_size[1], 0.0])  # button front face centre
        eef = env.eef_pos()
        if self.phase == "align":  # line up in front of the button, clear of the door handle
            out = front + np.array([0.0, -0.16, 0.0])
            if np.linalg.norm(eef - out) < 0.03:
                self.phase = "approach"
            return orient(env, move_action(env, out, gripper=1.0, gain=1.5), self._rot)
        if self.phase == "approach":
            pre = front + np.array([0.0, -0.06, 0.0])
            if self._done():
                self.phase = "retreat"
            elif np.linalg.norm(eef - pre) < 0.012 and np.linalg.norm(rot_error(env, self._rot)) < 0.08:
                self.phase = "press"
                self.stalled.reset()
            return orient(env, move_action(env, pre, gripper=1.0, gain=1.5), self._rot)
        if self.phase == "press":
            if self._done():
                self.phase = "retreat"
            elif self.stalled(eef, window=10, tol=0.001):
                self.tries += 1
                self.phase = "approach"
            target = front + np.array([0.0, 0.03, 0.0])
            return orient(env, move_action(env, target, gripper=1.0, gain=1.0, max_speed=0.3), self._rot)
        # retreat: back and up, well clear of the panel
        target = front + np.array([0.0, -0.22, 0.06])
        return orient(env, move_action(env, target, gripper=1.0, gain=1.5), self._rot)


class TurnOnMicrowaveExpert(PressButtonExpert):
    button, want_on = "start", True


class TurnOffMicrowaveExpert(PressButtonExpert):
    button, want_on = "stop", False


class OpenMicrowaveExpert:
    """Hook the closed fingertips behind the handle from above (into the slot behind a bar, into
    a recess's pocket) or pinch a knob's neck between open fingers, then pull along the door's arc."""

    BASE_STANDOFF = 0.45  # m from the arm's shoulder to the hook point, along the robot's heading
    LEAD = 0.30   # rad the pull target runs ahead of the door angle
    PITCH = 0.5   # fingertips tilted towards the door, so the wrist stays clear of the door face
    ABOVE = 0.08  # m above the hook point where the descent starts
    PINCH_STEPS = 12  # control steps the fingers take to close on a knob's neck
    KNOB_GRIP = 0.022  # m in front of the door face where the fingers pinch the knob's neck

    def __init__(self, env: KitchenEnv):
        self.env = env
        self.phase = "approach"
        self.stalled = _Stall()
        self._lift = None     # where the released hand goes
        self._pinched = 0     # control steps spent closing on a knob
        spec = env.microwave
        self.open_fingers = spec.handle == "knob"
        self.torso = reach_torso(spec.z + self.hook_terms()[2] + self.ABOVE)

    def hook_terms(self) -> tuple[float, float, float]:
        """Where the fingertips hook: (radius from the hinge, distance in front of the door's back
        face, height above the microwave's bottom)."""
        spec = self.env.microwave
        r, out, z = spec.hook
        if spec.handle == "bar":   # the middle of the bar-door slot, just below the bar's axis
            return r, spec.door_depth + spec.slot_offset, z - 0.006
        if spec.handle == "knob":
            return r, spec.door_depth + self.KNOB_GRIP, z
        return r, out, z

    def rot(self, angle: float) -> np.ndarray:
        """Hook orientation in the door's frame: turn with the door about the hinge."""
        return target_rot(self.env, self.PITCH, yaw=self.env.microwave.sign * angle)

    def door_point(self, angle: float, radius: float, out: float, z: float) -> np.ndarray:
        """Point at ``radius`` along the door and ``out`` in front of its hinge plane, with the
        door at hinge angle ``angle`` (joint units: 0 closed, -pi/2 open)."""
        spec = self.env.microwave
        hinge = self.env.site_pos(spec.hinge_site)
        sg = spec.sign
        phi = sg * angle  # rotation of the door about +z
        local = np.array([sg * radius, -out])
        c, s = np.cos(phi), np.sin(phi)
        xy = hinge[:2] + np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])
        return np.array([xy[0], xy[1], z])

    def hook_point(self, angle: float) -> np.ndarray:
        r, out, z = self.hook_terms()
        return self.door_point(angle, r, out, self.env.microwave.z + z)

    def base_action(self, a: np.ndarray, hook: np.ndarray) -> np.ndarray:
        """Drive the base so the arm's shoulder stays BASE_STANDOFF behind the hook point and lined
        up with it: the hook comes towards the robot and sideways as the door opens."""
        env = self.env
        support = env.body_pos("mobilebase0_support")
        rb = env.body_xmat("robot0_base")
        fwd, lat = rb[:, 0], rb[:, 1]
        desired = hook - self.BASE_STANDOFF * fwd
        err = desired - support
        e_f, e_l = float(np.dot(err[:2], fwd[:2])), float(np.dot(err[:2], lat[:2]))
        a[7] = float(np.clip(0.5 * e_f / BASE_SPEED, -0.4, 0.4)) if abs(e_f) > 0.01 else 0.0
        a[8] = float(np.clip(0.5 * e_l / BASE_SIDE_SPEED, -0.4, 0.4)) if abs(e_l) > 0.01 else 0.0
        return a

    def move(self, target: np.ndarray, gripper: float, **kw) -> np.ndarray:
        a = orient(self.env, move_action(self.env, target, gripper=gripper, **kw), self._rot)
        a[10] = torso_action(self.env, self.torso)
        return a

    def act(self) -> np.ndarray:
        env = self.env
        q = env.door_q()
        hook = self.hook_point(q)
        self._rot = self.rot(q)
        return getattr(self, f"_{self.phase}")(env.eef_pos(), q, hook)

    def _approach(self, eef, q, hook) -> np.ndarray:
        above = hook + np.array([0.0, 0.0, self.ABOVE])
        grip = -1.0 if self.open_fingers else 1.0
        a = self.base_action(self.move(above, grip, gain=1.5), hook)
        if (np.linalg.norm(eef - above) < 0.015 and np.linalg.norm(rot_error(self.env, self._rot)) < 0.08
                and a[7] == 0.0 and a[8] == 0.0 and abs(a[10]) < 0.1):
            self.phase = "descend"
            self.stalled.reset()
        return a

    def _descend(self, eef, q, hook) -> np.ndarray:
        if eef[2] < hook[2] + 0.006 or self.stalled(eef[2:]):  # down, or standing on the slot's floor
            self.phase = "pinch" if self.open_fingers else "pull"
        return self.move(hook, -1.0 if self.open_fingers else 1.0, gain=1.2, max_speed=0.5)

    def _pinch(self, eef, q, hook) -> np.ndarray:
        self._pinched += 1
        if self._pinched >= self.PINCH_STEPS:
            self.phase = "pull"
        return self.move(hook, 1.0, gain=1.2, max_speed=0.5)

    def _pull(self, eef, q, hook) -> np.ndarray:
        if self.env.door_fraction() >= 0.97:
            self.phase = "release"
        target = self.hook_point(max(q - self.LEAD, -np.pi / 2 - 0.1))
        return self.base_action(self.move(target, 1.0, gain=1.0, max_speed=0.5), hook)

    def _release(self, eef, q, hook) -> np.ndarray:
        if self._lift is None:
            self._lift = eef + np.array([0.0, 0.0, 0.08])
        a = move_action(self.env, self._lift, gripper=-1.0)
        a[10] = torso_action(self.env, self.torso)
        return a


MICROWAVE_EXPERTS = {
    "TurnOnMicrowave": TurnOnMicrowaveExpert,
    "TurnOffMicrowave": TurnOffMicrowaveExpert,
    "OpenMicrowave": OpenMicrowaveExpert,
}
