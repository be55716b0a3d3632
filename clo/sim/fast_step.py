"""The fast step path of :class:`clo.sim.kitchen_env.KitchenEnv` (``fast_step = True``).

robosuite's PandaOmron, its composite controller and its OSC / base / torso / gripper controllers
still compute every control input; what goes is work whose result is constant or unread:

- ``action_limits`` (read three times per physics substep through ``action_dim``) is rebuilt from
  the part controllers' configs with a dozen ``np.concatenate`` calls each time: cached per
  composite controller;
- ``WheeledRobot.control`` fancy-indexes ``actuator_ctrlrange`` for every part at every substep:
  the ranges (model constants) are cached per model and composite controller;
- the OSC reads its reference site with four name lookups and four ``mj_jacSite`` calls (one for
  each of jacp, jacr, and again inside the two site-velocity helpers): one lookup, cached, and one
  ``mj_jacSite`` call that fills both, with the same ``np.dot`` for the velocities.

Each replacement does the same floating-point operations on the same arrays, so the control inputs
are bit-identical (``tests/test_sim_speed.py`` compares against the stock path). The robot and
controller objects get a subclass of their own class (``__class__`` swap), undone by :func:`restore`.
Only robosuite 1.5.2's ``WheeledRobot`` and ``OperationalSpaceController`` are swapped; anything
else runs stock code.
"""
from __future__ import annotations

import mujoco
import numpy as np
import robosuite
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.robots.wheeled_robot import WheeledRobot

SUPPORTED = robosuite.__version__ == "1.5.2"
FLAG = "_clo_fast"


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
            ranges[part] = (idx, robot.sim.model.actuator_ctrlrange[idx, 0], robot.sim.model.actuator_ctrlrange[idx, 1])
        cached = (key, ranges)
        robot.__dict__["_clo_ranges"] = cached
    return cached[1]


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
        if policy_step:   # once per control step: the goal and robosuite's buffers, stock code
            super().control(action, policy_step=True)
            _swap_controllers(self)
            return
        # WheeledRobot.control for a substep (no new goal), with the control ranges cached
        assert len(action) == self.action_dim, f"expected a {self.action_dim}-D action, got {len(action)}"
        applied_action_dict = self.composite_controller.run_controller(self._enabled_parts)
        ranges = _ctrl_ranges(self)
        ctrl = self.sim.data.ctrl
        for part_name, applied_action in applied_action_dict.items():
            idx, low, high = ranges[part_name]
            ctrl[idx] = np.clip(applied_action, low, high)


class FastOSC(OperationalSpaceController):
    _clo_fast = True

    def _update_single_reference(self, name: str, index: int):
        if self.num_ref_sites != 1:
            return super()._update_single_reference(name, index)
        model, data = self.sim.model._model, self.sim.data._data
        cached = self.__dict__.get("_clo_site")
        if cached is None or cached[0] is not model or cached[1] != name:
            cached = (model, name, self.sim.model.site_name2id(name))
            self.__dict__["_clo_site"] = cached
        ref_id = cached[2]
        self.ref_pos[:] = np.array(data.site_xpos[ref_id])
        self.ref_ori_mat[:, :] = np.array(data.site_xmat[ref_id].reshape([3, 3]))
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, jacr, ref_id)
        self.ref_pos_vel[:] = np.dot(jacp, data.qvel)
        self.ref_ori_vel[:] = np.dot(jacr, data.qvel)
        self.J_pos[:, :] = jacp[:, self.qvel_index]
        self.J_ori[:, :] = jacr[:, self.qvel_index]
        self.J_full[:, :] = np.vstack([self.J_pos, self.J_ori])


_FAST = {WheeledRobot: FastWheeledRobot, OperationalSpaceController: FastOSC}
_STOCK = {fast: stock for stock, fast in _FAST.items()}


def _swap_controllers(robot) -> None:
    for controller in robot.composite_controller.part_controllers.values():
        fast = _FAST.get(type(controller))
        if fast is not None:
            controller.__class__ = fast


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
