"""A robosuite manipulation env for procedural kitchen scenes with a PandaOmron robot.

Task classes subclass :class:`KitchenEnv` and implement ``sample_layout`` (fixtures, robot pose,
objects), ``init_articulation`` (joint states at step 0), ``check_success`` and
``instruction``. Everything random is drawn from the case seed, never from global state.
"""
from __future__ import annotations

import copy
import os
import xml.etree.ElementTree as ET
from collections import OrderedDict

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

import clo.sim.quiet_robosuite  # noqa: E402,F401  (before any robosuite import)
from clo.sim import fast_step as fast_path  # noqa: E402
from clo.sim import textures  # noqa: E402
from clo.sim.appearance import draw_style  # noqa: E402
from clo.sim.cases import Case  # noqa: E402
from clo.sim.frame import IDENTITY, TaskFrame, quat_yaw, yaw_quat  # noqa: E402
from clo.sim.objects import build_object  # noqa: E402
from clo.sim.spec import CONTROL_FREQ, ROBOT_CAMERAS, Layout, neutral_action  # noqa: E402
from clo.sim.styling import apply_style  # noqa: E402
from robosuite.controllers import load_composite_controller_config  # noqa: E402
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv  # noqa: E402
from robosuite.models.arenas import EmptyArena  # noqa: E402
from robosuite.models.robots import RobotModel  # noqa: E402
from robosuite.models.tasks import ManipulationTask  # noqa: E402

ARM_START_QPOS = np.array([-0.01613, -1.03447, -0.02398, -2.27551, 0.03932, 1.51639, 0.69616])
ARM_INIT_NOISE = 0.02
BODY_PART_ORDERING = ["right", "right_gripper", "base", "torso"]
SETTLE_STEPS = 10
EEF_SITE = "gripper0_right_grip_site"


class KitchenEnv(ManipulationEnv):
    task_name = "Kitchen"
    #: Skip work whose results clo never reads (robosuite's observables) or that is constant
    #: (action limits, control ranges, site ids; :mod:`clo.sim.fast_step`). The physics, the
    #: controllers and every control input are unchanged (tests/test_sim_speed.py checks the
    #: joint positions against ``fast_step = False``, robosuite's stock path). ``CLO_STOCK_STEP=1``
    #: in the environment makes the stock path the default (``benchmarks/bench_protocol.py --stock``).
    fast_step: bool = os.environ.get("CLO_STOCK_STEP", "0") != "1"
    #: every case's kitchen turned by this many quarter turns about world z (:meth:`Layout.turned`;
    #: 0 in every protocol: a test sets it to check that a policy works at any heading)
    quarter_turns: int = 0

    def __init__(self, case: Case | None = None):
        cfg = load_composite_controller_config(robot="PandaOmron")
        cfg["composite_controller_specific_configs"] = {"body_part_ordering": list(BODY_PART_ORDERING)}
        self.case = case
        self.layout: Layout | None = None
        self._frame = IDENTITY
        self._init_rng = None
        if case is not None:
            self._sample_case(case)
        super().__init__(
            robots="PandaOmron", controller_configs=cfg, use_camera_obs=False, has_renderer=False,
            has_offscreen_renderer=False, ignore_done=True, horizon=10**6, control_freq=CONTROL_FREQ,
            initialization_noise={"magnitude": 0.0, "type": "gaussian"}, hard_reset=True,
            renderer="mujoco",
        )

    # ---------------------------------------------------------------- task interface
    def sample_layout(self, rng: np.random.Generator) -> Layout:
        raise NotImplementedError

    def init_articulation(self, rng: np.random.Generator) -> None:
        """Set task joints (after objects are placed, before the settle steps)."""

    def check_success(self) -> bool:
        raise NotImplementedError

    def instruction(self) -> str:
        raise NotImplementedError

    def update_latches(self) -> None:
        """Update latched task state (e.g. microwave on) after every control step. Default: none."""

    def latch_state(self) -> dict:
        """Latched state that is not part of the MuJoCo state; stored with episodes and demos."""
        return {}

    def set_latch_state(self, state: dict) -> None:
        """Restore latched state (replay). Default: nothing to restore."""

    def task_state(self) -> dict:
        """Task quantities useful to experts, tests and traces (privileged; never to policies)."""
        return {}

    # ---------------------------------------------------------------- cases
    @staticmethod
    def _case_rngs(case: Case) -> tuple[np.random.Generator, np.random.Generator]:
        """The case's two streams: the layout's and the initial state's."""
        layout_seq, init_seq = np.random.SeedSequence(case.seed).spawn(2)
        return np.random.default_rng(layout_seq), np.random.default_rng(init_seq)

    @classmethod
    def layout_for(cls, case: Case) -> Layout:
        """The case's Layout without building the simulator (the same one the env builds)."""
        return cls.__new__(cls).sample_layout(cls._case_rngs(case)[0]).turned(cls.quarter_turns)

    def _sample_case(self, case: Case) -> None:
        layout_rng, self._init_rng = self._case_rngs(case)
        self.layout = self.sample_layout(layout_rng).turned(self.quarter_turns)
        self._frame = self.layout.task_frame

    def reset_to_case(self, case: Case) -> None:
        """Build the case's scene, place everything, settle, and leave the env at step 0."""
        self.case = case
        self._sample_case(case)
        self.deterministic_reset = False
        self.reset()
        self._settle()

    def _settle(self) -> None:
        for _ in range(SETTLE_STEPS):
            super().step(neutral_action())
            self.update_latches()
        self.step_count = 0
        self.start_controller_state = self.controller_state()

    def controller_state(self) -> dict:
        """Controller memory outside the MuJoCo state (the gripper's ramped command)."""
        return {"gripper_current_action": self.robots[0].gripper["right"].current_action.tolist()}

    def set_controller_state(self, state: dict) -> None:
        if "gripper_current_action" in state:
            self.robots[0].gripper["right"].current_action = np.array(state["gripper_current_action"])

    def restore(self, model_xml: str, state: np.ndarray, case: Case, latches: dict | None = None,
                controller_state: dict | None = None) -> None:
        """Rebuild a recorded episode: model XML, then the flattened MuJoCo state of step 0."""
        self.case = case
        self._sample_case(case)
        self._load_model()  # the python-side model must match the XML for robosuite's id maps
        self.reset_from_xml_string(textures.localize(model_xml))  # this machine's texture bank
        self.sim.set_state_from_flattened(np.asarray(state))
        self.sim.forward()
        self.robots[0].composite_controller.reset()
        self.set_latch_state(latches or {})
        self.set_controller_state(controller_state or {})
        self.step_count = 0

    @property
    def ep_meta(self) -> dict:
        lay = self.layout
        return {
            "task": self.task_name, "case": vars(self.case), "instruction": self.instruction(),
            "robot_base_pos": lay.robot_pos, "robot_base_yaw": lay.robot_yaw, "task_frame": lay.frame,
            "object_cfgs": [vars(o) for o in lay.objects], "fixture_classes": lay.fixture_classes,
            "controller_state": getattr(self, "start_controller_state", {}),
            **lay.meta,
        }

    # ---------------------------------------------------------------- robosuite hooks
    def _load_model(self):
        super()._load_model()
        lay = self.layout
        robot = self.robots[0].robot_model
        robot.set_base_xpos(np.array([lay.robot_pos[0], lay.robot_pos[1], 0.0]))
        robot.set_base_ori(np.array([0.0, 0.0, lay.robot_yaw]))
        support = robot.worldbody.find(".//body[@name='mobilebase0_support']")
        for cam_name, c in ROBOT_CAMERAS.items():
            if support.find(f"camera[@name='{cam_name}']") is None:
                ET.SubElement(support, "camera", name=cam_name, mode="fixed",
                              pos=" ".join(map(str, c["pos"])), quat=" ".join(map(str, c["quat"])),
                              fovy=str(c["fovy"]))
        arena = EmptyArena()
        for fixture in lay.fixtures:
            arena.worldbody.append(copy.deepcopy(fixture))
        self.objects = [build_object(o) for o in lay.objects]
        self.model = ManipulationTask(mujoco_arena=arena, mujoco_robots=[robot],
                                      mujoco_objects=self.objects or None)
        style = draw_style(self.case)   # materials and lights only: the physics is unchanged
        anchor_x = float(self.frame.point_to_task([lay.robot_pos[0], lay.robot_pos[1], 0.0])[0])
        apply_style(self.model, style, lay.fixture_classes, self.frame, anchor_x)
        lay.meta.setdefault("variation", {}).update(style.variation())

    def _load_robots(self):
        # robosuite 1.5.2 compiles each robot's MJCF on its own at every hard reset
        # (Robot.load_model -> RobotModel.set_mujoco_model) and never reads that model again: the
        # scene's compile is the simulator. The fast path skips it (0.13-0.3 s per reset); the
        # stock path keeps it, so tests/test_sim_speed.py's stock-vs-fast rollouts check that
        # the robot and the scene are the same without it.
        if not self.fast_step:
            return super()._load_robots()
        compile_robot_alone = RobotModel.set_mujoco_model
        RobotModel.set_mujoco_model = _no_robot_only_model
        try:
            super()._load_robots()
        finally:
            RobotModel.set_mujoco_model = compile_robot_alone

    def _reset_internal(self):
        robot = self.robots[0]
        noise = self._init_rng.normal(0.0, ARM_INIT_NOISE, len(ARM_START_QPOS))
        robot.init_qpos = ARM_START_QPOS + noise
        robot.init_torso_qpos = np.array([0.0])
        super()._reset_internal()
        if not self.deterministic_reset:
            for spec in self.layout.objects:
                self.set_obj_pose(spec.name, spec.pos, spec.yaw, forward=False)
            self.init_articulation(self._init_rng)
        self.sim.forward()
        self.step_count = 0

    def _fast_path(self) -> bool:
        """Whether this step takes the fast path (else robosuite's own classes are put back)."""
        robot = self.robots[0]
        if self.fast_step and len(self.robots) == 1 and fast_path.prepare(robot):
            return True
        fast_path.restore(robot)
        return False

    def _pre_action(self, action, policy_step=False):
        robot = self.robots[0]
        if not self._fast_path():
            return super()._pre_action(action, policy_step)
        # RobotEnv._pre_action, for the single robot: its slice of the action is the whole action
        assert len(action) == robot.action_dim, f"expected a {robot.action_dim}-D action, got {len(action)}"
        robot.control(action, policy_step=policy_step)

    def _update_observables(self, force=False):
        # robosuite's observables are sensors on the MuJoCo data (no side effects on the state);
        # clo builds its observations itself (clo.obs), so they are only computed when forced (reset)
        if force or not self.fast_step:
            super()._update_observables(force=force)

    def _get_observations(self, force_update=False):
        if force_update or not self.fast_step:
            return super()._get_observations(force_update=force_update)
        return OrderedDict()

    def reward(self, action=None):
        return float(self.check_success())

    def _check_success(self):
        return self.check_success()

    # ---------------------------------------------------------------- stepping
    def step_action(self, action: np.ndarray) -> bool:
        """Apply one 12-D action for one control step; return task success after it."""
        action = np.asarray(action, dtype=float)
        if self._fast_path() and self.lite_physics and self.viewer is None:
            fast_path.advance(self, action)
        else:
            super().step(action)
        self.update_latches()
        self.step_count += 1
        return bool(self.check_success())

    # ---------------------------------------------------------------- helpers for tasks
    def joint_qpos(self, name: str) -> float:
        # sim.data.get_joint_qpos's value; the address (robosuite looks it up by name at each call:
        # check_success reads joints every step) is cached per compiled model
        model = self.sim.model._model
        cache = self.__dict__.get("_qpos_addr")
        if cache is None or cache[0] is not model:
            cache = self._qpos_addr = (model, {})
        addr = cache[1].get(name)
        if addr is None:
            addr = cache[1][name] = self.sim.model.get_joint_qpos_addr(name)
        if isinstance(addr, tuple):
            return float(self.sim.data.qpos[addr[0] : addr[1]])
        return float(self.sim.data.qpos[addr])

    def set_joint_qpos(self, name: str, value: float) -> None:
        self.sim.data.set_joint_qpos(name, value)
        self.sim.forward()

    # ---------------------------------------------------------------- the task frame
    # Experts and task predicates read positions and rotations through these task-frame
    # accessors (never sim.data's world quantities), so they hold at any world yaw of the kitchen.
    @property
    def frame(self) -> TaskFrame:
        """World pose of the task frame (:mod:`clo.sim.frame`)."""
        return self._frame

    def to_task(self, vec) -> np.ndarray:
        """A world direction in the task frame."""
        return self._frame.to_task(vec)

    def to_world(self, vec) -> np.ndarray:
        """A task-frame direction in the world."""
        return self._frame.to_world(vec)

    def site_pos(self, name: str) -> np.ndarray:
        return self._frame.point_to_task(self.sim.data.get_site_xpos(name))

    def site_xmat(self, name: str) -> np.ndarray:
        return self._frame.mat_to_task(self.sim.data.get_site_xmat(name))

    def eef_pos(self) -> np.ndarray:
        return self.site_pos(EEF_SITE)

    def eef_xmat(self) -> np.ndarray:
        return self.site_xmat(EEF_SITE)

    def body_pos(self, name: str) -> np.ndarray:
        return self._frame.point_to_task(self.sim.data.get_body_xpos(name))

    def body_xmat(self, name: str) -> np.ndarray:
        return self._frame.mat_to_task(self.sim.data.get_body_xmat(name))

    def body_yaw(self, name: str) -> float:
        """Yaw of a body about z, in the task frame."""
        return quat_yaw(self.sim.data.get_body_xquat(name)) - self._frame.yaw

    def geom_pos(self, name: str) -> np.ndarray:
        return self._frame.point_to_task(self.sim.data.geom_xpos[self.sim.model.geom_name2id(name)])

    # ---------------------------------------------------------------- layout objects (by spec name)
    def _obj_index(self, name: str) -> int:
        return [o.name for o in self.layout.objects].index(name)

    def obj_body(self, name: str) -> str:
        """The root body of the layout object called ``name``."""
        return self.objects[self._obj_index(name)].root_body

    def obj_pos(self, name: str) -> np.ndarray:
        return self.body_pos(self.obj_body(name))

    def obj_yaw(self, name: str) -> float:
        return self.body_yaw(self.obj_body(name))

    def set_obj_pose(self, name: str, pos, yaw: float = 0.0, forward: bool = True) -> None:
        """Put a free layout object at a task-frame position, turned by ``yaw`` about z."""
        obj = self.objects[self._obj_index(name)]
        world = self._frame.point_to_world(pos)
        self.sim.data.set_joint_qpos(obj.joints[0], np.concatenate([world, yaw_quat(self._frame.yaw + yaw)]))
        if forward:
            self.sim.forward()

    def model_xml(self) -> str:
        """The MJCF source the simulator was compiled from (full precision, unlike a decompile)."""
        return self.model.get_xml()


def _no_robot_only_model(robot_model, mujoco_model=None) -> None:
    robot_model.mujoco_model = mujoco_model
