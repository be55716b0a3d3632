"""The arm's OSC at a physics substep as one compiled call (:class:`clo.sim.fast_control.FastOSC`).

At the 24 substeps between policy steps, robosuite's ``OperationalSpaceController.run_controller``
is about thirty small numpy calls around three numba kernels of robosuite's own
(``opspace_matrices``, ``orientation_error``, ``nullspace_torques``). :func:`osc_substep` makes the
same calls, in the same order, on the same values, inside one numba function: robosuite's kernels
are called from it, so the control law is still robosuite's; what goes is the Python between them.
Its inputs are MuJoCo's raw state (``site_xpos``/``site_xmat``, the two sites' jacobians from
``mj_jacSite``, the dense mass matrix from ``mj_fullM``), and it writes the clipped control
inputs straight into ``data.ctrl``. ``tests/test_sim_speed.py`` checks it against stock robosuite.
"""

from __future__ import annotations

import numba
import numpy as np
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error

#: robosuite's kernels are numba dispatchers unless its ENABLE_NUMBA macro is off; only then
#: can a compiled function call them
AVAILABLE = all(isinstance(f, numba.core.registry.CPUDispatcher)
                for f in (nullspace_torques, opspace_matrices, orientation_error))


@numba.njit(cache=True)
def osc_substep(
    full_mass, qpos, qvel, qfrc_bias, site_xpos, site_xmat, jac_ref, jac_base, ref_id, center_id,
    qpos_index, qvel_index, goal_pos, goal_ori, kp, kd, initial_joint, ctrl, act_index, low, high,
):  # pragma: no cover - compiled; exercised by tests/test_sim_speed.py
    """One substep of robosuite 1.5.2's OSC (base input frame, uncoupled, no interpolators, one
    reference site), its ``update_origin`` and ``Controller.update`` reads included, and
    ``WheeledRobot.control``'s clipped ``ctrl`` write."""
    n = qvel_index.shape[0]
    # Controller.update: joint state, mass matrix (robosuite's fancy-indexed, Fortran layout)
    joint_pos = np.empty(n)
    joint_vel = np.empty(n)
    mass = np.empty((n, n)).T
    J_full = np.empty((6, n))
    for i in range(n):
        joint_pos[i] = qpos[qpos_index[i]]
        joint_vel[i] = qvel[qvel_index[i]]
        for j in range(n):
            mass[i, j] = full_mass[qvel_index[i], qvel_index[j]]
        for r in range(6):
            J_full[r, i] = jac_ref[r, qvel_index[i]]
    J_pos, J_ori = J_full[:3], J_full[3:]
    ref_pos = site_xpos[ref_id].copy()
    ref_ori_mat = site_xmat[ref_id].reshape((3, 3)).copy()
    ref_pos_vel = np.dot(jac_ref[:3], qvel)
    ref_ori_vel = np.dot(jac_ref[3:], qvel)
    # update_origin (the base centre site)
    origin_pos = site_xpos[center_id].copy()
    origin_ori = site_xmat[center_id].reshape((3, 3)).copy()

    desired_world_pos = origin_pos + np.dot(origin_ori, goal_pos)
    ori_error = orientation_error(np.dot(origin_ori, goal_ori), ref_ori_mat)
    position_error = desired_world_pos - ref_pos
    base_pos_vel = np.dot(jac_base[:3], qvel)
    vel_pos_error = -(ref_pos_vel - base_pos_vel)
    desired_force = np.multiply(position_error, kp[0:3]) + np.multiply(vel_pos_error, kd[0:3])
    base_ori_vel = np.dot(jac_base[3:], qvel)
    vel_ori_error = -(ref_ori_vel - base_ori_vel)
    desired_torque = np.multiply(ori_error, kp[3:6]) + np.multiply(vel_ori_error, kd[3:6])

    _, lambda_pos, lambda_ori, nullspace_matrix = opspace_matrices(mass, J_full, J_pos, J_ori)
    wrench = np.concatenate((np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)))
    torques = np.dot(J_full.T, wrench) + qfrc_bias[qvel_index]
    torques += nullspace_torques(mass, nullspace_matrix, initial_joint, joint_pos, joint_vel)
    _write_clipped(torques, ctrl, act_index, low, high)


@numba.njit(cache=True)
def joint_position_substep(
    qM, madr, qpos, qvel, qfrc_bias, qpos_index, qvel_index, goal_qpos, kp, kd, torque_compensation,
    ctrl, act_index, low, high,
):  # pragma: no cover - compiled; exercised by tests/test_sim_speed.py
    """One substep of robosuite 1.5.2's ``JointPositionController.run_controller`` for one joint (no
    interpolator, no reference site) and the clipped ``ctrl`` write. The joint's mass-matrix entry
    is ``qM[madr]``, which ``mj_fullM`` copies into the dense matrix."""
    mass = np.empty((1, 1))
    mass[0, 0] = qM[madr]
    joint_pos = qpos[qpos_index]
    joint_vel = qvel[qvel_index]
    position_error = goal_qpos - joint_pos
    desired_torque = np.multiply(position_error, kp) + np.multiply(-joint_vel, kd)
    if torque_compensation:
        torques = np.dot(mass, desired_torque) + qfrc_bias[qvel_index]
    else:
        torques = desired_torque
    _write_clipped(torques, ctrl, act_index, low, high)


@numba.njit(cache=True)
def _write_clipped(torques, ctrl, act_index, low, high):  # pragma: no cover - compiled
    """``ctrl[act_index] = np.minimum(np.maximum(torques, low), high)`` (a NaN passes through)."""
    for i in range(act_index.shape[0]):
        value = torques[i]
        if value < low[i]:
            value = low[i]
        if value > high[i]:
            value = high[i]
        ctrl[act_index[i]] = value
