"""What other parts need to know about the simulated kitchen, without loading the simulator.

The robot's action layout and control rate, the cameras a policy may read, and the plain data
types a task's scene is described with (:class:`ObjectSpec`, :class:`Layout`). Nothing here
imports robosuite or MuJoCo, so the observation schema, config validation and the analysis can
use these names cheaply; :mod:`clo.sim.kitchen_env` builds the simulation from them.
"""
from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field, replace

import numpy as np

from clo.sim.frame import TaskFrame, yaw_matrix

CONTROL_FREQ = 20   # control steps per second
ACTION_DIM = 12     # PandaOmron composite controller: arm, gripper, base, torso, mode
ACTION_LAYOUT = [
    ("0:3", "end-effector position delta in the controller (arm base) frame; +-1 -> +-0.05 m per step"),
    ("3:6", "end-effector axis-angle rotation delta in the controller frame; +-1 -> +-0.5 rad per step"),
    ("6", "gripper: -1 open, +1 close"),
    ("7:10", "mobile base forward / side / yaw velocity"),
    ("10", "torso height delta"),
    ("11", "base mode: > 0 moves the base, -1 (default) controls the arm"),
]
# Cameras the policy may read; the two agent views are placed as in RoboCasa (relative to the
# mobile-base support body), the eye-in-hand camera comes with the robot model.
ROBOT_CAMERAS = {
    "robot0_agentview_left": dict(pos=[-0.5, 0.35, 1.05], quat=[0.556, 0.299, -0.377, -0.678], fovy=60),
    "robot0_agentview_right": dict(pos=[-0.5, -0.35, 1.05], quat=[0.678, 0.377, -0.299, -0.556], fovy=60),
}
POLICY_CAMERAS = ("robot0_agentview_left", "robot0_agentview_right", "robot0_eye_in_hand")
DEFAULT_FRICTION = (1.0, 0.005, 0.0001)   # sliding, torsional, rolling (MuJoCo's defaults)


def neutral_action() -> np.ndarray:
    """The do-nothing action: no motion, gripper open, arm mode (not base mode)."""
    a = np.zeros(ACTION_DIM)
    a[6] = -1.0
    a[11] = -1.0
    return a


@dataclass
class ObjectSpec:
    """A free object: its envelope primitive (``shape``, ``size``: what placement and fits read),
    filled by one primitive or by a named shape ``recipe`` of several (a bottle with a neck and
    cap, a lying bottle, a kettle; :mod:`clo.sim.object_parts`); a mug adds a box handle.

    Specs come from :func:`clo.sim.objects.sample_object`; :func:`clo.sim.objects.build_object`
    turns one into a robosuite object.
    """

    name: str
    category: str
    shape: str  # box | cylinder | ball (the envelope)
    size: list[float]
    rgba: list[float]
    pos: list[float]
    yaw: float = 0.0
    density: float = 500.0
    friction: list[float] = field(default_factory=lambda: list(DEFAULT_FRICTION))
    handle: float | None = None   # a mug's box handle: its angle in the object frame (rad)
    recipe: str | None = None     # a composite's shape recipe (None: the single primitive ``shape``)

    @property
    def half_height(self) -> float:
        if self.shape == "box":
            return self.size[2]
        if self.shape == "cylinder":
            return self.size[1]
        return self.size[0]


@dataclass
class Layout:
    """Everything the case seed decides about a scene, recorded in ep_meta."""

    fixtures: list[ET.Element]
    fixture_classes: dict[str, str]
    robot_pos: list[float]
    robot_yaw: float
    objects: list[ObjectSpec] = field(default_factory=list)
    meta: dict = field(default_factory=dict)
    #: world pose of the task frame, ``[x, y, z, yaw]`` (:class:`clo.sim.frame.TaskFrame`);
    #: ``robot_pos``/``robot_yaw`` are world values, object specs and fixtures are task-frame ones
    frame: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])

    @property
    def task_frame(self) -> TaskFrame:
        return TaskFrame.from_pose(self.frame)

    def turned(self, quarter_turns: int) -> "Layout":
        """The same kitchen turned about the world z axis by ``quarter_turns`` x 90 degrees: the
        kitchen body, the task frame and the robot turn together, so every task-frame fact (and
        the physics) is unchanged and only the world heading differs (a check that a policy
        works at any heading)."""
        k = quarter_turns % 4
        if not k:
            return self
        angle = k * np.pi / 2
        rot = yaw_matrix(angle)
        x, y, z, yaw = self.frame
        fx, fy = (rot @ [x, y, 0.0])[:2]
        rx, ry = (rot @ [self.robot_pos[0], self.robot_pos[1], 0.0])[:2]
        fixtures = copy.deepcopy(self.fixtures)
        for body in fixtures:
            if body.get("name") == "kitchen":
                body.set("pos", f"{fx} {fy} {z}")
                body.set("quat", f"{np.cos((yaw + angle) / 2)} 0 0 {np.sin((yaw + angle) / 2)}")
        return replace(self, fixtures=fixtures, frame=[float(fx), float(fy), z, yaw + angle],
                       robot_pos=[float(rx), float(ry), *self.robot_pos[2:]], robot_yaw=self.robot_yaw + angle)

    def robot_task_pos(self) -> list[float]:
        """The robot base's (x, y) in the task frame."""
        p = self.task_frame.point_to_task([self.robot_pos[0], self.robot_pos[1], 0.0])
        return [float(p[0]), float(p[1])]
