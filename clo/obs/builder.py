"""Build observations from a live KitchenEnv: cheap fields every step, camera fields on demand.

The runtime sends ``eager()`` each step and calls ``fetch(name)`` only when the policy reads a
camera field; ``fetch`` renders each (camera, pass) at most once per step (``begin_step()``
starts a step). Images are upright (row 0 is the top; ``mujoco.Renderer`` flips OpenGL's
bottom-up rows). Nothing else is computed for the policy: robosuite's own observables are
switched off while a builder is open (``robosuite_observables=False``; ``close()`` switches
them back on), since policies never see them. ``render_passes`` counts renderer passes by kind (rgb, depth, segmentation).
"""
from __future__ import annotations

import os
from collections import Counter, deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from clo.obs.geometry import mat_to_quat_xyzw
from clo.obs.renderer import SharedContextRenderer
from clo.obs.schema import absent_messages, present_fields
from clo.sim.spec import POLICY_CAMERAS

if TYPE_CHECKING:
    from clo.sim.kitchen_env import KitchenEnv

ROBOT_PREFIXES = ("robot0_", "mobilebase0_", "gripper0_")
HISTORY = 10
CONTROLLER_SITE = "robot0_right_center"  # where robosuite's arm controller takes its frame from


def _owner_body(m, body_id: int, classes: dict) -> str:
    """The nearest body on the way from ``body_id`` up to the world that names a fixture or
    object instance (fixtures sit inside the kitchen's static wrapper body, so the root body is
    the wrapper, not the fixture); the root body's name when none does."""
    b = body_id
    while b > 0:
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or ""
        if name in classes or (name.endswith(("_main", "_root")) and name[:-5] in classes):
            return name
        b = int(m.body_parentid[b])
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.body_rootid[body_id])) or "world"


def geom_table(env: KitchenEnv) -> list[dict]:
    """Geom id -> geom name, instance (fixture/object/robot part), class and part."""
    m = env.sim.model._model
    classes = dict(env.layout.fixture_classes)
    for o in env.layout.objects:
        classes[o.name] = o.category
    rows = []
    for gid in range(m.ngeom):
        gname = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, gid) or ""
        root = _owner_body(m, int(m.geom_bodyid[gid]), classes)
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[gid])) or "world"
        if body.startswith(ROBOT_PREFIXES) or root.startswith(ROBOT_PREFIXES):
            instance, cls = body.split("_")[0], "robot"
        elif root.endswith(("_main", "_root")) and root[:-5] in classes:  # primitive / composite (mug)
            instance, cls = root[:-5], classes[root[:-5]]
        elif root in classes:
            instance, cls = root, classes[root]
        elif root == "world":
            instance, cls = ("floor" if "floor" in gname else "world"), "floor" if "floor" in gname else "world"
        else:
            instance, cls = root, root
        part = gname[len(instance) + 1:] if gname.startswith(instance + "_") else gname
        rows.append({"id": gid, "geom": gname, "instance": instance, "class": cls, "part": part})
    return rows


class ObservationBuilder:
    def __init__(self, env: KitchenEnv, option: str, height: int = 128, width: int = 128,
                 shadows: bool = False, reflections: bool = False, history: int = HISTORY,
                 robosuite_observables: bool = False):
        self.env, self.option = env, option
        self.height, self.width = height, width
        self.shadows, self.reflections = shadows, reflections
        self.present = {f.name for f in present_fields(option)}
        self.lazy = [f.name for f in present_fields(option) if f.lazy]
        self.absent = absent_messages(option)
        self.history: deque = deque(maxlen=history)
        self.render_passes: Counter = Counter()
        self._renderer: SharedContextRenderer | None = None
        self._cache: dict = {}
        self._setup_ids()
        # robosuite updates ~15 proprio observables at every physics substep (~10% of a control
        # step); policies never see them: off while this builder is open, back on at close()
        self._paused_observables = []
        if not robosuite_observables:
            for obs in getattr(env, "_observables", {}).values():
                if obs.is_enabled():
                    obs.set_enabled(False)
                    self._paused_observables.append(obs)

    # ---------------------------------------------------------------- setup
    def _setup_ids(self) -> None:
        m = self.env.sim.model._model
        self.cam_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c) for c in POLICY_CAMERAS]
        if min(self.cam_ids) < 0:
            raise RuntimeError(f"policy cameras missing from the model: {POLICY_CAMERAS}")
        body_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "" for b in range(m.nbody)]
        gb = m.geom_bodyid
        self.robot_geoms = np.array([body_names[gb[g]].startswith(ROBOT_PREFIXES) for g in range(m.ngeom)])
        self.gripper_geoms = np.array([body_names[gb[g]].startswith("gripper0_") for g in range(m.ngeom)])
        self.left_finger = np.array(["leftfinger" in body_names[gb[g]] or "finger_joint1_tip" in body_names[gb[g]]
                                     for g in range(m.ngeom)])
        self.right_finger = np.array(["rightfinger" in body_names[gb[g]] or "finger_joint2_tip" in body_names[gb[g]]
                                      for g in range(m.ngeom)])
        floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
        self.floor_geom = floor
        self._setup_state_ids(m)
        self.table = geom_table(self.env) if "geom_table" in self.present else None
        self.intrinsics = np.stack([self._intrinsic(c) for c in self.cam_ids])

    def _intrinsic(self, cam_id: int) -> np.ndarray:
        fovy = np.deg2rad(self.env.sim.model._model.cam_fovy[cam_id])
        f = 0.5 * self.height / np.tan(fovy / 2)
        return np.array([[f, 0, self.width / 2], [0, f, self.height / 2], [0, 0, 1.0]])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        for obs in self._paused_observables:
            obs.set_enabled(True)
        self._paused_observables = []

    # ---------------------------------------------------------------- per step
    def begin_step(self) -> None:
        """A new step: camera fields are rendered anew when next read."""
        self._cache.clear()

    def observation(self) -> "BuiltObservation":
        """This step's observation for a controller: the eager fields now, cameras on demand."""
        return BuiltObservation(self, self.eager())

    def record_action(self, action: np.ndarray) -> None:
        self.history.append(np.asarray(action, dtype=float))

    def extrinsics(self) -> np.ndarray:
        d = self.env.sim.data._data
        out = np.zeros((len(self.cam_ids), 4, 4))
        flip = np.diag([1.0, -1.0, -1.0])
        for i, c in enumerate(self.cam_ids):
            out[i, :3, :3] = d.cam_xmat[c].reshape(3, 3) @ flip
            out[i, :3, 3] = d.cam_xpos[c]
            out[i, 3, 3] = 1.0
        return out

    def contacts(self) -> dict[str, bool]:
        d = self.env.sim.data._data
        if d.ncon == 0:
            return dict(contact_robot=False, contact_gripper=False, contact_left_finger=False,
                        contact_right_finger=False)
        g1, g2 = d.contact.geom1, d.contact.geom2
        a, b = np.concatenate([g1, g2]), np.concatenate([g2, g1])
        hit = self.robot_geoms[a] & ~self.robot_geoms[b] & (b != self.floor_geom)
        return dict(contact_robot=bool(hit.any()),
                    contact_gripper=bool((hit & self.gripper_geoms[a]).any()),
                    contact_left_finger=bool((hit & self.left_finger[a]).any()),
                    contact_right_finger=bool((hit & self.right_finger[a]).any()))

    def contacts_reference(self) -> dict[str, bool]:
        """contacts() as a plain loop over the contacts (for tests)."""
        d = self.env.sim.data._data
        flags = dict(contact_robot=False, contact_gripper=False, contact_left_finger=False, contact_right_finger=False)
        for i in range(d.ncon):
            g1, g2 = d.contact[i].geom1, d.contact[i].geom2
            for a, b in ((g1, g2), (g2, g1)):
                if self.robot_geoms[a] and not self.robot_geoms[b] and b != self.floor_geom:
                    flags["contact_robot"] = True
                    flags["contact_gripper"] |= bool(self.gripper_geoms[a])
                    flags["contact_left_finger"] |= bool(self.left_finger[a])
                    flags["contact_right_finger"] |= bool(self.right_finger[a])
        return flags

    def _setup_state_ids(self, m) -> None:
        """Indices into qpos/qvel/site arrays, so robot_state() is a few numpy reads."""
        robot = self.env.robots[0]
        J, S = mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_SITE
        self._arm_q = np.asarray(robot._ref_joint_pos_indexes)
        self._arm_v = np.asarray(robot._ref_joint_vel_indexes)
        self._eef_site = mujoco.mj_name2id(m, S, "gripper0_right_grip_site")
        # the controller frame: robosuite's OSC takes arm deltas in the frame of this site, which
        # moves with the mobile base and the torso (the robot's root body "robot0_base" does not)
        self._base_site = mujoco.mj_name2id(m, S, CONTROLLER_SITE)
        grip = [mujoco.mj_name2id(m, J, n) for n in robot.gripper["right"].joints]
        self._grip_q = np.array([m.jnt_qposadr[j] for j in grip])
        self._grip_v = np.array([m.jnt_dofadr[j] for j in grip])
        torso = mujoco.mj_name2id(m, J, "mobilebase0_joint_torso_height")
        self._torso_q = np.array([m.jnt_qposadr[torso]])
        base = ["mobilebase0_joint_mobile_forward", "mobilebase0_joint_mobile_side",
                "mobilebase0_joint_mobile_yaw"]
        self._mbase_q = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, J, n)] for n in base])
        if min(self._eef_site, self._base_site, torso, *grip) < 0:
            raise RuntimeError("robot sites/bodies/joints missing from the model")

    def robot_state(self) -> dict[str, np.ndarray]:
        d = self.env.sim.data._data
        qpos, qvel = d.qpos, d.qvel
        eef_pos = d.site_xpos[self._eef_site].copy()
        eef_mat = d.site_xmat[self._eef_site].reshape(3, 3)
        base_pos = d.site_xpos[self._base_site].copy()
        base_mat = d.site_xmat[self._base_site].reshape(3, 3)
        return {
            "robot0_joint_pos": qpos[self._arm_q], "robot0_joint_vel": qvel[self._arm_v],
            "robot0_eef_pos": eef_pos, "robot0_eef_quat": mat_to_quat_xyzw(eef_mat),
            "robot0_gripper_qpos": qpos[self._grip_q], "robot0_gripper_qvel": qvel[self._grip_v],
            "robot0_base_pos": base_pos, "robot0_base_quat": mat_to_quat_xyzw(base_mat),
            "robot0_base_to_eef_pos": base_mat.T @ (eef_pos - base_pos),
            "robot0_base_to_eef_quat": mat_to_quat_xyzw(base_mat.T @ eef_mat),
            "robot0_torso_qpos": qpos[self._torso_q],
            "robot0_mobile_base_qpos": qpos[self._mbase_q],
        }

    def robot_state_reference(self) -> dict[str, np.ndarray]:
        """robot_state() through robosuite's named accessors (slow; for tests)."""
        env = self.env
        robot = env.robots[0]
        d = env.sim.data
        arm_idx = robot._ref_joint_pos_indexes
        arm_vel = robot._ref_joint_vel_indexes
        eef_pos = np.array(d.get_site_xpos("gripper0_right_grip_site"))
        eef_mat = np.array(d.get_site_xmat("gripper0_right_grip_site"))
        base_pos, base_mat = robot.composite_controller.get_controller_base_pose("right")
        grip = [env.sim.model.joint_name2id(n) for n in robot.gripper["right"].joints]
        gq = np.array([d.qpos[env.sim.model.jnt_qposadr[j]] for j in grip])
        gv = np.array([d.qvel[env.sim.model.jnt_dofadr[j]] for j in grip])
        base_joints = ["mobilebase0_joint_mobile_forward", "mobilebase0_joint_mobile_side", "mobilebase0_joint_mobile_yaw"]
        return {
            "robot0_joint_pos": np.array(d.qpos[arm_idx]), "robot0_joint_vel": np.array(d.qvel[arm_vel]),
            "robot0_eef_pos": eef_pos, "robot0_eef_quat": mat_to_quat_xyzw(eef_mat),
            "robot0_gripper_qpos": gq, "robot0_gripper_qvel": gv,
            "robot0_base_pos": base_pos, "robot0_base_quat": mat_to_quat_xyzw(base_mat),
            "robot0_base_to_eef_pos": base_mat.T @ (eef_pos - base_pos),
            "robot0_base_to_eef_quat": mat_to_quat_xyzw(base_mat.T @ eef_mat),
            "robot0_torso_qpos": np.array([d.get_joint_qpos("mobilebase0_joint_torso_height")]).reshape(1),
            "robot0_mobile_base_qpos": np.array([float(d.get_joint_qpos(j)) for j in base_joints]),
        }

    def eager(self) -> dict:
        """Every present non-camera field for the current step."""
        out: dict = {
            "instruction": self.env.instruction(), "step": int(self.env.step_count),
            "action_history": np.array(self.history).reshape(-1, 12),
            "camera_names": list(POLICY_CAMERAS), "camera_intrinsics": self.intrinsics,
            "camera_extrinsics": self.extrinsics(),
        }
        if "robot0_eef_pos" in self.present:
            out.update(self.robot_state())
        if "contact_robot" in self.present:
            out.update(self.contacts())
        if self.table is not None:
            out["geom_table"] = self.table
        return out

    # ---------------------------------------------------------------- cameras (lazy)
    def _render(self, cam_index: int, mode: str) -> np.ndarray:
        key = (cam_index, mode)
        if key in self._cache:
            return self._cache[key]
        r = self._get_renderer()
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        if mode == "depth":
            r.enable_depth_rendering()
        elif mode == "segmentation":
            r.enable_segmentation_rendering()
        r.update_scene(self.env.sim.data._data, camera=self.cam_ids[cam_index], scene_option=self._scene_option)
        img = r.render()
        self.render_passes[mode] += 1
        if mode == "depth":
            img = img.astype(np.float32)
        elif mode == "segmentation":
            ids, types = img[..., 0], img[..., 1]
            img = np.where(types == int(mujoco.mjtObj.mjOBJ_GEOM), ids, -1).astype(np.int32)
        self._cache[key] = img
        return img

    def _get_renderer(self) -> SharedContextRenderer:
        if self._renderer is None:
            self._renderer = SharedContextRenderer(self.env.sim.model._model, self.height, self.width)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.shadows)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(self.reflections)
            self._scene_option = mujoco.MjvOption()
            self._scene_option.geomgroup[0] = 0  # collision geoms are not drawn; visual geoms are group 1
        return self._renderer

    def render_rgb(self, camera: str, data: mujoco.MjData) -> np.ndarray:
        """The RGB image of ``camera`` in ``data``, a copy of this env's MjData taken earlier in
        the episode (Train key frames), with this builder's settings; not cached."""
        r = self._get_renderer()
        r.disable_depth_rendering()
        r.disable_segmentation_rendering()
        r.update_scene(data, camera=self.cam_ids[POLICY_CAMERAS.index(camera)], scene_option=self._scene_option)
        self.render_passes["rgb"] += 1
        return r.render()

    def points(self, cam_index: int) -> np.ndarray:
        key = (cam_index, "points")
        if key not in self._cache:
            depth = self._render(cam_index, "depth")
            K = self.intrinsics[cam_index]
            T = self.extrinsics()[cam_index]
            v, u = np.mgrid[0:self.height, 0:self.width]
            x = (u + 0.5 - K[0, 2]) / K[0, 0] * depth
            y = (v + 0.5 - K[1, 2]) / K[1, 1] * depth
            pts = np.stack([x, y, depth], axis=-1).reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
            self._cache[key] = pts.reshape(self.height, self.width, 3).astype(np.float32)
        return self._cache[key]

    def frame(self, camera: str = POLICY_CAMERAS[0]) -> np.ndarray:
        """The RGB image of ``camera`` this step (shared with a policy read of it; for videos)."""
        return self._render(POLICY_CAMERAS.index(camera), "rgb")

    def fetch(self, name: str) -> np.ndarray:
        if name not in self.present or name not in self.lazy:
            raise KeyError(name)
        cam, kind = name.rsplit("_", 1)
        i = POLICY_CAMERAS.index(cam)
        if kind == "image":
            return self._render(i, "rgb")
        if kind == "depth":
            return self._render(i, "depth")
        if kind == "points":
            return self.points(i)
        return self._render(i, "segmentation")


@dataclass
class BuiltObservation:
    """One step's observation from a builder (the ``StepObservation`` of ``clo.protocols``)."""

    builder: ObservationBuilder
    eager: dict

    @property
    def lazy(self) -> list[str]:
        return self.builder.lazy

    @property
    def absent(self) -> dict[str, str]:
        return self.builder.absent

    def fetch(self, name: str) -> np.ndarray:
        return self.builder.fetch(name)

    def renewed(self) -> "BuiltObservation":
        """The same simulator state observed afresh as a new step (cameras rendered again)."""
        self.builder.begin_step()
        return self.builder.observation()
