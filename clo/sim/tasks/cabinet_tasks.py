"""Drawer closing and upper-cabinet tasks (RoboCasa CloseDrawer, OpenCabinet,
PickPlaceCounterToCabinet), rebuilt from MJCF primitives.

Common deviations from RoboCasa, by necessity: the fixtures are procedural boxes (no meshes);
the kitchen is one straight counter run with a plain wall behind it; the wall cabinet is the
parametric fixture of :mod:`clo.sim.cabinet` (one interior compartment, no shelf board, vertical
bar handles low on the doors); objects come from the primitive library :mod:`clo.sim.objects`
(RoboCasa category names; a mug has a box handle) and the scene from :class:`clo.sim.scene.KitchenScene`.
Wall cabinets vary per case: single door (hinged left or right) or double doors, width, depth
0.32-0.40 m (RoboCasa's are 0.40 m deep), height, handle (bar, recessed pull or knob, see
:mod:`clo.sim.handles`) and mounting height: the underside at 1.10-1.40 m (RoboCasa's wall
cabinets hang at ~1.4 m; lower ones within the PandaOmron's reach with its torso raised), so the
cabinet floor, its shelf surface, lies in RoboCasa's band z 1.0-1.5 m. ``meta["variation"]``
records ``fixture_variant`` (``single_door``/``double_door``), ``hinge_side`` (``left``/``right``,
``both`` for double doors) and ``handle_type``.

The success predicates are small pure functions (:func:`drawer_close_success`,
:func:`doors_open`, :func:`bbox_corners`, :func:`obj_inside_region`,
:func:`counter_to_cabinet_success`; :func:`joint_norm` and :func:`gripper_obj_far` are shared, from
:mod:`clo.sim.tasks.predicates`) so tests can call them with numbers.
"""
from __future__ import annotations

import numpy as np

from clo.sim import cabinet as cb
from clo.sim.handles import HANDLE_TYPES
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.objects import category_phrase, footprint_radius, half_extents, sample_object
from clo.sim.scene import BASE_BACK_EXTENT, COUNTER_DEPTH, COUNTER_TOP, DRIVE_ROOM, KitchenScene, fixture_rgba
from clo.sim.spec import Layout
from clo.sim.tasks.open_drawer import OpenDrawer, drawer_open_fraction
from clo.sim.tasks.predicates import gripper_obj_far, joint_norm

CLOSE_SUCCESS = 0.05        # CloseDrawer: open fraction <= 0.05
OPEN_TH = 0.90              # is_open threshold (every door joint)
INSIDE_FULL_TH = 0.05       # obj_inside_of full check: region grown by 0.05
OBJ_SIDE_MARGIN = 0.16      # the object stays this far inside the cabinet's sides (doors open 90-100%)
DOOR_KEEP_OUT = 0.08        # distractors stay this far beside the cabinet (open doors, the arm)
# CloseDrawer's initial open fraction (of the travel 0.55 * depth): from RoboCasa's (Drawer.open_door
# with partial_open: U(0.90, 1.00) * 0.3 = 0.27-0.30) up to fully open
CLOSE_INIT_FRACTION = (0.27, 1.00)
CLOSE_ROBOT_BACK = 0.20    # CloseDrawer's base stands up to this much farther off than OpenDrawer's (m)
CABINET_BOTTOM = (1.10, 1.40)   # wall cabinet underside (m)
CABINET_DEPTH = (0.32, 0.40)
CABINET_HEIGHT = (0.45, 0.70)
SINGLE_WIDTH = (0.40, 0.55)
DOUBLE_WIDTH = (0.60, 0.90)
WALL_ABOVE = 0.05               # the wall reaches this far above the cabinet's top


# ------------------------------------------------------------------ pure success predicates
def drawer_close_success(open_fraction: float, th: float = CLOSE_SUCCESS) -> bool:
    """CloseDrawer: the drawer's open fraction <= 0.05."""
    return float(open_fraction) <= th


def doors_open(qs, ranges, th: float = OPEN_TH) -> bool:
    """RoboCasa's is_open(th): every door joint's normalised value >= th."""
    return all(joint_norm(q, lo, hi) >= th for q, (lo, hi) in zip(qs, ranges, strict=True))


def bbox_corners(pos, rotmat, half) -> np.ndarray:
    """The 8 world corners of an oriented bounding box (centre, 3x3 rotation, half sizes)."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    return np.asarray(pos, float) + (signs * np.asarray(half, float)) @ np.asarray(rotmat, float).reshape(3, 3).T


def obj_inside_region(corners, lo, hi, th: float = INSIDE_FULL_TH) -> bool:
    """RoboCasa's obj_inside_of full check: every corner inside the region box grown by th."""
    c, lo, hi = np.atleast_2d(np.asarray(corners, float)), np.asarray(lo, float), np.asarray(hi, float)
    return bool(np.all(c >= lo - th) and np.all(c <= hi + th))


def counter_to_cabinet_success(corners, lo, hi, eef, obj_pos) -> bool:
    """PickPlaceCounterToCabinet: obj_inside_of(obj, shelf, full) and gripper_obj_far."""
    return obj_inside_region(corners, lo, hi) and gripper_obj_far(eef, obj_pos)


def robot_back_room(lay: Layout) -> float:
    """How much farther off the counter the base may stand: CLOSE_ROBOT_BACK, less where an island
    or a facing run across the aisle would come nearer its footprint than DRIVE_ROOM."""
    behind = lay.meta["kitchen"]["behind"]
    if behind is None:
        return CLOSE_ROBOT_BACK
    footprint_back = lay.robot_task_pos()[1] - BASE_BACK_EXTENT
    return float(np.clip(footprint_back + behind["aisle"] - DRIVE_ROOM, 0.0, CLOSE_ROBOT_BACK))


# ------------------------------------------------------------------ CloseDrawer
class CloseDrawer(OpenDrawer):
    """RoboCasa CloseDrawer (target): OpenDrawer's scene with the drawer partially open.

    Initial state: an open fraction U(0.27, 1.00), q = -fraction * 0.55 * depth; the utensil inside
    moves out with the drawer. The robot stands beside the drawer as in OpenDrawer, then U(0, 0.20)
    m farther off the counter (less where an island or a facing run would come nearer its footprint
    than DRIVE_ROOM: :func:`robot_back_room`). Deviations: RoboCasa opens the drawer U(0.27, 0.30)
    (``Drawer.open_door``, partial_open) and jitters the base by +-0.05 m; we vary both more, so
    that neither where the drawer front stands (0.07-0.31 m out) nor how deep the push must go is
    the same from case to case: a push replayed open-loop from another case's demo comes down on
    the drawer or stops short (dev, transfer Test: 6/10 replay successes before, 2/10 after), while
    the closed-loop expert still closes it. Success: open fraction <= 0.05.
    """

    task_name = "CloseDrawer"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        lay = super().sample_layout(rng)
        depth = self.drawer.drawer_depth
        q0 = -float(rng.uniform(*CLOSE_INIT_FRACTION)) * 0.55 * depth
        for obj in lay.objects:
            if obj.name.startswith("obj_"):  # the utensil in the drawer comes out with it
                obj.pos = [obj.pos[0], obj.pos[1] + q0, obj.pos[2]]
        lay.meta["drawer_init_q"] = q0
        lay.meta["drawer_init_fraction"] = drawer_open_fraction(q0, depth)
        back = float(rng.uniform(0.0, robot_back_room(lay)))  # the base stands farther off the counter
        x, y = lay.robot_task_pos()
        lay.robot_pos = lay.task_frame.xy_to_world([x, y - back])
        lay.meta["robot_back"] = back
        return lay

    def init_articulation(self, rng: np.random.Generator) -> None:
        self.set_joint_qpos(self.drawer.joint_name, float(self.layout.meta["drawer_init_q"]))

    def check_success(self) -> bool:
        return drawer_close_success(self.open_fraction())

    def instruction(self) -> str:
        return f"Close the {self.layout.meta['drawer_side']} drawer."


# ------------------------------------------------------------------ upper-cabinet tasks
class CabinetTask(KitchenEnv):
    """Shared scene: a wall cabinet above a straight counter run, the robot in front of it."""

    task_name = "Cabinet"

    def _sample_cabinet(self, rng: np.random.Generator) -> cb.WallCabinetSpec:
        doors = str(rng.choice(["single", "double"]))
        width = float(rng.uniform(*(SINGLE_WIDTH if doors == "single" else DOUBLE_WIDTH)))
        depth = float(rng.uniform(*CABINET_DEPTH))
        height = float(rng.uniform(*CABINET_HEIGHT))
        z = float(rng.uniform(*CABINET_BOTTOM))
        hinge = str(rng.choice(["left", "right"]))
        handle = str(rng.choice(HANDLE_TYPES))
        sx = float(rng.uniform(-0.6, 0.6))  # where along the counter run the cabinet hangs
        rgba = fixture_rgba(rng)
        return cb.WallCabinetSpec("cabinet", x=sx, y=COUNTER_DEPTH - depth, z=z, width=width, depth=depth,
                                  height=height, doors=doors, hinge=hinge if doors == "single" else "left",
                                  handle=handle, rgba=rgba, door_rgba=rgba)

    def _scene(self, rng: np.random.Generator) -> KitchenScene:
        spec = self._sample_cabinet(rng)
        self.cabinet = spec
        scene = KitchenScene(rng, spec.x)
        scene.add_fixture(cb.wall_cabinet(spec), "cabinet")
        scene.counter_run()
        scene.add_wall(height=spec.z + spec.height + WALL_ABOVE - COUNTER_TOP)
        # Robot: 0.20 m out from the counter front, lined up sideways with the cabinet, facing it.
        scene.place_robot()
        scene.keep_out_fixture(spec.x, spec.width / 2, DOOR_KEEP_OUT)
        return scene

    def _layout(self, scene: KitchenScene, meta: dict) -> Layout:
        """The scene's layout with the cabinet's meta and variation record."""
        s = self.cabinet
        layout = scene.layout({**self._cabinet_meta(), **meta})
        layout.meta.setdefault("variation", {}).update({
            "fixture_variant": f"{s.doors}_door", "hinge_side": s.hinge if s.doors == "single" else "both",
            "handle_type": s.handle})
        return layout

    def _cabinet_meta(self) -> dict:
        s = self.cabinet
        lo, hi = s.shelf_region()
        return {"cabinet_x": s.x, "cabinet_front_y": s.y, "cabinet_bottom_z": s.z, "cabinet_width": s.width,
                "cabinet_depth": s.depth, "cabinet_height": s.height, "cabinet_doors": s.doors,
                "cabinet_hinge": s.hinge if s.doors == "single" else "both", "cabinet_handle": s.handle,
                "door_joints": s.joint_names,
                "door_ranges": {d.joint: [d.qmin, d.qmax] for d in s.door_infos},
                "shelf_region": {"lo": lo, "hi": hi}, "shelf_floor_z": s.floor_z,
                "counter_top_z": COUNTER_TOP,
                "fixture_refs": {"cabinet": "cabinet", "counter": "countertop"}}

    # ---------------------------------------------------------------- doors
    def door_q(self, key: str) -> float:
        return self.joint_qpos(self.cabinet.door(key).joint)

    def door_norm(self, key: str) -> float:
        d = self.cabinet.door(key)
        return joint_norm(self.door_q(key), d.qmin, d.qmax)

    def door_norms(self) -> dict[str, float]:
        return {d.key: self.door_norm(d.key) for d in self.cabinet.door_infos}

    def is_open(self, th: float = OPEN_TH) -> bool:
        s = self.cabinet
        qs = [self.joint_qpos(d.joint) for d in s.door_infos]
        return doors_open(qs, [(d.qmin, d.qmax) for d in s.door_infos], th)

    def set_door_norm(self, key: str, norm: float) -> None:
        """Set a door to a normalised opening (0 closed, 1 open 90 degrees)."""
        self.set_joint_qpos(self.cabinet.door(key).joint, float(norm) * self.cabinet.door(key).open_q)

    # ---------------------------------------------------------------- objects
    def obj_rot(self, name: str) -> np.ndarray:
        return self.body_xmat(self.obj_body(name))

    def obj_corners(self, name: str) -> np.ndarray:
        spec = self.layout.objects[self._obj_index(name)]
        return bbox_corners(self.obj_pos(name), self.obj_rot(name), half_extents(spec.shape, spec.size))

    def task_state(self) -> dict:
        s = self.cabinet
        st = {"door_norms": self.door_norms(), "door_q": {d.key: self.door_q(d.key) for d in s.door_infos},
              "handle_pos": {d.key: self.site_pos(s.handle_site(d.key)).tolist() for d in s.door_infos},
              "hinge_pos": {d.key: self.site_pos(s.hinge_site(d.key)).tolist() for d in s.door_infos},
              "is_open": self.is_open()}
        return st


class OpenCabinet(CabinetTask):
    """RoboCasa OpenCabinet (target; OpenDoor on a hinge cabinet): a single-door (hinge left or
    right) or double-door wall cabinet, sampled from the seed; doors closed, one object inside,
    1-3 distractors on the counter beside the cabinet.

    Success: is_open(0.90): every door joint's normalised value >= 0.90.
    """

    task_name = "OpenCabinet"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        scene = self._scene(rng)
        spec = self.cabinet
        obj = sample_object(rng, "shelf")
        obj.pos = [spec.x + float(rng.uniform(-0.08, 0.08)) * spec.width,
                   spec.y + spec.depth / 2 + float(rng.uniform(-0.03, 0.03)),
                   spec.floor_z + obj.half_height + 0.003]
        scene.add(obj, footprint=False)  # on the cabinet floor, above the worktop
        scene.add_distractors()
        return self._layout(scene, {"obj": obj.name})

    def init_articulation(self, rng: np.random.Generator) -> None:
        for d in self.cabinet.door_infos:
            self.sim.data.set_joint_qpos(d.joint, 0.0)
        self.sim.forward()

    def check_success(self) -> bool:
        return self.is_open(OPEN_TH)

    def instruction(self) -> str:
        return "Open the cabinet door." if self.cabinet.doors == "single" else "Open the cabinet doors."


class PickPlaceCounterToCabinet(CabinetTask):
    """RoboCasa PickPlaceCounterToCabinet (target): the cabinet's doors already open 90-100%
    (normalised U(0.90, 1.00) per door), a graspable object on the counter in front of the cabinet,
    1-2 distractors on the counter beside it and one at the back of the cabinet.

    Deviation: RoboCasa samples the object in a 0.60 x 0.30 box at the front of the counter in front
    of the cabinet; ours is 0.60 wide at most (narrower where the cabinet is: it stays 0.16 m inside
    the cabinet's sides, so the forearm clears the open doors) and its centre lies 0.06-0.20 m behind the counter
    front, since the wall cabinet overhangs the back of the counter.
    Success: obj_inside_of(obj, shelf region, full: all 8 bounding-box corners inside the region
    grown by 0.05) and gripper_obj_far (end effector > 0.25 m from the object).
    """

    task_name = "PickPlaceCounterToCabinet"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        scene = self._scene(rng)
        spec = self.cabinet
        obj = sample_object(rng, "graspable", name="obj")
        half_x = min(0.30, spec.width / 2 - OBJ_SIDE_MARGIN)
        region = [spec.x - half_x, spec.x + half_x, 0.06, 0.20]
        scene.add(scene.on_counter(obj, rng.uniform(region[0], region[1]), rng.uniform(region[2], region[3])))
        # one distractor at the back of the cabinet
        back = sample_object(rng, "shelf_back", name="distr_cab")
        hr = footprint_radius(back)
        lo, hi = spec.interior
        back.pos = [spec.x + float(rng.uniform(lo[0] + hr + 0.02, hi[0] - hr - 0.02)),
                    spec.y + hi[1] - hr - 0.01, spec.floor_z + back.half_height + 0.003]
        scene.add(back, footprint=False)
        scene.add_distractors(n_range=(1, 3))
        norms = {d.key: float(rng.uniform(0.90, 1.00)) for d in spec.door_infos}
        return self._layout(scene, {"obj": obj.name, "obj_category": obj.category, "door_init_norms": norms,
                                    "obj_region": {"x0": region[0], "x1": region[1], "y0": region[2],
                                                   "y1": region[3]}})

    def init_articulation(self, rng: np.random.Generator) -> None:
        for d in self.cabinet.door_infos:
            self.sim.data.set_joint_qpos(d.joint, self.layout.meta["door_init_norms"][d.key] * d.open_q)
        self.sim.forward()

    def obj_inside(self) -> bool:
        r = self.layout.meta["shelf_region"]
        return obj_inside_region(self.obj_corners("obj"), r["lo"], r["hi"])

    def check_success(self) -> bool:
        r = self.layout.meta["shelf_region"]
        return counter_to_cabinet_success(self.obj_corners("obj"), r["lo"], r["hi"], self.eef_pos(),
                                          self.obj_pos("obj"))

    def instruction(self) -> str:
        return f"Pick the {category_phrase(self.layout.meta['obj_category'])} from the counter and place it in the cabinet."

    def task_state(self) -> dict:
        st = super().task_state()
        st.update(obj_pos=self.obj_pos("obj").tolist(), obj_inside=self.obj_inside(),
                  eef_obj_dist=float(np.linalg.norm(self.eef_pos() - self.obj_pos("obj"))))
        return st
