"""Top-down grasp plans for the pick experts, for any object category and yaw, in the task frame.

A plan says where the fingers close (the centre of the object's grasp section,
:func:`clo.sim.objects.grasp`), along which horizontal line (the finger axis), how high the
object's top is (the palm stays above it), the height to line up at before descending, and
whether the section fits the open gripper. Finger axes:

- a box (and a carton): across a side that fits the open gripper, the one closer to the
  preferred axis (the task frame's x, across the robot) when both fit (a hand turned to close
  along the robot's forward axis failed to reach a box at the back of a sink basin);
  a box too long for the gripper (``boxed_food``) is grasped across its narrow side at any yaw;
- a lying bottle: across its axis, over the middle of its body;
- a mug: the axis closest to the preferred one that keeps :data:`HANDLE_CLEARANCE` from the
  handle's direction, so neither finger lands on the handle, at any handle yaw;
- any other round object: the preferred axis.

:func:`plan` is pure (spec, pose); :func:`plan_grasp` reads the object's current pose from a
:class:`~clo.sim.kitchen_env.KitchenEnv` through its task-frame accessors.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clo.sim.objects import GRIP_HALF_MAX, grasp
from clo.sim.spec import ObjectSpec

HANDLE_CLEARANCE = np.radians(40)   # finger axis at least this far from a mug handle's direction
APPROACH_CLEARANCE = 0.06           # line up this far above the object's top


@dataclass(frozen=True)
class GraspPlan:
    point: np.ndarray        # task-frame (x, y) of the grasp section's centre, z of the object's top
    finger_axis: np.ndarray  # unit xy, task frame: the line the fingers close along (either sign)
    width: float             # span of the section across the fingers (m)
    approach_z: float        # task-frame height to line up at before descending
    fits: bool               # the span fits the open gripper with margin

    @property
    def top(self) -> float:
        return float(self.point[2])

    @property
    def yaw(self) -> float:
        """Angle of the finger axis from the task frame's x, in [-pi/2, pi/2)."""
        a = float(np.arctan2(self.finger_axis[1], self.finger_axis[0]))
        return (a + np.pi / 2) % np.pi - np.pi / 2


def _unit(a: float) -> np.ndarray:
    return np.array([np.cos(a), np.sin(a)])


def axis_clear_of_handle(handle_angle: float, prefer: float = 0.0,
                         min_sep: float = HANDLE_CLEARANCE) -> np.ndarray:
    """The finger axis (unit xy) closest to the angle ``prefer`` that keeps ``min_sep`` from a
    handle pointing at ``handle_angle``: both fingers then land clear of the handle."""
    h = (handle_angle - prefer + np.pi / 2) % np.pi - np.pi / 2   # the handle's line, relative to prefer
    a = 0.0 if abs(h) >= min_sep else (h - min_sep if h >= 0 else h + min_sep)
    return _unit(prefer + a)


def _box_axis(half_x: float, half_y: float, yaw: float, prefer: float) -> tuple[np.ndarray, float]:
    """The finger axis and half span across a box-like section at ``yaw``: of the sides that fit
    the gripper, the one closest to the preferred axis (the narrow side when only it fits)."""
    sides = [(_unit(yaw), half_x), (_unit(yaw + np.pi / 2), half_y)]
    fitting = [s for s in sides if s[1] <= GRIP_HALF_MAX] or [min(sides, key=lambda s: s[1])]
    return max(fitting, key=lambda s: abs(s[0] @ _unit(prefer)))


def plan(spec: ObjectSpec, pos, yaw: float, prefer: float = 0.0) -> GraspPlan:
    """The grasp plan for ``spec`` standing at task-frame ``pos`` (its envelope centre) turned by
    ``yaw`` about z; ``prefer`` is the finger-axis angle wanted where the object leaves a choice."""
    g = grasp(spec)
    c, s = np.cos(yaw), np.sin(yaw)
    centre = np.asarray(pos[:2], float) + np.array([[c, -s], [s, c]]) @ np.asarray(g.offset, float)
    if not g.round:
        axis, half = _box_axis(g.half_x, g.half_y, yaw, prefer)
    elif spec.handle is not None:
        axis, half = axis_clear_of_handle(yaw + spec.handle, prefer), g.half_x
    else:
        axis, half = _unit(prefer), g.half_x
    top = float(pos[2]) + g.top
    return GraspPlan(point=np.array([centre[0], centre[1], top]), finger_axis=axis, width=2.0 * half,
                     approach_z=top + APPROACH_CLEARANCE, fits=half <= GRIP_HALF_MAX)


def plan_grasp(env, name: str, prefer: float = 0.0) -> GraspPlan:
    """The plan for the layout object ``name`` at its current pose in ``env`` (task frame)."""
    spec = next(o for o in env.layout.objects if o.name == name)
    return plan(spec, env.obj_pos(name), env.obj_yaw(name), prefer)
