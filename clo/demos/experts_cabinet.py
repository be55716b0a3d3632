"""Scripted experts for CloseDrawer, OpenCabinet and PickPlaceCounterToCabinet. They read
privileged simulator state (joint values, site and body positions); policies never can.

Same style as :class:`clo.demos.experts.OpenDrawerExpert`: a phase machine over ``move_action``
with stall detection, plus rotation deltas ([3:6]) to keep the gripper pointing down and to turn
the finger axis (with the door being opened, across the box being grasped).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from clo.demos.experts import base_xy
from clo.demos.experts_cabinet_base import CabinetExpertBase, orient_error, rot_z
from clo.demos.grasp import plan_grasp
from clo.sim.kitchen_env import KitchenEnv


class _DoorNow(NamedTuple):
    """What an OpenCabinet phase reads this step."""

    key: str             # the door being opened
    q: float             # its joint value
    eef: np.ndarray
    grasp: np.ndarray    # grasp point on its handle
    fdir: np.ndarray     # finger axis: along the door


class _PickNow(NamedTuple):
    """What a PickPlaceCounterToCabinet phase reads this step (heights are world z)."""

    eef: np.ndarray
    obj: np.ndarray
    fdir: np.ndarray     # finger axis, fixed once the object is grasped
    grasp_z: float       # grip-site height for the grasp
    off: float           # grip offset of the held object (eef z - object z)
    carry_z: float       # grip-site height while carrying


# ------------------------------------------------------------------ CloseDrawer
class CloseDrawerExpert(CabinetExpertBase):
    """Closed gripper in front of the handle bar at its height, then push it in (+y) until closed."""

    STANDOFF = 0.06

    def _act(self) -> np.ndarray:
        env = self.env
        h = env.site_pos(env.drawer.handle_site)
        eef = env.eef_pos()
        front = np.array([h[0], h[1] - self.STANDOFF, h[2] + 0.004])
        if self.phase == "approach":
            above = front + np.array([0.0, 0.0, 0.10])
            if np.linalg.norm(eef - above) < 0.03:
                self.goto("descend")
            return self.move(above, 1.0, gain=1.5)
        if self.phase == "descend":
            if np.linalg.norm(eef - front) < 0.012 or (self._phase_steps > 20 and self.stalled(eef)):
                self.goto("push")
            return self.move(front, 1.0, gain=1.2, max_speed=0.6)
        if self.phase == "push":
            target = np.array([h[0], h[1] + 0.10, h[2] + 0.004])
            return self.move(target, 1.0, gain=1.0, max_speed=0.5)
        return self.move(eef, 1.0)


# ------------------------------------------------------------------ OpenCabinet
class OpenCabinetExpert(CabinetExpertBase):
    """For each door in turn: drive the base sideways until it is lined up with the middle of the
    handle's arc (wide doors sweep the handle far sideways); straddle the top of the vertical
    handle bar with the open fingers (finger axis along the door, fingertips leaning into it so
    the wrist stays off the door face), close, pull the grasp point along the door's arc about
    the hinge (the target leads the door by LEAD rad; the finger axis turns with the door), open
    the gripper and lift clear. Between the doors of a double-door cabinet the hand goes round
    the open door's free edge (waypoints) before the base drives on to the next door. A pull
    that stalls short of open is released and the handle grasped again."""

    LEAD = 0.35
    tilt = 0.35          # fingertips lean into the door, so the wrist stays clear of the door face
    DONE_NORM = 0.95     # pull until this open (success needs 0.90)
    OPEN_ENOUGH = 0.915  # when the pull stalls beyond this, the door counts as done
    REACH = 0.60         # horizontal base-to-handle distance the hand still grasps from
    TORSO_REF = 1.26     # handle height the arm reaches with the torso down; higher ones raise it
    TORSO_MAX = 0.30

    def __init__(self, env: KitchenEnv):
        super().__init__(env)
        self.doors = [d.key for d in env.cabinet.door_infos]
        grasp_z = env.site_pos(env.cabinet.handle_site(self.doors[0]))[2]
        self.torso = float(np.clip(grasp_z - self.TORSO_REF, 0.0, self.TORSO_MAX))
        self.hand = -1.0 if env.cabinet.pinch else 1.0  # gripper on the way to the handle: open
        # to close on a bar or a knob's neck, closed to hook a recessed pull
        self.k = 0
        self._lift_to = None
        self.regrasp = False
        self._waypoints: list[np.ndarray] = []

    @property
    def door(self):
        return self.env.cabinet.door(self.doors[self.k])

    def door_dir(self, q: float) -> np.ndarray:
        """Door plane direction (hinge -> free edge) at joint value q."""
        return rot_z([self.door.sign, 0.0, 0.0], q)[:2]

    def handle_at(self, q: float) -> np.ndarray:
        """Grasp point on the handle with the door at joint value q."""
        env, key = self.env, self.doors[self.k]
        hinge = env.site_pos(env.cabinet.hinge_site(key))
        h = env.site_pos(env.cabinet.handle_site(key))
        return hinge + rot_z(h - hinge, q - env.door_q(key))

    def around_door(self, q: float) -> list[np.ndarray]:
        """Waypoints from the released handle of the open door to in front of the next handle:
        away from the door face, past its free edge, then across to the next handle's x."""
        env, d = self.env, self.door
        key = self.doors[self.k]
        hinge = env.site_pos(env.cabinet.hinge_site(key))
        eef = env.eef_pos()
        normal = rot_z([0.0, -1.0, 0.0], q)  # outward normal of the door's front face
        along = rot_z([d.sign, 0.0, 0.0], q)
        z = eef[2]
        out = eef + 0.06 * normal
        past = hinge + (d.width + 0.14) * along + (self.env.cabinet.handle_out + 0.06) * normal
        nxt = env.site_pos(env.cabinet.handle_site(self.doors[self.k + 1]))
        across = np.array([nxt[0], past[1], 0.0])
        return [np.array([out[0], out[1], z]), np.array([past[0], past[1], z]), np.array([across[0], across[1], z])]

    def base_goal(self) -> np.ndarray:
        """Base position lined up with the middle of the handle's arc (closed -> open), and
        driven forward where that leaves the closed handle beyond the arm's reach (a high
        handle far to the side: the hand stalls above it)."""
        env, d = self.env, self.door
        key = self.doors[self.k]
        hinge = env.site_pos(env.cabinet.hinge_site(key))
        r = env.cabinet.handle_radius_from_hinge
        x = hinge[0] + d.sign * (r - env.cabinet.handle_out) / 2
        y = base_xy(env)[1]
        handle = env.site_pos(env.cabinet.handle_site(key))
        side, ahead = handle[0] - x, handle[1] - y
        if np.hypot(side, ahead) > self.REACH:
            y = handle[1] - np.sqrt(max(self.REACH ** 2 - side ** 2, 0.0))
        return np.array([x, y])

    def _act(self) -> np.ndarray:
        env = self.env
        key = self.doors[self.k]
        q = env.door_q(key)
        eef = env.eef_pos()
        grasp = env.site_pos(env.cabinet.handle_site(key))
        fdir = self.door_dir(q)
        self.tilt_dir = rot_z([0.0, 1.0, 0.0], q)[:2]  # into the door: minus its front normal
        if self.phase == "approach" and self.t == 1:
            self.goto("drive")
        if self.phase == "drive":
            return self.drive(self.base_goal)
        now = _DoorNow(key, q, eef, grasp, fdir)
        return self._PHASES.get(self.phase, OpenCabinetExpert._hold)(self, now)

    # ------------------------------------------------------------ phases (one step each)
    def _approach(self, now: _DoorNow) -> np.ndarray:
        above = now.grasp + np.array([0.0, 0.0, 0.09])
        if np.linalg.norm(now.eef - above) < 0.01 and orient_error(self.env, now.fdir, self.tilt, self.tilt_dir) < 0.06:
            self.goto("descend")
        return self.move(above, self.hand, now.fdir, gain=1.5)

    def _descend(self, now: _DoorNow) -> np.ndarray:
        if np.linalg.norm(now.eef - now.grasp) < 0.006 or (self._phase_steps > 20 and self.stalled(now.eef)):
            self.goto("close")
        return self.move(now.grasp, self.hand, now.fdir, gain=1.2, max_speed=0.35)

    def _close(self, now: _DoorNow) -> np.ndarray:
        if self._phase_steps >= 10:
            self.goto("pull")
        return self.move(now.grasp, 1.0, now.fdir, gain=1.0, max_speed=0.3)

    def _pull(self, now: _DoorNow) -> np.ndarray:
        """Pull the grasp point along the door's arc, the target LEAD rad ahead of the door."""
        norm = self.env.door_norm(now.key)
        if norm >= self.DONE_NORM or (self._phase_steps > 20 and self.stalled(now.eef, window=20)):
            self.regrasp = norm < self.OPEN_ENOUGH  # stuck short of open: grasp it again
            self.goto("release")
        d = self.door
        lead = -self.LEAD if d.qmin < 0 else self.LEAD
        q_t = float(np.clip(now.q + lead, d.qmin - 0.1, d.qmax + 0.1))
        return self.move(self.handle_at(q_t), 1.0, self.door_dir(now.q), gain=1.0, max_speed=0.5)

    def _release(self, now: _DoorNow) -> np.ndarray:
        if self._phase_steps >= 8:
            self._lift_to = now.eef + np.array([0.0, 0.0, 0.08])
            self.goto("lift")
        return self.move(now.eef, -1.0, now.fdir, gain=0.5, max_speed=0.2)

    def _lift(self, now: _DoorNow) -> np.ndarray:
        if np.linalg.norm(now.eef - self._lift_to) < 0.02 or self._phase_steps > 40:
            self._after_lift(now.q)
        return self.move(self._lift_to, -1.0, now.fdir, gain=1.5)

    def _after_lift(self, q: float) -> None:
        """Grasp the same door again, go round it to the next door, or finish."""
        if self.regrasp:
            self.goto("approach")
        elif self.k + 1 < len(self.doors):
            self._waypoints = self.around_door(q)
            self.goto("around")
        else:
            self.goto("done")

    def _around(self, now: _DoorNow) -> np.ndarray:
        """Out of the open door's way, round its free edge; then drive on to the next door."""
        wp = self._waypoints[0]
        if np.linalg.norm(now.eef - wp) < 0.03 or self._phase_steps > 80:
            self._waypoints.pop(0)
            self._phase_steps = 0
            if not self._waypoints:
                self.k += 1
                self.goto("drive")
        return self.move(wp, -1.0, now.fdir, gain=1.5)

    def _hold(self, now: _DoorNow) -> np.ndarray:
        return self.move(now.eef, -1.0, now.fdir)

    # phase -> its step ("drive" is handled in _act; any other phase, i.e. "done", holds still)
    _PHASES = {"approach": _approach, "descend": _descend, "close": _close, "pull": _pull,
               "release": _release, "lift": _lift, "around": _around}


# ------------------------------------------------------------------ PickPlaceCounterToCabinet
class PickPlaceCounterToCabinetExpert(CabinetExpertBase):
    """Drive the base sideways until it is lined up with where the object will go (the object's x,
    clipped to the interior), so that every reach is straight ahead and the elbow stays clear of
    the open doors; approach above the object, descend, close, lift until the object clears the
    cabinet floor, carry it straight into the cabinet (just inside the front), lower it to the
    floor, open, back out of the cabinet until well clear of the object."""

    CLEAR = 0.05        # object bottom above the cabinet floor while carrying
    TORSO_AT_FLOOR = (1.05, 0.25)  # (cabinet floor z, torso): a raised shoulder reaches further
    TORSO_MAX = 0.34               # forward at cabinet height; higher floors raise it further
    tilt = 0.45         # fingertips lead: the wrist stays out of the cabinet, under its top
    HAND_HALF = 0.115   # the hand's half width along the finger axis (keeps it off the side walls)
    GRASP_BELOW_TOP = 0.028
    XY_TOL = 0.007      # descend past the object's top only when centred over it to within this
    PLACE_DEPTH = 0.09  # object centre behind the cabinet's front face

    def __init__(self, env: KitchenEnv):
        super().__init__(env)
        self.spec = next(o for o in env.layout.objects if o.name == "obj")
        self.hh = self.spec.half_height
        size = self.spec.size
        self.radius = float(np.linalg.norm(size[:2]) if self.spec.shape == "box" else size[0])
        self.place = None
        self.offset = None
        floor, self._torso_low = self.TORSO_AT_FLOOR
        self._torso_high = float(np.clip(self._torso_low + env.cabinet.floor_z - floor, 0.0, self.TORSO_MAX))

    @property
    def torso(self) -> float:
        """The grasp on the counter keeps the torso at TORSO_AT_FLOOR's (a higher shoulder cannot
        reach down to the worktop); carrying up into a higher cabinet raises it with the floor."""
        return self._torso_low if self.phase in ("drive", "approach", "descend", "close") else self._torso_high

    def finger_dir(self) -> np.ndarray:
        """The grasp's finger axis (:mod:`clo.demos.grasp`); also keeps its grasp point's xy."""
        g = plan_grasp(self.env, "obj")
        self._gxy = g.point[:2]
        return g.finger_axis

    def place_target(self, obj: np.ndarray) -> np.ndarray:
        c = self.env.cabinet
        lo, hi = c.interior
        margin = max(self.radius + 0.03, self.HAND_HALF)
        x = float(np.clip(obj[0], c.x + lo[0] + margin, c.x + hi[0] - margin))
        return np.array([x, c.y + self.PLACE_DEPTH, c.floor_z + self.hh + 0.008])

    def _act(self) -> np.ndarray:
        env = self.env
        eef = env.eef_pos()
        obj = env.obj_pos("obj")
        c = env.cabinet
        if self.phase in ("approach", "descend", "close"):
            self._fdir = self.finger_dir()
        # pads about 3 cm below the object's top: the leaning palm stays clear of its top face
        grasp_z = obj[2] + self.hh - self.GRASP_BELOW_TOP
        if self.phase == "approach" and self.t == 1:
            self.goto("drive")
        if self.phase == "drive":  # line the base up with the object: straight reaches, elbow centred
            return self.drive(lambda: np.array([self.place_target(obj)[0], base_xy(env)[1]]))
        off = eef[2] - obj[2]  # grip offset of the held object
        carry_z = c.floor_z + self.CLEAR + self.hh + off
        now = _PickNow(eef, obj, self._fdir, grasp_z, off, carry_z)
        return self._PHASES.get(self.phase, PickPlaceCounterToCabinetExpert._retreat)(self, now)

    # ------------------------------------------------------------ phases (one step each)
    def _approach(self, now: _PickNow) -> np.ndarray:
        obj = now.obj
        above = np.r_[self._gxy, obj[2] + self.hh + 0.08]
        if np.linalg.norm(now.eef - above) < 0.015 and orient_error(self.env, now.fdir, self.tilt) < 0.08:
            self.goto("descend")
        return self.move(above, -1.0, now.fdir, gain=1.5)

    def _descend(self, now: _PickNow) -> np.ndarray:
        eef, obj, fdir = now.eef, now.obj, now.fdir
        target = np.r_[self._gxy, now.grasp_z]
        if (np.linalg.norm(eef[:2] - self._gxy) > self.XY_TOL and eef[2] < obj[2] + self.hh + 0.045
                and self._phase_steps < 40):
            # fingertips near the top: centre over the object before going lower
            return self.move(np.r_[self._gxy, eef[2]], -1.0, fdir, gain=1.2, max_speed=0.6)
        if (np.linalg.norm(eef - target) < 0.008 or (self._phase_steps > 15 and self.stalled(eef, window=10))
                or self._phase_steps > 45):
            self.goto("close")
        return self.move(target, -1.0, fdir, gain=1.2, max_speed=0.6)

    def _close(self, now: _PickNow) -> np.ndarray:
        if self._phase_steps >= 12:
            self._grasp_xy = now.eef[:2].copy()
            self.goto("lift")
        return self.move(np.r_[self._gxy, now.grasp_z], 1.0, now.fdir, gain=1.0, max_speed=0.3)

    def _lift(self, now: _PickNow) -> np.ndarray:
        """Straight up from the grasp (objects near the robot may stop short)."""
        eef, carry_z = now.eef, now.carry_z
        target = np.array([self._grasp_xy[0], self._grasp_xy[1], carry_z])
        if (eef[2] > carry_z - 0.01 or (self._phase_steps > 30 and self.stalled(eef, tol=0.003))
                or self._phase_steps > 60):
            self.place = self.place_target(now.obj)
            self.goto("carry")
        return self.move(target, 1.0, now.fdir, gain=1.5, max_speed=0.8)

    def _carry(self, now: _PickNow) -> np.ndarray:
        target = np.array([self.place[0], self.place[1], now.carry_z])
        if np.linalg.norm(now.eef - target) < 0.012 or (self._phase_steps > 40 and self.stalled(now.eef)):
            self.goto("lower")
        return self.move(target, 1.0, now.fdir, gain=1.5, max_speed=0.8)

    def _lower(self, now: _PickNow) -> np.ndarray:
        target = np.array([self.place[0], self.place[1], self.place[2] + now.off])
        if np.linalg.norm(now.eef - target) < 0.008 or (self._phase_steps > 15 and self.stalled(now.eef)):
            self.goto("release")
        return self.move(target, 1.0, now.fdir, gain=1.2, max_speed=0.4)

    def _release(self, now: _PickNow) -> np.ndarray:
        if self._phase_steps >= 10:
            self.goto("retreat")
        return self.move(now.eef, -1.0, now.fdir, gain=0.5, max_speed=0.2)

    def _retreat(self, now: _PickNow) -> np.ndarray:
        """Straight back out of the cabinet until well clear of the object."""
        eef = now.eef
        out = np.array([eef[0], min(self.env.cabinet.y - 0.20, now.obj[1] - 0.32), eef[2]])
        return self.move(out, -1.0, now.fdir, gain=1.5)

    # phase -> its step ("drive" is handled in _act; any other phase, i.e. "retreat", retreats)
    _PHASES = {"approach": _approach, "descend": _descend, "close": _close, "lift": _lift,
               "carry": _carry, "lower": _lower, "release": _release}


CABINET_EXPERTS = {
    "CloseDrawer": CloseDrawerExpert,
    "OpenCabinet": OpenCabinetExpert,
    "PickPlaceCounterToCabinet": PickPlaceCounterToCabinetExpert,
}
