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

At the substeps between policy steps, where only the state changes, :meth:`FastOSC.substep_writer`
and :meth:`FastJointPosition.substep_writer` go further: the whole ``run_controller`` and the ctrl
write are one compiled call (:mod:`clo.sim.osc_kernel`) that still calls robosuite's kernels.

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

from clo.sim import osc_kernel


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
        self.qvel_cols = self.qvel_index if self.qvel_block is None else self.qvel_block
        self.full_mass = np.ndarray(shape=(model.nv, model.nv), dtype=np.float64, order="C")
        self.site_ids = [controller.sim.model.site_name2id(name) for name in sites]
        #: a single dof's mass-matrix entry: mj_fullM copies it from qM[dof_Madr], read directly
        self.single_madr = np.array([[model.dof_Madr[self.qvel_index[0]]]]) if len(self.qvel_index) == 1 else None
        #: per site, one (6, nv) jacobian: rows 0-2 jacp, 3-5 jacr (each a C-contiguous (3, nv) view)
        self.jacs = [np.zeros((6, model.nv)) for _ in sites]
        #: the OSC's 6-vectors: pose error, velocity error, wrench (elementwise robosuite's 3 + 3)
        self.err, self.vel_err, self.wrench = np.zeros(6), np.zeros(6), np.zeros(6)
        self.base_vel = np.zeros(6)

    def mass_matrix(self, data) -> np.ndarray:
        """robosuite's ``mass_matrix[qvel_index, :][:, qvel_index]`` after ``mj_fullM``: the same
        entries, and the same (Fortran) layout, so that the numba kernels run the same compiled
        specialisation."""
        if self.single_madr is not None:
            return data.qM[self.single_madr]
        mujoco.mj_fullM(self.model, self.full_mass, data.qM)
        if self.qvel_block is not None:
            return np.asfortranarray(self.full_mass[self.qvel_block, self.qvel_block])
        return self.full_mass[self.qvel_index, :][:, self.qvel_index]


def _buffers(controller, ref_site: str | None = None) -> _Buffers:
    """The controller's buffers for the current model (and reference site, with the base centre)."""
    model = controller.sim.model._model
    cached = controller.__dict__.get("_clo_buffers")
    if cached is None or cached.model is not model or (ref_site is not None and cached.sites[0] != ref_site):
        sites = () if ref_site is None else (ref_site, f"{controller.naming_prefix}{controller.part_name}_center")
        cached = _Buffers(controller, model, sites)
        controller.__dict__["_clo_buffers"] = cached
    return cached


def _joint_state(controller, buf: _Buffers, data) -> None:
    """Controller.update's joint and mass-matrix reads (lite physics: no ``sim.forward``)."""
    controller.joint_pos = data.qpos[buf.qpos_index]
    controller.joint_vel = data.qvel[buf.qvel_index]
    controller.mass_matrix = buf.mass_matrix(data)


def _site_velocity(buf: _Buffers, data, qvel, k: int, pos_vel: np.ndarray, ori_vel: np.ndarray) -> None:
    """Site ``k``'s jacobians (one ``mj_jacSite``) and robosuite's ``np.dot(jac, qvel)`` velocities,
    written into ``pos_vel`` and ``ori_vel``."""
    jac = buf.jacs[k]
    jacp, jacr = jac[:3], jac[3:]
    mujoco.mj_jacSite(buf.model, data, jacp, jacr, buf.site_ids[k])
    np.dot(jacp, qvel, out=pos_vel)
    np.dot(jacr, qvel, out=ori_vel)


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
            and np.shape(self.kp) == (6,)
        )

    def _update_single_reference(self, name: str, index: int):
        if self.num_ref_sites != 1:
            return super()._update_single_reference(name, index)
        buf = _buffers(self, name)
        data = self.sim.data._data
        self._read_reference(buf, data, data.qvel)

    def _read_reference(self, buf: _Buffers, data, qvel) -> None:
        ref_id = buf.site_ids[0]
        self.ref_pos[:] = data.site_xpos[ref_id]
        self.ref_ori_mat[:, :] = data.site_xmat[ref_id].reshape([3, 3])
        _site_velocity(buf, data, qvel, 0, self.ref_pos_vel, self.ref_ori_vel)
        if self.J_pos.base is not self.J_full or self.J_ori.base is not self.J_full:
            # J_pos and J_ori become the row blocks of J_full (C-contiguous views: numba sees the
            # same array types), so that filling J_full fills them; robosuite's own update still
            # writes all three consistently
            self.J_pos, self.J_ori = self.J_full[:3], self.J_full[3:]
        self.J_full[:, :] = buf.jacs[0][:, buf.qvel_cols]

    def run_controller(self):
        """OperationalSpaceController.run_controller; :meth:`_clo_run` where ``_fast_ok``."""
        return self._clo_run() if self._fast_ok() else super().run_controller()

    def substep_writer(self, act_index, low, high):
        """A zero-argument function for the substeps until the next goal: ``run_controller``
        (with the origin that ``update_state`` just set) and the clipped ``ctrl`` write in one
        :func:`osc_kernel.osc_substep` call (None where the kernel does not apply). Binds the goal and gains set at this policy
        step, and MuJoCo's arrays (fixed for the life of one ``MjData``)."""
        if not (osc_kernel.AVAILABLE and self._fast_ok()):
            return None
        buf = _buffers(self, self.ref_name)
        model, data = buf.model, self.sim.data._data
        center_id = buf.site_ids[1]
        (jacp, jacr), (base_jacp, base_jacr) = ((j[:3], j[3:]) for j in buf.jacs)
        jac_site, full_m, kernel = mujoco.mj_jacSite, mujoco.mj_fullM, osc_kernel.osc_substep
        floats = [np.ascontiguousarray(v, dtype=np.float64)
                  for v in (self.goal_pos, self.goal_ori, self.kp, self.kd, self.initial_joint, low, high)]
        goal_pos, goal_ori, kp, kd, initial_joint, low, high = floats
        args = (buf.full_mass, data.qpos, data.qvel, data.qfrc_bias, data.site_xpos, data.site_xmat,
                buf.jacs[0], buf.jacs[1], buf.site_ids[0], center_id, buf.qpos_index, buf.qvel_index,
                goal_pos, goal_ori, kp, kd, initial_joint, data.ctrl, np.asarray(act_index, dtype=np.int64),
                low, high)
        qM, ref_id = data.qM, buf.site_ids[0]

        def write() -> None:
            jac_site(model, data, jacp, jacr, ref_id)
            jac_site(model, data, base_jacp, base_jacr, center_id)
            full_m(model, buf.full_mass, qM)
            kernel(*args)

        return write

    def _clo_run(self):
        """OperationalSpaceController.run_controller (fixed frame, uncoupled, no interpolators)."""
        data = self.sim.data._data
        buf = _buffers(self, self.ref_name)
        qvel = data.qvel
        if self.new_update:  # Controller.update: not since the last run (reset, set_goal) read it
            self._read_reference(buf, data, qvel)
            _joint_state(self, buf, data)
            self.new_update = False

        # robosuite's force (rows 0-2) and torque (3-5) terms, elementwise on 6-vectors; its
        # -(ref_vel - base_vel) as base_vel - ref_vel: the same rounding (a zero may change sign)
        err, vel_err, wrench = buf.err, buf.vel_err, buf.wrench
        np.subtract(self.origin_pos + np.dot(self.origin_ori, self.goal_pos), self.ref_pos, out=err[:3])
        err[3:] = orientation_error(np.dot(self.origin_ori, self.goal_ori), self.ref_ori_mat)
        base_vel = buf.base_vel
        _site_velocity(buf, data, qvel, 1, base_vel[:3], base_vel[3:])
        np.subtract(base_vel[:3], self.ref_pos_vel, out=vel_err[:3])
        np.subtract(base_vel[3:], self.ref_ori_vel, out=vel_err[3:])
        desired = np.multiply(err, self.kp) + np.multiply(vel_err, self.kd)

        _, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(
            self.mass_matrix, self.J_full, self.J_pos, self.J_ori
        )
        np.dot(lambda_pos, desired[:3], out=wrench[:3])
        np.dot(lambda_ori, desired[3:], out=wrench[3:])
        self.torques = np.dot(self.J_full.T, wrench) + data.qfrc_bias[buf.qvel_index]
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
        """JointPositionController.run_controller; :meth:`_clo_run` where ``_fast_ok``."""
        return self._clo_run() if self._fast_ok() else super().run_controller()

    def _clo_run(self):
        """JointPositionController.run_controller (no interpolator, no reference site)."""
        data = self.sim.data._data
        buf = _buffers(self)
        if self.new_update:  # as in run_controller's self.update()
            _joint_state(self, buf, data)
            self.new_update = False
        position_error = np.subtract(self.goal_qpos, self.joint_pos)
        desired_torque = np.multiply(position_error, self.kp) + np.multiply(-self.joint_vel, self.kd)
        if self.use_torque_compensation:
            self.torques = np.dot(self.mass_matrix, desired_torque) + data.qfrc_bias[buf.qvel_index]
        else:
            self.torques = desired_torque
        self.new_update = True
        return self.torques

    def substep_writer(self, act_index, low, high):
        """As :meth:`FastOSC.substep_writer`, with :func:`osc_kernel.joint_position_substep` (for a
        single joint, as the PandaOmron's torso; None otherwise)."""
        if not (osc_kernel.AVAILABLE and self._fast_ok()):
            return None
        buf = _buffers(self)
        if buf.single_madr is None:  # the kernel reads a single dof's mass-matrix entry from qM
            return None
        data = self.sim.data._data
        goal, kp, kd, low, high = (np.ascontiguousarray(v, dtype=np.float64)
                                   for v in (self.goal_qpos, self.kp, self.kd, low, high))
        act_index = np.asarray(act_index, dtype=np.int64)
        qpos, qvel, qfrc_bias, ctrl = data.qpos, data.qvel, data.qfrc_bias, data.ctrl
        compensate = bool(self.use_torque_compensation)
        kernel, qM, madr = osc_kernel.joint_position_substep, data.qM, int(buf.single_madr[0, 0])

        def write() -> None:
            kernel(qM, madr, qpos, qvel, qfrc_bias, buf.qpos_index, buf.qvel_index, goal, kp, kd,
                   compensate, ctrl, act_index, low, high)

        return write
