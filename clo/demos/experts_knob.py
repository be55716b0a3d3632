"""Pinch-and-twist expert for knobs that turn about a vertical axis (a faucet's knob handle, a
stove's top knobs), in the task frame.

The open fingers come down around the knob's cap (grip site on the knob axis), close, and the
wrist turns about the vertical in steps of :data:`TWIST_STEP` until the joint reaches its goal;
then the fingers open and the hand lifts away. When the knob slips in the grip (the hand has
turned much further than the knob) the hand opens, lines up again and takes a new grip.
"""
from __future__ import annotations

import numpy as np

from clo.demos.experts import base_xy, finger_axis
from clo.demos.experts_sink_base import SinkExpertBase, orient_error

TWIST_STEP = 0.25   # rad: how far ahead of the hand's angle each twist step aims
SLIP_MARGIN = 0.35  # rad: the hand turned this much more than the knob -> the grip slipped
ABOVE = 0.06        # approach height of the grip site above the cap centre


def rotate_xy(v, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def hand_angle(env) -> float:
    fa = finger_axis(env)
    return float(np.arctan2(fa[1], fa[0]))


class KnobTwistExpert(SinkExpertBase):
    """Subclasses give the knob (:meth:`knob_pos`, :meth:`knob_q`), the turn ``direction`` (+1
    counter-clockwise seen from above, -1 clockwise), :meth:`done` and, optionally, a base goal
    (:meth:`base_goal`) to drive to first."""

    direction = 1.0
    fdir = (1.0, 0.0)   # finger axis (task-frame xy) for the grasp
    drive_limit = 80    # control steps of base driving at most

    def __init__(self, env):
        super().__init__(env)
        self.goal_xy = None
        self.turned = 0.0

    # subclasses provide these
    def knob_pos(self) -> np.ndarray:
        raise NotImplementedError

    def knob_q(self) -> float:
        raise NotImplementedError

    def done(self, q: float) -> bool:
        raise NotImplementedError

    def base_goal(self, knob: np.ndarray):
        """Task-frame base xy to drive to before reaching for the knob (None: stay)."""
        return None

    # phases
    def _act(self) -> np.ndarray:
        knob, eef = self.knob_pos(), self.env.eef_pos()
        if self.t == 1:
            self.goal_xy = self.base_goal(knob)
            if self.goal_xy is not None:
                self.goto("drive")
        step = getattr(self, f"_{self.phase}")
        return step(eef, knob)

    def _drive(self, eef, knob) -> np.ndarray:
        if np.linalg.norm(base_xy(self.env) - self.goal_xy) < 0.01 or self._phase_steps > self.drive_limit:
            self.goto("approach")
        return self.drive_action(self.goal_xy, -1.0)

    def _approach(self, eef, knob) -> np.ndarray:
        above = knob + np.array([0.0, 0.0, ABOVE])
        xy_err = np.linalg.norm((eef - above)[:2])
        lined_up = xy_err < 0.006 and abs(eef[2] - above[2]) < 0.015
        # near the arm's reach the hand may stop short of the point above: go down from there
        near = xy_err < 0.02 and self._phase_steps > 40 and self.stalled(eef)
        if (lined_up or near) and orient_error(self.env, self.fdir, self.tilt) < 0.1:
            self.goto("descend")
        return self.move(above, -1.0, self.fdir, gain=1.5)

    def _descend(self, eef, knob) -> np.ndarray:
        if np.linalg.norm(eef - knob) < 0.005 or (self._phase_steps > 25 and self.stalled(eef)):
            self.goto("grasp")
        return self.move(knob, -1.0, self.fdir, gain=1.2, max_speed=0.5)

    def _grasp(self, eef, knob) -> np.ndarray:
        if self._phase_steps >= 10:
            self.q0, self.a0, self.turned = self.knob_q(), hand_angle(self.env), 0.0
            self.goto("twist")
        return self.move(knob, 1.0, self.fdir, gain=1.0, max_speed=0.3)

    def _twist(self, eef, knob) -> np.ndarray:
        q = self.knob_q()
        a = hand_angle(self.env)
        self.turned += float(np.angle(np.exp(1j * (a - self.a0))))
        self.a0 = a
        if self.done(q):
            self.goto("release")
        elif abs(self.turned) > abs(q - self.q0) + SLIP_MARGIN or self._phase_steps > 120:
            self.fdir = tuple(finger_axis(self.env)[:2])
            self.goto("reopen")
        f = rotate_xy(finger_axis(self.env), self.direction * TWIST_STEP)
        return self.move(knob, 1.0, f, gain=1.0, max_speed=0.3)

    def _reopen(self, eef, knob) -> np.ndarray:
        if self._phase_steps >= 8:
            self.goto("approach")
        return self.move(knob + np.array([0.0, 0.0, ABOVE]), -1.0, self.fdir, gain=1.0, max_speed=0.4)

    def _release(self, eef, knob) -> np.ndarray:
        if self._phase_steps >= 8:
            self.goto("retreat")
        return self.move(eef, -1.0, tuple(finger_axis(self.env)[:2]), gain=0.5)

    def _retreat(self, eef, knob) -> np.ndarray:
        target = np.array([eef[0], knob[1] - 0.10, knob[2] + 0.20])
        return self.move(target, -1.0, tuple(finger_axis(self.env)[:2]), gain=1.5, max_speed=0.8)
