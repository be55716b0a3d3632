"""Per-substep controller work of the fast step path (:mod:`clo.sim.fast_step`).

robosuite recomputes every part controller at each of the 25 physics substeps of a control step.
Here the arm's OSC and the torso's joint-position controller still run at every substep, on
robosuite's own numba kernels (``opspace_matrices``, ``nullspace_torques``,
``orientation_error``), with the same numpy operations in the same order as robosuite 1.5.2's
``run_controller``; what goes is Python overhead around them:

- state reads go to the raw ``mujoco.MjData`` (robosuite's binding wrapper resolves every field
  through Python lambdas), with the site ids and index arrays cached per model;
- one ``mj_jacSite`` call per site fills jacp and jacr (robosuite calls it once per quantity:
  four times for the reference site, twice for the base centre), into buffers kept per model.

The results are bit-identical to the stock path (``tests/test_sim_speed.py``). Configurations that
these replacements do not cover (interpolators, a world input frame, several reference sites,
coupled OSC) fall back to robosuite's own methods.
"""

from __future__ import annotations

import mujoco
import numpy as np
from robosuite.controllers.parts.arm.osc import OperationalSpaceController
from robosuite.controllers.parts.generic.joint_pos import JointPositionController
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error


def _block(index) -> slice | None:
    """``index`` as a slice where it is a contiguous run (a slice copy is cheaper than fancy indexing)."""
    index = list(index)
    if index and index == list(range(index[0], index[0] + len(index))):
        return slice(index[0], index[0] + len(index))
    return None


class _Buffers:
    """Per model: index arrays, site ids and scratch buffers one controller reads each substep."""

    def __init__(self, controller, model, sites: tuple[str, ...]):
        self.model = model
        self.sites = sites
        self.qpos_index = np.asarray(controller.qpos_index)
        self.qvel_index = np.asarray(controller.qvel_index)
        self.qvel_block = _block(controller.qvel_index)
        self.full_mass = np.ndarray(shape=(model.nv, model.nv), dtype=np.float64, order="C")
        self.site_ids = [controller.sim.model.site_name2id(name) for name in sites]
        self.jacs = [(np.zeros((3, model.nv)), np.zeros((3, model.nv))) for _ in sites]

    def mass_matrix(self) -> np.ndarray:
        """robosuite's ``mass_matrix[qvel_index, :][:, qvel_index]``: the same entries, and the same
        (Fortran) layout, so that the numba kernels run the same compiled specialisation."""
        if self.qvel_block is not None:
            return np.asfortranarray(self.full_mass[self.qvel_block, self.qvel_block])
        return self.full_mass[self.qvel_index, :][:, self.qvel_index]


def _buffers(controller, sites: tuple[str, ...] = ()) -> _Buffers:
    model = controller.sim.model._model
    cached = controller.__dict__.get("_clo_buffers")
    if cached is None or cached.model is not model or cached.sites != sites:
        cached = _Buffers(controller, model, sites)
        controller.__dict__["_clo_buffers"] = cached
    return cached


def _joint_state(controller, buf: _Buffers, data) -> None:
    """Controller.update's joint and mass-matrix reads (lite physics: no ``sim.forward``)."""
    controller.joint_pos = data.qpos[buf.qpos_index]
    controller.joint_vel = data.qvel[buf.qvel_index]
    mujoco.mj_fullM(buf.model, buf.full_mass, data.qM)
    controller.mass_matrix = buf.mass_matrix()


def _site_velocity(buf: _Buffers, data, qvel, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Site ``k``'s jacobians (one ``mj_jacSite``) and robosuite's ``np.dot(jac, qvel)`` velocities."""
    jacp, jacr = buf.jacs[k]
    mujoco.mj_jacSite(buf.model, data, jacp, jacr, buf.site_ids[k])
    return np.dot(jacp, qvel), np.dot(jacr, qvel)


class FastOSC(OperationalSpaceController):
    _clo_fast = True

    def _fast_ok(self) -> bool:
        return (
            self.num_ref_sites == 1
            and self.interpolator_pos is None
            and self.interpolator_ori is None
            and self.input_ref_frame == "base"
            and self.uncoupling
            and self.lite_physics
        )

    def _update_single_reference(self, name: str, index: int):
        if self.num_ref_sites != 1:
            return super()._update_single_reference(name, index)
        buf = _buffers(self, (name, f"{self.naming_prefix}{self.part_name}_center"))
        data = self.sim.data._data
        self._read_reference(buf, data, data.qvel)

    def _read_reference(self, buf: _Buffers, data, qvel) -> None:
        ref_id = buf.site_ids[0]
        self.ref_pos[:] = data.site_xpos[ref_id]
        self.ref_ori_mat[:, :] = data.site_xmat[ref_id].reshape([3, 3])
        self.ref_pos_vel[:], self.ref_ori_vel[:] = _site_velocity(buf, data, qvel, 0)
        jacp, jacr = buf.jacs[0]
        self.J_pos[:, :] = jacp[:, buf.qvel_index]
        self.J_ori[:, :] = jacr[:, buf.qvel_index]
        self.J_full[:3] = self.J_pos
        self.J_full[3:] = self.J_ori

    def run_controller(self):
        """OperationalSpaceController.run_controller (fixed frame, uncoupled, no interpolators)."""
        if not self._fast_ok():
            return super().run_controller()
        data = self.sim.data._data
        buf = _buffers(self, (self.ref_name, f"{self.naming_prefix}{self.part_name}_center"))
        qvel = data.qvel
        if self.new_update:  # Controller.update: not since the last run (reset, set_goal) read it
            self._read_reference(buf, data, qvel)
            _joint_state(self, buf, data)
            self.new_update = False

        desired_world_pos = self.origin_pos + np.dot(self.origin_ori, self.goal_pos)
        desired_world_ori = np.dot(self.origin_ori, self.goal_ori)
        ori_error = orientation_error(desired_world_ori, self.ref_ori_mat)
        position_error = desired_world_pos - self.ref_pos
        base_pos_vel, base_ori_vel = _site_velocity(buf, data, qvel, 1)
        vel_pos_error = -(self.ref_pos_vel - base_pos_vel)
        desired_force = np.multiply(position_error, self.kp[0:3]) + np.multiply(vel_pos_error, self.kd[0:3])
        vel_ori_error = -(self.ref_ori_vel - base_ori_vel)
        desired_torque = np.multiply(ori_error, self.kp[3:6]) + np.multiply(vel_ori_error, self.kd[3:6])

        _, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(
            self.mass_matrix, self.J_full, self.J_pos, self.J_ori
        )
        decoupled_wrench = np.concatenate([np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)])
        self.torques = np.dot(self.J_full.T, decoupled_wrench) + data.qfrc_bias[buf.qvel_index]
        self.torques += nullspace_torques(
            self.mass_matrix, nullspace_matrix, self.initial_joint, self.joint_pos, self.joint_vel
        )
        self.new_update = True
        return self.torques


class FastJointPosition(JointPositionController):
    _clo_fast = True

    def _fast_ok(self) -> bool:
        return self.goal_qpos is not None and self.interpolator is None and self.ref_name is None and self.lite_physics

    def run_controller(self):
        """JointPositionController.run_controller (no interpolator, no reference site)."""
        if not self._fast_ok():
            return super().run_controller()
        data = self.sim.data._data
        buf = _buffers(self)
        if self.new_update:  # as in run_controller's self.update()
            _joint_state(self, buf, data)
            self.new_update = False
        position_error = np.array(self.goal_qpos) - self.joint_pos
        desired_torque = np.multiply(position_error, self.kp) + np.multiply(-self.joint_vel, self.kd)
        if self.use_torque_compensation:
            self.torques = np.dot(self.mass_matrix, desired_torque) + data.qfrc_bias[buf.qvel_index]
        else:
            self.torques = desired_torque
        self.new_update = True
        return self.torques
