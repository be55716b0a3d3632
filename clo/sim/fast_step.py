"""The fast step path of :class:`clo.sim.kitchen_env.KitchenEnv` (``fast_step = True``).

robosuite's PandaOmron, its composite controller and its OSC / base / torso / gripper controllers
still compute every control input; what goes is work whose result is constant or unread:

- ``action_limits`` (read three times per physics substep through ``action_dim``) is rebuilt from
  the part controllers' configs with a dozen ``np.concatenate`` calls each time: cached per
  composite controller;
- ``WheeledRobot.control`` fancy-indexes ``actuator_ctrlrange`` for every part at every substep:
  the ranges (model constants) are cached per model and composite controller;
- the gripper's and the base's controllers output a function of their goal alone (no
  interpolator: ``bias + weight * goal``), and the goal changes only at the policy step, so their
  ``ctrl`` entries written at the first substep hold for the other 24: they run once per control
  step, at the policy step (robosuite's own code), and are not rerun at the substeps;
- the composite controller's ``update_state`` looks the arm's base-centre site up by name twice
  per substep: the id is cached;
- the arm's OSC and the torso's joint-position controller run at every substep with less Python
  around robosuite's kernels (:mod:`clo.sim.fast_control`), and between policy steps as one
  compiled call each that calls robosuite's kernels (:mod:`clo.sim.osc_kernel`);
- the proprioception buffers ``WheeledRobot.control`` fills at each policy step (``recent_qpos``,
  ``recent_ee_pose``, ``recent_ee_acc``, ...) feed robosuite's observables and rewards, which clo
  does not read: not filled;
- :func:`advance` is ``MujocoEnv.step`` for ``KitchenEnv.step_action``: ``mj_step1``, the robot's
  control, ``mj_step2`` per substep, without robosuite's wrappers, observables and reward.

robosuite's goals (``set_goal`` of every part) are still set by robosuite's own code at each policy
step.

Each replacement does the same floating-point operations on the same arrays, so the control inputs
are bit-identical (``tests/test_sim_speed.py`` compares against the stock path). The robot and
controller objects get a subclass of their own class (``__class__`` swap), undone by :func:`restore`.
Only robosuite 1.5.2's ``WheeledRobot``, ``OperationalSpaceController`` and
``JointPositionController`` are swapped; anything else runs stock code.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np
import robosuite
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.controllers.parts.generic.joint_pos import JointPositionController
from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
from robosuite.controllers.parts.mobile_base.joint_vel import MobileBaseJointVelocityController
from robosuite.robots.wheeled_robot import WheeledRobot

from clo.sim.fast_control import FastJointPosition, FastOSC

SUPPORTED = robosuite.__version__ == "1.5.2"
FLAG = "_clo_fast"
#: part controllers whose output is a function of their goal alone when they have no interpolator
GOAL_ONLY = (SimpleGripController, MobileBaseJointVelocityController)


def _limits(robot) -> tuple:
    cached = robot.__dict__.get("_clo_limits")
    if cached is None or cached[0] is not robot.composite_controller:
        lo, hi = WheeledRobot.action_limits.fget(robot)
        cached = (robot.composite_controller, np.asarray(lo), np.asarray(hi))
        robot.__dict__["_clo_limits"] = cached
    return cached


def _ctrl_ranges(robot) -> dict:
    """part -> (actuator indexes, low, high), as WheeledRobot.control indexes them each substep."""
    model = robot.sim.model._model
    key = (robot.composite_controller, model, robot._ref_actuators_indexes_dict)
    cached = robot.__dict__.get("_clo_ranges")
    if cached is None or any(a is not b for a, b in zip(cached[0], key)):
        ranges = {}
        for part, idx in robot._ref_actuators_indexes_dict.items():
            idx = np.asarray(idx, dtype=int)
            ranges[part] = (idx, robot.sim.model.actuator_ctrlrange[idx, 0], robot.sim.model.actuator_ctrlrange[idx, 1])
        cached = (key, ranges)
        robot.__dict__["_clo_ranges"] = cached
    return cached[1]


def _clip(values, low, high):
    """np.clip's values without its wrappers (minimum of maximum, NaN included)."""
    return np.minimum(np.maximum(values, low), high)


def _writer(run, idx, low, high, ctrl):
    """A substep's ctrl write for a part without a compiled one: run_controller, clipped."""
    def write() -> None:
        ctrl[idx] = _clip(run(), low, high)
    return write


class _Plan(NamedTuple):
    """What one control step runs, built at its policy step after the goals are set."""

    #: (arm controller, base-centre site id): ``update_state``'s ``update_origin`` calls
    origins: list
    #: per enabled part in robosuite's order, (run, actuator indexes, low, high); ``run`` is its
    #: run_controller (the fast body directly where the fast class applies: its conditions hold
    #: until the next goal)
    parts: list
    #: the substeps' ctrl writers. The held parts are left out (their output is a function of
    #: their goal alone, so the ctrl entries written at the policy step hold until the next); the
    #: arm's OSC and the torso use their compiled substep (:mod:`clo.sim.osc_kernel`) where it applies
    writers: list
    #: the origins a substep must update: those of arms whose writer reads the controller's
    #: origin attributes (a compiled one reads the site itself)
    substep_origins: list


def _plan(robot) -> _Plan:
    cc = robot.composite_controller
    ranges = _ctrl_ranges(robot)
    ctrl = robot.sim.data._data.ctrl
    parts, writers, compiled_parts = [], [], set()
    for part, c in cc.part_controllers.items():
        if robot._enabled_parts.get(part, False):
            fast = getattr(type(c), FLAG, False) and c._fast_ok()
            run = c._clo_run if fast else c.run_controller
            parts.append((run, *ranges[part]))
            if isinstance(c, GOAL_ONLY) and getattr(c, "interpolator", None) is None:
                continue
            compiled = c.substep_writer(*ranges[part]) if fast and hasattr(c, "substep_writer") else None
            if compiled is not None:
                compiled_parts.add(part)
            writers.append(compiled or _writer(run, *ranges[part], ctrl))
    origins, substep_origins = [], []
    for arm in cc.arms:
        c = cc.part_controllers[arm]
        origins.append((c, robot.sim.model.site_name2id(f"{c.naming_prefix}{c.part_name}_center")))
        if arm not in compiled_parts:
            substep_origins.append(origins[-1])
    return _Plan(origins, parts, writers, substep_origins)


def _update_origins(data, origins) -> None:
    """The composite controller's ``update_state``: each arm's origin from its base-centre site."""
    site_xpos, site_xmat = data.site_xpos, data.site_xmat
    for controller, site_id in origins:
        controller.update_origin(np.array(site_xpos[site_id]), np.array(site_xmat[site_id].reshape([3, 3])))


class FastWheeledRobot(WheeledRobot):
    _clo_fast = True

    @property
    def action_limits(self):
        _, lo, hi = _limits(self)
        return lo.copy(), hi.copy()

    @property
    def action_dim(self):
        return _limits(self)[1].shape[0]

    def control(self, action, policy_step=False):
        """WheeledRobot.control without the proprioception buffers (``recent_qpos``,
        ``recent_ee_pose``, ...: robosuite's observables and rewards read them, clo does not)."""
        assert len(action) == self.action_dim, f"expected a {self.action_dim}-D action, got {len(action)}"
        if policy_step:  # once per control step: robosuite's own set_goal for every part
            _swap_controllers(self)
            self.composite_controller.set_goal(action)
            self.__dict__["_clo_plan"] = _plan(self)
        self._run_parts(policy_step)

    def reset(self, *args, **kwargs):
        """WheeledRobot.reset; the plan (bound to this ``MjData``'s arrays) goes with the old state."""
        self.__dict__.pop("_clo_plan", None)
        return super().reset(*args, **kwargs)

    def _plan(self) -> _Plan:
        plan = self.__dict__.get("_clo_plan")
        if plan is None:
            plan = self.__dict__["_clo_plan"] = _plan(self)
        return plan

    def _run_parts(self, policy_step: bool) -> None:
        """The composite controller's run_controller (update_state, then each enabled part) and the
        clipped ctrl writes; at a substep the held parts are not rerun."""
        plan, data = self._plan(), self.sim.data._data
        _update_origins(data, plan.origins)
        if policy_step:
            ctrl = data.ctrl
            for run, idx, low, high in plan.parts:
                ctrl[idx] = _clip(run(), low, high)
        else:
            for write in plan.writers:
                write()

    def substeps(self, model, data, count: int) -> None:
        """``count`` physics substeps after a policy step: ``mj_step1``, the writers, ``mj_step2``.
        Only the arms without a compiled writer get ``update_state``'s origin at every substep;
        every arm gets it after the last (``mj_step2`` leaves site poses as ``mj_step1`` set
        them), which is where the next policy step's ``set_goal`` reads it."""
        plan = self._plan()
        step1, step2, writers, substep_origins = mujoco.mj_step1, mujoco.mj_step2, plan.writers, plan.substep_origins
        for _ in range(count):
            step1(model, data)
            if substep_origins:
                _update_origins(data, substep_origins)
            for write in writers:
                write()
            step2(model, data)
        _update_origins(data, plan.origins)


_FAST = {
    WheeledRobot: FastWheeledRobot,
    OperationalSpaceController: FastOSC,
    JointPositionController: FastJointPosition,
}
_STOCK = {fast: stock for stock, fast in _FAST.items()}


def _swap_controllers(robot) -> None:
    for controller in robot.composite_controller.part_controllers.values():
        fast = _FAST.get(type(controller))
        if fast is not None:
            controller.__class__ = fast


def advance(env, action: np.ndarray) -> None:
    """MujocoEnv.step (lite physics, one robot that :func:`prepare` took, no viewer) without what
    clo does not read: the reward (``KitchenEnv.step_action`` checks success itself, after the
    latches) and the observations (robosuite's are off on this path). The substeps call MuJoCo and
    the robot directly instead of through robosuite's wrappers and ``_pre_action``."""
    if env.done:
        raise ValueError("executing action in terminated episode")
    env.timestep += 1
    robot = env.robots[0]
    assert len(action) == robot.action_dim, f"expected a {robot.action_dim}-D action, got {len(action)}"
    model, data = env.sim.model._model, env.sim.data._data
    mujoco.mj_step1(model, data)
    robot.control(action, policy_step=True)
    mujoco.mj_step2(model, data)
    robot.substeps(model, data, int(env.control_timestep / env.model_timestep) - 1)
    env.cur_time += env.control_timestep
    env.done = (env.timestep >= env.horizon) and not env.ignore_done


def prepare(robot) -> bool:
    """Give ``robot`` (and its controllers) the fast classes; False where they do not apply."""
    if getattr(type(robot), FLAG, False):
        return True
    fast = _FAST.get(type(robot)) if SUPPORTED else None
    if fast is None:
        return False
    robot.__class__ = fast
    _swap_controllers(robot)
    return True


def restore(robot) -> None:
    """Back to robosuite's own classes (the stock path)."""
    for obj in (robot, *robot.composite_controller.part_controllers.values()):
        stock = _STOCK.get(type(obj))
        if stock is not None:
            obj.__class__ = stock
