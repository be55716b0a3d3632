"""Sink tasks (RoboCasa): TurnOffSinkFaucet, TurnOnSinkFaucet, PickPlaceCounterToSink,
PickPlaceSinkToCounter, rebuilt from MJCF primitives.

Common deviations from RoboCasa, by necessity: the sink is the procedural fixture of
:mod:`clo.sim.sink` (a single basin; a faucet with a lever or a knob handle, drawn per case,
``Layout.meta["variation"]["handle_type"]``; no meshes); the sink's counter run has base
cabinets and worktop left and right of the sink (:class:`clo.sim.scene.KitchenScene`); objects
come from the primitive library :mod:`clo.sim.objects` (RoboCasa category names; a mug has a box
handle); the water is a site whose alpha is set to 1 when on (RoboCasa uses 0.5 and also
scales its radius with the pressure).

The success predicates are small pure functions (:func:`water_on`, :func:`point_in_region`,
:func:`obj_in_receptacle`; :func:`gripper_obj_far` is shared, from :mod:`clo.sim.tasks.predicates`)
so tests can call them with numbers.
"""
from __future__ import annotations

import numpy as np

from clo.sim import sink as sk
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.objects import category_phrase, footprint_radius, sample_object
from clo.sim.scene import COUNTER_DEPTH, KitchenScene, fixture_rgba
from clo.sim.spec import Layout
from clo.sim.tasks.predicates import gripper_obj_far

WATER_ON_MIN = 0.40
RECEPTACLE_FRAC = 0.7
INSIDE_PARTIAL_TH = 0.0     # RoboCasa's obj_inside_of: partial check uses th = 0 (centre inside)
SINK_KEEP_OUT = 0.02        # distractor footprints stay this far beside the sink
# Food picked out of the sink (group "sink_food" of clo.sim.objects): footprint half sizes <= 0.03 m
# so the gripper closes across them, half heights >= 0.025 m keep the fingertips off the basin floor.
SINK_FOOD_FIT = dict(fit_max=(0.030, 0.030, 1.0), fit_min=(0.0, 0.0, 0.025))
# Containers on the counter: wide flat receptacles (radius >= 0.08 m).
CONTAINER_FIT = dict(fit_min=(0.08, 0.08, 0.0))


# ------------------------------------------------------------------ pure success predicates
def water_on(q: float) -> bool:
    """RoboCasa's Sink.get_handle_state: water_on = 0.40 < (q mod 2pi) < pi."""
    qm = float(q) % (2 * np.pi)
    return WATER_ON_MIN < qm < np.pi


def point_in_region(p, lo, hi, th: float = INSIDE_PARTIAL_TH) -> bool:
    """Whether point p lies inside the axis-aligned box [lo, hi] grown by th on every side."""
    p, lo, hi = (np.asarray(v, dtype=float) for v in (p, lo, hi))
    return bool(np.all(p >= lo - th) and np.all(p <= hi + th))


def obj_in_receptacle(touching: bool, obj_pos, recep_pos, recep_radius: float,
                      frac: float = RECEPTACLE_FRAC) -> bool:
    """RoboCasa's check_obj_in_receptacle: touching and xy distance < frac * horizontal radius."""
    d = np.linalg.norm(np.asarray(obj_pos, float)[:2] - np.asarray(recep_pos, float)[:2])
    return bool(touching and d < frac * recep_radius)


def counter_to_sink_success(obj_pos, eef, region_lo, region_hi) -> bool:
    """PickPlaceCounterToSink: obj_inside_of(obj, basin, partial) and gripper_obj_far."""
    return point_in_region(obj_pos, region_lo, region_hi) and gripper_obj_far(eef, obj_pos)


def sink_to_counter_success(obj_touches_container: bool, obj_pos, container_pos, container_radius: float,
                            container_touches_counter: bool, eef) -> bool:
    """PickPlaceSinkToCounter: in receptacle, receptacle on the counter, gripper far from the object."""
    return (obj_in_receptacle(obj_touches_container, obj_pos, container_pos, container_radius)
            and bool(container_touches_counter) and gripper_obj_far(eef, obj_pos))


class SinkTask(KitchenEnv):
    """Shared scene: a sink in a straight counter run, the robot in front of it."""

    task_name = "Sink"

    # ---------------------------------------------------------------- layout
    def _sample_sink(self, rng: np.random.Generator) -> sk.SinkSpec:
        width = float(rng.uniform(0.62, 0.78))
        basin_w = float(width - rng.uniform(0.14, 0.20))
        basin_d = float(rng.uniform(0.26, 0.31))
        basin_front = float(rng.uniform(0.04, 0.07))
        faucet_gap = 0.045
        faucet_y = basin_front + basin_d + 0.012 + faucet_gap
        spout_reach = float(faucet_y - (basin_front + basin_d / 2) - rng.uniform(0.0, 0.04))
        sx = float(rng.uniform(-0.6, 0.6))  # where along the kitchen run the sink stands
        return sk.SinkSpec(
            "sink", sx, width=width, depth=COUNTER_DEPTH, basin_width=basin_w, basin_depth=basin_d,
            basin_height=float(rng.uniform(0.15, 0.19)), basin_front=basin_front,
            faucet_x=float(rng.uniform(-0.03, 0.03)), faucet_gap=faucet_gap,
            column_height=float(rng.uniform(0.42, 0.48)), spout_reach=spout_reach,
            handle_z=float(rng.uniform(0.10, 0.13)), lever_length=float(rng.uniform(0.09, 0.11)),
            rgba=fixture_rgba(rng), **self._sample_handle_type(rng))

    @staticmethod
    def _sample_handle_type(rng: np.random.Generator) -> dict:
        """The faucet's handle: a lever or a knob beside the column (either side), half each."""
        handle_type = str(sk.HANDLE_TYPES[rng.integers(len(sk.HANDLE_TYPES))])
        side = float(rng.choice([-1.0, 1.0]))
        return {"handle_type": handle_type, "knob_side": side, "knob_offset": float(rng.uniform(0.10, 0.12)),
                "knob_neck": float(rng.uniform(0.040, 0.050))}

    def _scene(self, rng: np.random.Generator) -> KitchenScene:
        spec = self._sample_sink(rng)
        self.sink = spec
        scene = KitchenScene(rng, spec.x, depth=spec.depth, top_z=spec.top_z)
        scene.add_fixture(sk.sink(spec), "sink")
        scene.counter_run(gap=(spec.x - spec.width / 2, spec.x + spec.width / 2), built_in=True)
        # The robot faces the sink, lined up sideways with it (RoboCasa: init_robot_base_pos = sink).
        scene.place_robot()
        scene.keep_out_fixture(spec.x, spec.width / 2, SINK_KEEP_OUT)
        return scene

    def _sink_meta(self) -> dict:
        s = self.sink
        lo, hi = s.basin_region()
        return {"sink_x": s.x, "sink_width": s.width, "basin_region": {"lo": lo, "hi": hi},
                "basin_floor_z": s.floor_z, "counter_top_z": s.top_z, "handle_type": s.handle_type,
                "variation": {"fixture_variant": f"{s.handle_type}_faucet", "handle_type": s.handle_type},
                "fixture_refs": {"sink": "sink", "counter": "countertop_left"}}

    def _counter_region(self, side: float, radius: float, size=(0.30, 0.40)) -> tuple[float, float, float, float]:
        """The 0.30 x 0.40 sampling box at the front of the counter beside the sink (x0, x1, y0, y1)."""
        s = self.sink
        edge = s.x + side * s.width / 2
        a, b = edge + side * (radius + 0.03), edge + side * (size[0] - radius)
        return min(a, b), max(a, b), radius + 0.03, size[1] - radius

    # ---------------------------------------------------------------- water
    def handle_q(self) -> float:
        return self.joint_qpos(self.sink.handle_joint)

    def water_on(self) -> bool:
        return water_on(self.handle_q())

    def _update_water(self) -> None:
        sid = self.sim.model.site_name2id(self.sink.water_site)
        self.sim.model.site_rgba[sid][3] = 1.0 if self.water_on() else 0.0

    def update_latches(self) -> None:
        self._update_water()

    def init_articulation(self, rng: np.random.Generator) -> None:
        meta = self.layout.meta
        self.sim.data.set_joint_qpos(self.sink.handle_joint, float(meta.get("handle_init_q", 0.0)))
        self.sim.data.set_joint_qpos(self.sink.temp_joint, 0.0)
        self.sim.data.set_joint_qpos(self.sink.spout_joint, 0.0)
        self.sim.forward()
        self._update_water()

    # ---------------------------------------------------------------- contacts and objects
    def _geom_ids(self, names) -> set[int]:
        return {self.sim.model.geom_name2id(g) for g in names}

    def obj_geom_ids(self, name: str) -> set[int]:
        return self._geom_ids(self.objects[self._obj_index(name)].contact_geoms)

    def fixture_geom_ids(self, prefixes) -> set[int]:
        m = self.sim.model
        return {i for i in range(m.ngeom) if (m.geom_id2name(i) or "").startswith(tuple(prefixes))}

    def touching(self, a: set[int], b: set[int]) -> bool:
        d = self.sim.data
        for i in range(d.ncon):
            g1, g2 = d.contact[i].geom1, d.contact[i].geom2
            if (g1 in a and g2 in b) or (g1 in b and g2 in a):
                return True
        return False

    def task_state(self) -> dict:
        q = self.handle_q()
        return {"handle_q": q, "water_on": water_on(q),
                "knob_pos": self.site_pos(self.sink.knob_site).tolist(),
                "pivot_pos": self.site_pos(self.sink.pivot_site).tolist()}


class _FaucetTask(SinkTask):
    def sample_layout(self, rng: np.random.Generator) -> Layout:
        scene = self._scene(rng)
        q0 = self._sample_handle(rng)
        scene.add_distractors()
        return scene.layout({**self._sink_meta(), "handle_init_q": q0, "fixture_refs": {"sink": "sink"}})

    def _sample_handle(self, rng) -> float:
        raise NotImplementedError


class TurnOffSinkFaucet(_FaucetTask):
    """TurnOffSinkFaucet (RoboCasa source task): the water runs; push the lever down or turn the
    knob back (clockwise seen from above).

    Initial handle q ~ U(0.40, 0.50) (RoboCasa set_handle_state "on"); success = not water_on with
    water_on = 0.40 < (q mod 2pi) < pi. Deviations: procedural faucet (a lever along -x with a
    ball at its end, or a knob on a neck beside the column); the temperature and spout joints
    start at 0; 1-3 counter distractors.
    """

    task_name = "TurnOffSinkFaucet"

    def _sample_handle(self, rng) -> float:
        return float(rng.uniform(0.40, 0.50))

    def check_success(self) -> bool:
        self._update_water()
        return not self.water_on()

    def instruction(self) -> str:
        return "Turn off the sink faucet."


class TurnOnSinkFaucet(_FaucetTask):
    """TurnOnSinkFaucet (RoboCasa): the water is off (q = 0); lift the lever (or turn the knob
    counter-clockwise) until water_on.

    Deviations as for :class:`TurnOffSinkFaucet`.
    """

    task_name = "TurnOnSinkFaucet"

    def _sample_handle(self, rng) -> float:
        return 0.0

    def check_success(self) -> bool:
        self._update_water()
        return self.water_on()

    def instruction(self) -> str:
        return "Turn on the sink faucet."


class PickPlaceCounterToSink(SinkTask):
    """PickPlaceCounterToSink (RoboCasa source task, PnPCounterToSink).

    A graspable, washable object stands on the counter left or right of the sink, inside a
    0.30 x 0.40 box at the front of the counter next to the sink; one distractor stands in the
    back of the basin and 1-3 distractors on the counter. Success = obj_inside_of(obj, basin,
    partial) (the object's body centre inside the basin region box, th = 0 as in RoboCasa) and
    gripper_obj_far(obj, 0.25). Deviations: primitive objects (balls and cylinders, so the top-down
    grasp does not depend on yaw); RoboCasa's extra "try to place in a container" option is not used.
    """

    task_name = "PickPlaceCounterToSink"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        scene = self._scene(rng)
        spec = self.sink
        side = float(rng.choice([-1.0, 1.0]))
        obj = sample_object(rng, "washable", name="obj")
        x0, x1, y0, y1 = self._counter_region(side, footprint_radius(obj))
        scene.add(scene.on_counter(obj, rng.uniform(x0, x1), rng.uniform(y0, y1)))
        # A distractor at the back of the basin.
        dist_sink = sample_object(rng, "washable", name="distr_sink")
        lo, hi = spec.basin_region()
        r = footprint_radius(dist_sink)
        dist_sink.pos = [float(rng.uniform(lo[0] + r + 0.03, hi[0] - r - 0.03)),
                         float(hi[1] - r - rng.uniform(0.01, 0.04)), spec.floor_z + dist_sink.half_height + 0.002]
        scene.add(dist_sink, footprint=False)
        scene.keep_out(x0 - 0.10, x1 + 0.10, -1.0, y1 + 0.10)  # where the object is picked up
        scene.add_distractors()
        return scene.layout({**self._sink_meta(), "obj_side": "left" if side < 0 else "right",
                             "obj_category": obj.category, "handle_init_q": 0.0,
                             "fixture_refs": {"sink": "sink",
                                              "counter": "countertop_left" if side < 0 else "countertop_right"}})

    def check_success(self) -> bool:
        self._update_water()
        lo, hi = self.sink.basin_region()
        return counter_to_sink_success(self.obj_pos("obj"), self.eef_pos(), lo, hi)

    def instruction(self) -> str:
        return f"Pick the {category_phrase(self.layout.meta['obj_category'])} from the counter and place it in the sink."

    def task_state(self) -> dict:
        lo, hi = self.sink.basin_region()
        p = self.obj_pos("obj")
        return {**super().task_state(), "obj_pos": p.tolist(), "obj_in_sink": point_in_region(p, lo, hi),
                "gripper_obj_far": gripper_obj_far(self.eef_pos(), p)}


class PickPlaceSinkToCounter(SinkTask):
    """PickPlaceSinkToCounter (RoboCasa, PnPSinkToCounter).

    A food object lies in the back of the basin (a 0.25 x 0.25 region at the back, centred on the
    basin); a wide flat container (plate or bowl) stands on the counter left or right of the
    sink, in the 0.30 x 0.40 box at the front next to the sink; 1-3 counter distractors.
    Success = check_obj_in_receptacle(obj, container) (touching, xy distance < 0.7 x container
    radius), the container touches the counter, and gripper_obj_far(obj, 0.25). Deviations:
    primitive food (upright cylinders and boxes: a primitive sphere rolls off a flat plate) and
    containers (flat cylinders without a rim).
    """

    task_name = "PickPlaceSinkToCounter"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        scene = self._scene(rng)
        spec = self.sink
        side = float(rng.choice([-1.0, 1.0]))
        obj = sample_object(rng, "sink_food", name="obj", **SINK_FOOD_FIT)
        lo, hi = spec.basin_region()
        r = footprint_radius(obj)
        cx = (lo[0] + hi[0]) / 2
        rx0, rx1 = max(lo[0] + r + 0.01, cx - 0.125 + r), min(hi[0] - r - 0.01, cx + 0.125 - r)
        ry0, ry1 = max(lo[1] + r + 0.01, hi[1] - 0.25 + r), hi[1] - r - 0.01
        obj.pos = [float(rng.uniform(rx0, rx1)), float(rng.uniform(ry0, ry1)), spec.floor_z + obj.half_height + 0.002]
        scene.add(obj, footprint=False)  # in the basin
        cont = sample_object(rng, "container", name="container", **CONTAINER_FIT)
        crad = float(cont.size[0])
        x0, x1, y0, y1 = self._counter_region(side, crad)
        scene.add(scene.on_counter(cont, rng.uniform(x0, x1), rng.uniform(y0, max(y0, y1))))
        cont.pos[2] = spec.top_z + cont.half_height + 0.002
        scene.keep_out(x0 - crad - 0.08, x1 + crad + 0.08, -1.0, y1 + crad + 0.10)  # where the food goes
        scene.add_distractors()
        return scene.layout({**self._sink_meta(), "container_side": "left" if side < 0 else "right",
                             "obj_category": obj.category, "container_category": cont.category,
                             "container_radius": crad, "handle_init_q": 0.0,
                             "fixture_refs": {"sink": "sink",
                                              "counter": "countertop_left" if side < 0 else "countertop_right"}})

    def _contact_sets(self):
        if getattr(self, "_contact_cache_model", None) is not self.sim.model:
            self._obj_ids = self.obj_geom_ids("obj")
            self._cont_ids = self.obj_geom_ids("container")
            self._counter_ids = self.fixture_geom_ids(["countertop_", "sink_top_", "counter_"])
            self._contact_cache_model = self.sim.model
        return self._obj_ids, self._cont_ids, self._counter_ids

    def check_success(self) -> bool:
        self._update_water()
        obj_ids, cont_ids, counter_ids = self._contact_sets()
        return sink_to_counter_success(
            self.touching(obj_ids, cont_ids), self.obj_pos("obj"), self.obj_pos("container"),
            self.layout.meta["container_radius"], self.touching(cont_ids, counter_ids), self.eef_pos())

    def instruction(self) -> str:
        m = self.layout.meta
        return (f"Pick the {category_phrase(m['obj_category'])} from the sink and place it on the "
                f"{category_phrase(m['container_category'])} "
                "located on the counter.")

    def task_state(self) -> dict:
        obj_ids, cont_ids, counter_ids = self._contact_sets()
        p, c = self.obj_pos("obj"), self.obj_pos("container")
        return {**super().task_state(), "obj_pos": p.tolist(), "container_pos": c.tolist(),
                "container_radius": self.layout.meta["container_radius"],
                "obj_on_container": self.touching(obj_ids, cont_ids),
                "container_on_counter": self.touching(cont_ids, counter_ids),
                "gripper_obj_far": gripper_obj_far(self.eef_pos(), p)}
