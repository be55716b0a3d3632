"""Sink tasks (RoboCasa): TurnOffSinkFaucet, TurnOnSinkFaucet, PickPlaceCounterToSink,
PickPlaceSinkToCounter, rebuilt from MJCF primitives.

Common deviations from RoboCasa, by necessity: the sink is the procedural fixture of
:mod:`clo.sim.sink` (a single basin, one lever faucet; no meshes); the kitchen is one straight
counter run (base cabinets and worktop left and right of the sink); objects are single
primitives (ball, cylinder) carrying RoboCasa category names; the water is a site whose alpha is
set to 1 when on (RoboCasa uses 0.5 and also scales its radius with the pressure).

The success predicates are small pure functions (:func:`water_on`, :func:`point_in_region`,
:func:`gripper_obj_far`, :func:`obj_in_receptacle`) so tests can call them with numbers.
"""
from __future__ import annotations

import numpy as np

from clo.sim import sink as sk
from clo.sim.kitchen_env import KitchenEnv, Layout, ObjectSpec
from clo.sim.scene import COUNTER_DEPTH, COUNTER_RUN, counter_run_around, robot_facing

WATER_ON_MIN = 0.40
GRIPPER_FAR = 0.25
RECEPTACLE_FRAC = 0.7
INSIDE_PARTIAL_TH = 0.0     # RoboCasa's obj_inside_of: partial check uses th = 0 (centre inside)

# Graspable and washable (RoboCasa "washable" groups), as primitives: (category, shape, size, density).
# Radii stay <= 0.034 m so the Panda's 0.08 m opening clears them by >= 6 mm a side.
WASHABLE = [("cup", "cylinder", [0.030, 0.045], 250.0), ("mug", "cylinder", [0.031, 0.048], 300.0),
            ("can", "cylinder", [0.029, 0.058], 400.0), ("apple", "ball", [0.033], 600.0),
            ("orange", "ball", [0.034], 600.0), ("lemon", "ball", [0.028], 600.0),
            ("peach", "ball", [0.032], 600.0), ("bottle", "cylinder", [0.027, 0.075], 300.0)]
# Food for the sink-to-counter task: upright cylinders and boxes (a primitive sphere would roll off
# a flat plate after release; RoboCasa's fruit meshes do not roll like that). Footprint half-sizes
# stay <= 0.03 m so the gripper closes across them; half-heights >= 0.025 m keep the fingertips
# above the basin floor.
FOOD = [("yogurt", "cylinder", [0.028, 0.035], 500.0), ("canned_food", "cylinder", [0.029, 0.045], 600.0),
        ("cupcake", "cylinder", [0.029, 0.028], 400.0), ("cheese", "box", [0.030, 0.024, 0.025], 600.0),
        ("butter", "box", [0.028, 0.022, 0.025], 600.0), ("tofu", "box", [0.030, 0.028, 0.026], 500.0)]
# Wide, flat receptacles: (category, radius range, half-height).
CONTAINERS = [("plate", (0.095, 0.115), 0.010), ("bowl", (0.080, 0.095), 0.022)]
DISTRACTORS = [("apple", "ball", [0.035]), ("can", "cylinder", [0.032, 0.06]),
               ("cup", "cylinder", [0.04, 0.05]), ("box", "box", [0.04, 0.03, 0.05]),
               ("orange", "ball", [0.037]), ("bottle", "cylinder", [0.03, 0.09]),
               ("sponge", "box", [0.045, 0.03, 0.015])]
COLOURS = [[0.8, 0.2, 0.2, 1], [0.2, 0.6, 0.2, 1], [0.2, 0.3, 0.8, 1], [0.9, 0.7, 0.1, 1],
           [0.6, 0.3, 0.7, 1], [0.9, 0.5, 0.2, 1], [0.95, 0.95, 0.92, 1], [0.3, 0.75, 0.8, 1]]


# ------------------------------------------------------------------ pure success predicates
def water_on(q: float) -> bool:
    """RoboCasa's Sink.get_handle_state: water_on = 0.40 < (q mod 2pi) < pi."""
    qm = float(q) % (2 * np.pi)
    return WATER_ON_MIN < qm < np.pi


def point_in_region(p, lo, hi, th: float = INSIDE_PARTIAL_TH) -> bool:
    """Whether point p lies inside the axis-aligned box [lo, hi] grown by th on every side."""
    p, lo, hi = (np.asarray(v, dtype=float) for v in (p, lo, hi))
    return bool(np.all(p >= lo - th) and np.all(p <= hi + th))


def gripper_obj_far(eef, obj_pos, th: float = GRIPPER_FAR) -> bool:
    """RoboCasa: distance from the end-effector site to the object's body position > th."""
    return bool(np.linalg.norm(np.asarray(eef, float) - np.asarray(obj_pos, float)) > th)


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


def _rgba(rng, lo=0.55, hi=0.95) -> str:
    return " ".join(f"{c:.3f}" for c in (*rng.uniform(lo, hi, 3), 1.0))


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
            rgba=_rgba(rng))

    def _scene(self, rng: np.random.Generator):
        spec = self._sample_sink(rng)
        self.sink = spec
        sx, hw, d = spec.x, spec.width / 2, spec.depth
        counters, classes = counter_run_around(sx, hw, depth=d)
        fixtures = [sk.sink(spec), *counters]
        classes = {"sink": "sink", **classes}
        # The robot faces the sink, lined up sideways with it (RoboCasa: init_robot_base_pos = sink).
        return spec, fixtures, classes, robot_facing(rng, sx)

    def _sink_meta(self) -> dict:
        s = self.sink
        lo, hi = s.basin_region()
        return {"sink_x": s.x, "sink_width": s.width, "basin_region": {"lo": lo, "hi": hi},
                "basin_floor_z": s.floor_z, "counter_top_z": s.top_z,
                "fixture_refs": {"sink": "sink", "counter": "countertop_left"}}

    @staticmethod
    def _free(pos, placed, min_dist) -> bool:
        return all(np.linalg.norm(np.asarray(pos[:2]) - np.asarray(p[:2])) > min_dist + r for p, r in placed)

    def _counter_distractors(self, rng, placed: list, keep_out=None, n_range=(1, 4)) -> list[ObjectSpec]:
        """1-3 distractors on the counter left/right of the sink, clear of ``placed`` and keep-out boxes."""
        s = self.sink
        objs = []
        top = s.top_z
        for i in range(int(rng.integers(*n_range))):
            cat, shape, size = DISTRACTORS[rng.integers(len(DISTRACTORS))]
            obj = ObjectSpec(name=f"distr_counter_{i}", category=cat, shape=shape, size=list(size),
                             rgba=COLOURS[rng.integers(len(COLOURS))], pos=[0, 0, 0],
                             yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)))
            for _ in range(200):
                side = rng.choice([-1.0, 1.0])
                x = s.x + side * float(rng.uniform(s.width / 2 + 0.06, COUNTER_RUN - 0.15))
                y = float(rng.uniform(0.08, s.depth - 0.08))
                if not self._free([x, y], placed, 0.10):
                    continue
                if keep_out and any(b[0] <= x <= b[1] and b[2] <= y <= b[3] for b in keep_out):
                    continue
                break
            obj.pos = [x, y, top + obj.half_height + 0.003]
            placed.append((obj.pos, 0.05))
            objs.append(obj)
        return objs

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
    def _obj_index(self, name: str) -> int:
        return [o.name for o in self.layout.objects].index(name)

    def obj_pos(self, name: str) -> np.ndarray:
        obj = self.objects[self._obj_index(name)]
        return np.array(self.sim.data.get_body_xpos(obj.root_body))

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
        spec, fixtures, classes, robot = self._scene(rng)
        q0 = self._sample_handle(rng)
        objects = self._counter_distractors(rng, placed=[])
        meta = {**self._sink_meta(), "handle_init_q": q0,
                "fixture_refs": {"sink": "sink"}}
        return Layout(fixtures=fixtures, fixture_classes=classes, robot_pos=robot,
                      robot_yaw=float(np.pi / 2), objects=objects, meta=meta)

    def _sample_handle(self, rng) -> float:
        raise NotImplementedError


class TurnOffSinkFaucet(_FaucetTask):
    """TurnOffSinkFaucet (RoboCasa source task): the water runs; push the lever down.

    Initial handle q ~ U(0.40, 0.50) (RoboCasa set_handle_state "on"); success = not water_on with
    water_on = 0.40 < (q mod 2pi) < pi. Deviations: procedural lever faucet (lever along -x,
    knob at its end); the temperature and spout joints start at 0; 1-3 counter distractors.
    """

    task_name = "TurnOffSinkFaucet"
    horizon_steps = 300

    def _sample_handle(self, rng) -> float:
        return float(rng.uniform(0.40, 0.50))

    def check_success(self) -> bool:
        self._update_water()
        return not self.water_on()

    def instruction(self) -> str:
        return "Turn off the sink faucet."


class TurnOnSinkFaucet(_FaucetTask):
    """TurnOnSinkFaucet (RoboCasa): the water is off (q = 0); lift the lever until water_on.

    Deviations as for :class:`TurnOffSinkFaucet`.
    """

    task_name = "TurnOnSinkFaucet"
    horizon_steps = 600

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
    horizon_steps = 600

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        spec, fixtures, classes, robot = self._scene(rng)
        side = float(rng.choice([-1.0, 1.0]))
        cat, shape, size, dens = WASHABLE[rng.integers(len(WASHABLE))]
        size = [float(v * rng.uniform(0.95, 1.0)) for v in size]
        obj = ObjectSpec(name="obj", category=cat, shape=shape, size=size,
                         rgba=COLOURS[rng.integers(len(COLOURS))], pos=[0, 0, 0],
                         yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)), density=dens)
        x0, x1, y0, y1 = self._counter_region(side, size[0])
        obj.pos = [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), spec.top_z + obj.half_height + 0.002]
        # A distractor at the back of the basin.
        dcat, dshape, dsize, ddens = WASHABLE[rng.integers(len(WASHABLE))]
        lo, hi = spec.basin_region()
        r = dsize[0]
        dist_sink = ObjectSpec(
            name="distr_sink", category=dcat, shape=dshape, size=list(dsize),
            rgba=COLOURS[rng.integers(len(COLOURS))],
            pos=[float(rng.uniform(lo[0] + r + 0.03, hi[0] - r - 0.03)), float(hi[1] - r - rng.uniform(0.01, 0.04)),
                 spec.floor_z + (dsize[1] if dshape == "cylinder" else r) + 0.002],
            yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)), density=ddens)
        keep_out = [(min(x0, x1) - 0.10, max(x0, x1) + 0.10, -1.0, y1 + 0.10)]
        distr = self._counter_distractors(rng, placed=[(obj.pos, 0.10)], keep_out=keep_out)
        meta = {**self._sink_meta(), "obj_side": "left" if side < 0 else "right", "obj_category": cat,
                "handle_init_q": 0.0,
                "fixture_refs": {"sink": "sink", "counter": "countertop_left" if side < 0 else "countertop_right"}}
        return Layout(fixtures=fixtures, fixture_classes=classes, robot_pos=robot,
                      robot_yaw=float(np.pi / 2), objects=[obj, dist_sink, *distr], meta=meta)

    def check_success(self) -> bool:
        self._update_water()
        lo, hi = self.sink.basin_region()
        return counter_to_sink_success(self.obj_pos("obj"), self.eef_pos(), lo, hi)

    def instruction(self) -> str:
        return f"Pick the {self.layout.meta['obj_category']} from the counter and place it in the sink."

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
    horizon_steps = 900

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        spec, fixtures, classes, robot = self._scene(rng)
        side = float(rng.choice([-1.0, 1.0]))
        cat, shape, size, dens = FOOD[rng.integers(len(FOOD))]
        size = [float(v * rng.uniform(0.95, 1.0)) for v in size]
        lo, hi = spec.basin_region()
        r = float(np.hypot(size[0], size[1])) if shape == "box" else size[0]  # footprint radius
        cx = (lo[0] + hi[0]) / 2
        rx0, rx1 = max(lo[0] + r + 0.01, cx - 0.125 + r), min(hi[0] - r - 0.01, cx + 0.125 - r)
        ry0, ry1 = max(lo[1] + r + 0.01, hi[1] - 0.25 + r), hi[1] - r - 0.01
        hh = {"cylinder": size[1], "box": size[2] if len(size) > 2 else r}.get(shape, r)
        obj = ObjectSpec(name="obj", category=cat, shape=shape, size=size,
                         rgba=COLOURS[rng.integers(len(COLOURS))],
                         pos=[float(rng.uniform(rx0, rx1)), float(rng.uniform(ry0, ry1)), spec.floor_z + hh + 0.002],
                         yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)), density=dens)
        ccat, (rlo, rhi), chh = CONTAINERS[rng.integers(len(CONTAINERS))]
        crad = float(rng.uniform(rlo, rhi))
        x0, x1, y0, y1 = self._counter_region(side, crad)
        cont = ObjectSpec(name="container", category=ccat, shape="cylinder", size=[crad, chh],
                          rgba=COLOURS[rng.integers(len(COLOURS))],
                          pos=[float(rng.uniform(x0, x1)), float(rng.uniform(y0, max(y0, y1))), spec.top_z + chh + 0.002],
                          yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)), density=600.0)
        keep_out = [(min(x0, x1) - crad - 0.08, max(x0, x1) + crad + 0.08, -1.0, y1 + crad + 0.10)]
        distr = self._counter_distractors(rng, placed=[(cont.pos, crad + 0.05)], keep_out=keep_out)
        meta = {**self._sink_meta(), "container_side": "left" if side < 0 else "right", "obj_category": cat,
                "container_category": ccat, "container_radius": crad, "handle_init_q": 0.0,
                "fixture_refs": {"sink": "sink", "counter": "countertop_left" if side < 0 else "countertop_right"}}
        return Layout(fixtures=fixtures, fixture_classes=classes, robot_pos=robot,
                      robot_yaw=float(np.pi / 2), objects=[obj, cont, *distr], meta=meta)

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
        return (f"Pick the {m['obj_category']} from the sink and place it on the {m['container_category']} "
                "located on the counter.")

    def task_state(self) -> dict:
        obj_ids, cont_ids, counter_ids = self._contact_sets()
        p, c = self.obj_pos("obj"), self.obj_pos("container")
        return {**super().task_state(), "obj_pos": p.tolist(), "container_pos": c.tolist(),
                "container_radius": self.layout.meta["container_radius"],
                "obj_on_container": self.touching(obj_ids, cont_ids),
                "container_on_counter": self.touching(cont_ids, counter_ids),
                "gripper_obj_far": gripper_obj_far(self.eef_pos(), p)}
