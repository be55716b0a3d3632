"""Scripted experts. They read privileged simulator state; policies never can."""
from __future__ import annotations

import importlib

import numpy as np

from clo.sim.kitchen_env import KitchenEnv
from clo.sim.spec import neutral_action

POS_SCALE = 0.05    # metres per unit of arm position action
ROT_SCALE = 0.5     # radians per unit of arm rotation action
TORSO_SCALE = 0.05  # torso metres per unit of action (approximately)


def world_to_base(env: KitchenEnv, vec: np.ndarray) -> np.ndarray:
    """A task-frame vector in the arm-base (controller) frame."""
    return env.body_xmat("robot0_base").T @ vec


def move_action(env: KitchenEnv, target: np.ndarray, gripper: float, gain: float = 1.0,
                max_speed: float = 1.0) -> np.ndarray:
    """Proportional end-effector motion towards a task-frame target."""
    delta = world_to_base(env, np.asarray(target) - env.eef_pos())
    a = neutral_action()
    a[0:3] = np.clip(gain * delta / POS_SCALE, -max_speed, max_speed)
    a[6] = gripper
    return a


def target_rot(env: KitchenEnv, pitch: float, yaw: float = 0.0) -> np.ndarray:
    """Task-frame rotation of the grip site: fingers across the robot (base y), approach axis
    pointing down and tilted forward (towards base +x) by ``pitch``; then turned by ``yaw`` about z."""
    rb = env.body_xmat("robot0_base")
    fwd, lat, up = rb[:, 0], rb[:, 1], np.array([0.0, 0.0, 1.0])
    z = np.sin(pitch) * fwd - np.cos(pitch) * up
    x = lat
    y = np.cross(z, x)
    c, s = np.cos(yaw), np.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rz @ np.column_stack([x, y, z])


def rot_error(env: KitchenEnv, target: np.ndarray) -> np.ndarray:
    """Axis-angle (task frame) taking the current grip-site orientation to ``target``."""
    from robosuite.utils import transform_utils as T

    cur = env.eef_xmat()
    return T.quat2axisangle(T.mat2quat(target @ cur.T))


def orient(env: KitchenEnv, a: np.ndarray, target: np.ndarray, gain: float = 1.0,
           max_speed: float = 0.5) -> np.ndarray:
    """Fill a[3:6] with a proportional rotation towards ``target`` (arm-base frame deltas)."""
    err = world_to_base(env, rot_error(env, target))
    a[3:6] = np.clip(gain * err / ROT_SCALE, -max_speed, max_speed)
    return a


def torso_action(env: KitchenEnv, height: float) -> float:
    """Torso delta action towards a torso joint height (0 .. 0.34 m)."""
    q = float(env.sim.data.get_joint_qpos("mobilebase0_joint_torso_height"))
    return float(np.clip((height - q) / TORSO_SCALE, -1.0, 1.0))


def base_xy(env: KitchenEnv) -> np.ndarray:
    """The mobile base's (x, y) in the task frame."""
    return env.body_pos("mobilebase0_support")[:2]


def finger_axis(env: KitchenEnv) -> np.ndarray:
    """The horizontal unit vector (task frame) from the right to the left finger."""
    v = env.body_pos("gripper0_right_leftfinger") - env.body_pos("gripper0_right_rightfinger")
    v[2] = 0.0
    return v / (np.linalg.norm(v) + 1e-9)


def forward_dir(env: KitchenEnv) -> np.ndarray:
    """The robot's forward direction in the task frame (horizontal unit vector)."""
    x = env.body_xmat("robot0_base")[:, 0]
    x[2] = 0.0
    return x / np.linalg.norm(x)


class OpenDrawerExpert:
    """Hook the closed gripper behind the handle (a bar, or the lip of a recessed pull), or pinch a
    knob's neck with the open fingers, and pull the drawer straight out.

    The gripper keeps the orientation it starts with and goes to the handle's middle, except
    after a descent that stalls short of the hook depth or a pull that stalls short of open: on a
    low drawer close beside the robot the forearm or the wrist (the Panda's joint-6 housing) lands
    on the worktop's front edge above the handle, and pulling from there only drags it along the
    edge. The hand then lifts back above the handle and grasps again (RETRY_PLAN): at the handle's
    end away from the robot, then also with the fingertips pitched towards the drawer face, which
    sets the wrist back off the worktop."""

    RETRY_PITCH = 0.45    # rad: fingertips tilted forward on the second descent
    SHORT = 0.005         # a stall this far above the hook's exit depth is a blocked descent
    CLOSE_STEPS = 10      # closing on a knob's neck
    HOOK_DEPTH = 0.012    # the hook's descent ends this far above the hook point ...
    PINCH_DEPTH = 0.004   # ... a pinch's this far above the neck's axis
    # New grasps after a blocked descent or a stalled pull: (at the handle's end away from the
    # robot, fingertips pitched forward). A close, low reach can bring the forearm down on the
    # worktop's edge (the far end or the pitch keeps it off); a far reach pulls out of range.
    RETRY_PLAN = ((True, False), (True, True), (False, True))

    def __init__(self, env: KitchenEnv):
        self.env = env
        self.phase = "approach"
        self._recent: list[np.ndarray] = []
        self._rot: np.ndarray | None = None  # held grip orientation (set for the retry only)
        self._closing = 0
        self._pull_z: float | None = None
        self._retries = 0
        self.pinch = env.drawer.pinch
        away = np.sign(env.site_pos(env.drawer.handle_site)[0] - base_xy(env)[0])
        self._far_end = np.array([away * env.drawer.hook_slack, 0.0, 0.0])
        self._along = np.zeros(3)  # where along the handle the fingers go (its middle at first)

    def stalled(self, eef: np.ndarray, window: int = 15, tol: float = 0.002) -> bool:
        """True when the end effector has moved less than tol over the last window steps."""
        self._recent = (self._recent + [eef])[-window:]
        return len(self._recent) == window and np.linalg.norm(self._recent[-1] - self._recent[0]) < tol

    def move(self, target, gain: float = 1.0, max_speed: float = 1.0, gripper: float = 1.0) -> np.ndarray:
        a = move_action(self.env, target, gripper=gripper, gain=gain, max_speed=max_speed)
        return a if self._rot is None else orient(self.env, a, self._rot)

    def act(self) -> np.ndarray:
        env = self.env
        hook = env.site_pos(env.drawer.handle_site) + env.drawer.hook_offset + self._along
        above = hook + np.array([0.0, 0.0, 0.10])
        eef = env.eef_pos()
        open_hand = -1.0 if self.pinch else 1.0  # gripper on the way down
        if self.phase == "approach":
            turned = self._rot is None or np.linalg.norm(rot_error(env, self._rot)) < 0.1
            if np.linalg.norm(eef - above) < 0.02 and turned:
                self.phase = "descend"
            return self.move(above, gain=1.5, gripper=open_hand)
        if self.phase == "descend":
            self._descend_step(eef, hook)
            return self.move(hook, gain=1.2, max_speed=0.6, gripper=open_hand)
        if self.phase == "close":
            self._closing += 1
            if self._closing >= self.CLOSE_STEPS:
                self._pull_z = eef[2]  # pull level with the pinch: pressing down jams the slide
                self.phase = "pull"
            return self.move(hook, gain=1.0, max_speed=0.3)
        if self.phase == "pull":
            self._pull_step(eef)
            target = np.array([hook[0], hook[1] - 0.08, hook[2] if self._pull_z is None else self._pull_z])
            return self.move(target, gain=1.0, max_speed=0.5)
        return self.move(eef + np.array([0.0, 0.0, 0.05]))

    def _pull_step(self, eef: np.ndarray) -> None:
        """Done when open; a pull that stalls short of open (the forearm caught on the worktop's
        edge, the hand slipped off) lifts, pitches the fingertips forward and grasps again."""
        if self.env.task_state()["open_fraction"] >= 0.97:
            self.phase = "release"
        elif self.stalled(eef, window=25) and self._retries < len(self.RETRY_PLAN):
            self._retry()

    def _retry(self) -> None:
        """Lift back above the handle and grasp again, as the next step of RETRY_PLAN says."""
        far, pitched = self.RETRY_PLAN[self._retries]
        self._retries += 1
        self._along = self._far_end if far else np.zeros(3)
        self._rot = target_rot(self.env, self.RETRY_PITCH) if pitched else None
        self._recent, self._closing, self._pull_z = [], 0, None
        self.phase = "approach"

    def _descend_step(self, eef: np.ndarray, hook: np.ndarray) -> None:
        """Down to the hook depth; a descent blocked high lifts back and retries pitched forward."""
        grip = "close" if self.pinch else "pull"
        depth = hook[2] + (self.PINCH_DEPTH if self.pinch else self.HOOK_DEPTH)
        if eef[2] < depth:
            self.phase = grip
        elif self.stalled(eef):
            if eef[2] > depth + self.SHORT and self._retries < len(self.RETRY_PLAN):
                self._retry()  # blocked high
            else:
                self.phase = grip
                self._recent = []


EXPERTS = {"OpenDrawer": OpenDrawerExpert}
# Experts of the other fixture families, imported on first use (they build on move_action above).
EXPERT_FAMILIES = [
    "clo.demos.experts_sink:SINK_EXPERTS",
    "clo.demos.experts_microwave:MICROWAVE_EXPERTS",
    "clo.demos.experts_cabinet:CABINET_EXPERTS",
    "clo.demos.experts_stove_coffee:STOVE_COFFEE_EXPERTS",
]


def all_experts() -> dict:
    experts = dict(EXPERTS)
    for spec in EXPERT_FAMILIES:
        module, name = spec.split(":")
        for task, cls in getattr(importlib.import_module(module), name).items():
            experts.setdefault(task, cls)
    return experts


def make_expert(env: KitchenEnv):
    experts = all_experts()
    try:
        return experts[env.task_name](env)
    except KeyError:
        raise KeyError(f"no scripted expert for task {env.task_name!r}; known: {sorted(experts)}") from None
