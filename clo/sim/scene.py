"""The kitchen scene builder: the task's counter run in a whole kitchen, the robot, objects on free counter space.

Every task family builds its scene with one :class:`KitchenScene`, in the task frame
(:mod:`clo.sim.frame`: x along the run, the fixture's front face at y = 0, the run's back at
y = depth):

1. ``KitchenScene(rng, ref_x)`` for a counter run through the reference fixture at ``ref_x``;
2. ``add_fixture`` the task's fixture(s) (the first one is the reference) and ``counter_run``
   the base cabinets and worktop around them (free-standing on the worktop, under it like a
   drawer cabinet, or built into it like a sink or a cooktop); ``add_wall`` for wall cabinets;
3. ``place_robot`` (tasks.md: base 0.20 m out from the fixture's front face, lined up sideways with
   the reference, jitter U(+-0.15 m) sideways and U(+-0.05 m) in depth, facing the counter);
4. ``keep_out`` boxes of worktop (fixture footprints, door swings, where the arm works, regions a
   task object is carried through), ``add`` the task's own objects (their footprints count), then
   ``add_distractors``: 1-3 objects from :mod:`clo.sim.objects` on free worktop, every footprint
   clear of every keep-out box and at least ``MIN_GAP`` from every other footprint;
5. ``layout(meta)`` -> :class:`~clo.sim.spec.Layout` (``meta["counter_keep_out"]`` records
   the keep-out boxes, ``meta["variation"]`` the layout family, the counter segment and the
   object categories, ``meta["kitchen"]`` the plan).

The kitchen (:mod:`clo.sim.layouts`) is drawn when the run's ends are first needed (the first
``x0``/``x1``, at the latest in ``layout``): a family after RoboCasa's blueprints, the segment
the run is, and how far the run reaches either way before a corner, a side wall or its end, all
outside the working span (the robot's footprint with room to drive, every keep-out box and task
object). ``layout`` then builds the counter run and the other segments in the task frame, wraps
every fixture in one static body at the task frame's world pose and gives the robot's pose in
the world. Everything random is drawn from the ``rng`` handed in (the case seed).
"""
from __future__ import annotations

import numpy as np

import xml.etree.ElementTree as ET

from clo.sim import fixtures as fx
from clo.sim import layouts
from clo.sim.objects import footprint_radius, sample_object
from clo.sim.spec import Layout, ObjectSpec

BASE_CLEARANCE = 0.20        # base front 0.20 m out from the fixture front face
BASE_FRONT_EXTENT = 0.15     # the Omron footprint reaches 0.15 m in front of its origin
ROBOT_LATERAL_JITTER = 0.15
ROBOT_DEPTH_JITTER = 0.05
BASE_HALF_WIDTH = 0.25      # the Omron footprint's half width (its box: 0.55 m behind to 0.15 m in front)
BASE_BACK_EXTENT = 0.55
DRIVE_ROOM = 0.30            # the working span reaches this far beside the robot's footprint
ARM_ROOM = 0.15              # ... and beside every task object's footprint
UNPLACED_SPAN = 0.90         # the span's half width around the reference before the robot is placed
COUNTER_DEPTH = 0.60
COUNTER_TOP = 0.93           # worktop surface (counter_top at z 0.90 + 0.03)
ROBOT_YAW = float(np.pi / 2)  # facing the counter (+y)
MIN_GAP = 0.04               # clearance between the footprints of two objects on the worktop
END_MARGIN = 0.10            # footprints stay this far inside the ends of the run
FRONT_MARGIN = 0.06          # ... this far behind the counter's front edge (y = 0)
BACK_MARGIN = 0.03           # ... and this far in front of the wall
DROP = 0.003                 # objects are placed this far above their support
PLACE_TRIES = 500


def robot_facing(rng: np.random.Generator, ref_x: float, depth_offset: float = 0.0) -> list[float]:
    """Base (x, y) lined up with ``ref_x``, facing the counter (+y), with the spec's jitter."""
    lateral = ref_x + float(rng.uniform(-ROBOT_LATERAL_JITTER, ROBOT_LATERAL_JITTER))
    y = -(BASE_CLEARANCE + BASE_FRONT_EXTENT + depth_offset) + float(rng.uniform(-ROBOT_DEPTH_JITTER,
                                                                                   ROBOT_DEPTH_JITTER))
    return [lateral, y]


def fixture_rgba(rng: np.random.Generator, lo: float = 0.55, hi: float = 0.95) -> str:
    """A light random fixture colour as an MJCF rgba string."""
    return " ".join(f"{c:.3f}" for c in (*rng.uniform(lo, hi, 3), 1.0))


def box_distance(p, box) -> float:
    """Distance from xy point p to the axis-aligned box (x0, x1, y0, y1); 0 inside."""
    x0, x1, y0, y1 = box
    dx = max(x0 - p[0], 0.0, p[0] - x1)
    dy = max(y0 - p[1], 0.0, p[1] - y1)
    return float(np.hypot(dx, dy))


def footprints_clear(p, r, placed, keep_out, gap: float = MIN_GAP) -> bool:
    """A footprint circle (p, r) clear of keep-out boxes and ``gap`` from every placed (q, rq)."""
    if any(box_distance(p, b) < r for b in keep_out):
        return False
    return all(np.hypot(p[0] - q[0], p[1] - q[1]) >= r + rq + gap for q, rq in placed)


class KitchenScene:
    """One scene under construction (see the module docstring for the order of calls)."""

    def __init__(self, rng: np.random.Generator, ref_x: float, depth: float = COUNTER_DEPTH,
                 top_z: float = COUNTER_TOP):
        self.rng, self.ref_x, self.depth, self.top_z = rng, float(ref_x), depth, top_z
        self.fixtures: list = []
        self.classes: dict[str, str] = {}
        self.objects: list[ObjectSpec] = []
        self.keep_outs: list[tuple[float, float, float, float]] = []
        self.footprints: list[tuple[list[float], float]] = []
        self.robot_pos: list[float] | None = None
        self._run: tuple | None = None        # counter_run's arguments, built in layout()
        self._wall_top: float | None = None   # add_wall's request
        self._plan: layouts.KitchenPlan | None = None

    # ------------------------------------------------------------ the kitchen
    @property
    def plan(self) -> layouts.KitchenPlan:
        """The kitchen around the run, drawn on first use (see the module docstring)."""
        if self._plan is None:
            classes = list(self.classes.values())
            kind = layouts.fixture_kind(classes[0]) if classes else "drawer"
            self._plan = layouts.draw_plan(self.rng, kind, self.ref_x, self.working_span(), self.depth)
        return self._plan

    def working_span(self) -> tuple[float, float]:
        """The x interval no corner run, side wall or run end may come into."""
        if self.robot_pos is None:
            lo, hi = self.ref_x - UNPLACED_SPAN, self.ref_x + UNPLACED_SPAN
        else:
            room = BASE_HALF_WIDTH + DRIVE_ROOM
            lo, hi = self.robot_pos[0] - room, self.robot_pos[0] + room
        spans = [(b[0], b[1]) for b in self.keep_outs]
        spans += [(p[0] - r - ARM_ROOM, p[0] + r + ARM_ROOM) for p, r in self.footprints]
        if self._run is not None and self._run[0] is not None:
            spans.append(self._run[0])
        for a, b in spans:
            lo, hi = min(lo, a), max(hi, b)
        return float(lo), float(hi)

    @property
    def x0(self) -> float:
        return self.plan.x0

    @property
    def x1(self) -> float:
        return self.plan.x1

    def add_fixture(self, element, cls: str) -> None:
        self.fixtures.append(element)
        self.classes[element.get("name")] = cls

    def counter_run(self, gap: tuple[float, float] | None = None, built_in: bool = False) -> None:
        """Base cabinets and the worktop along the whole run.

        ``gap=None``: one ``counter`` block and one ``countertop`` (fixtures stand on it).
        ``gap=(xa, xb)``: the base cabinets ``counter_left``/``counter_right`` leave the gap free for
        a fixture under the worktop (a drawer cabinet): one ``countertop``; with ``built_in`` the
        worktop is split too (``countertop_left``/``countertop_right``), for a sink or a cooktop.
        """
        self._run = (gap, built_in)

    def _counter_elements(self) -> None:
        gap, built_in = self._run
        d, x0, x1 = self.depth, self.x0, self.x1
        if gap is None:
            self.add_fixture(fx.counter_block("counter", x0, x1, depth=d), "counter")
            self.add_fixture(fx.counter_top("countertop", x0, x1, depth=d + 0.02), "counter")
            return
        xa, xb = gap
        self.add_fixture(fx.counter_block("counter_left", x0, xa, depth=d), "counter")
        self.add_fixture(fx.counter_block("counter_right", xb, x1, depth=d), "counter")
        if built_in:
            self.add_fixture(fx.counter_top("countertop_left", x0, xa, depth=d + 0.02), "counter")
            self.add_fixture(fx.counter_top("countertop_right", xb, x1, depth=d + 0.02), "counter")
        else:
            self.add_fixture(fx.counter_top("countertop", x0, x1, depth=d + 0.02), "counter")

    def add_wall(self, height: float = 1.0) -> None:
        """A wall behind the run (for wall cabinets), reaching at least ``height`` above the worktop."""
        self._wall_top = max(self._wall_top or 0.0, self.top_z + height)

    # ------------------------------------------------------------ robot
    def place_robot(self, x: float | None = None, depth_offset: float = 0.0) -> list[float]:
        """The spec's base placement, lined up with ``x`` (default: the reference fixture)."""
        self.robot_pos = robot_facing(self.rng, self.ref_x if x is None else x, depth_offset)
        return self.robot_pos

    # ------------------------------------------------------------ objects
    def keep_out(self, x0: float, x1: float, y0: float = -1.0, y1: float = 2.0) -> None:
        """A box of worktop (world xy) that no distractor footprint may touch; full depth by default."""
        self.keep_outs.append((float(min(x0, x1)), float(max(x0, x1)), float(min(y0, y1)), float(max(y0, y1))))

    def keep_out_fixture(self, x: float, half_width: float, margin: float) -> None:
        """Full-depth keep-out over a fixture of half width ``half_width`` at ``x``, grown by ``margin``."""
        self.keep_out(x - half_width - margin, x + half_width + margin)

    def add(self, spec: ObjectSpec, footprint: bool = True) -> ObjectSpec:
        """Add a placed object; its footprint counts for the spacing of later counter objects."""
        self.objects.append(spec)
        if footprint:
            self.footprints.append((list(spec.pos[:2]), footprint_radius(spec)))
        return spec

    def on_counter(self, spec: ObjectSpec, x: float, y: float) -> ObjectSpec:
        """Set the spec's position standing on the worktop at (x, y)."""
        spec.pos = [float(x), float(y), self.top_z + spec.half_height + DROP]
        return spec

    def free_spot(self, r: float, gap: float = MIN_GAP) -> tuple[float, float]:
        """A uniformly drawn worktop point whose footprint circle of radius r is free."""
        xa, xb = self.x0 + END_MARGIN + r, self.x1 - END_MARGIN - r
        ya, yb = FRONT_MARGIN + r, self.depth - BACK_MARGIN - r
        for _ in range(PLACE_TRIES):
            p = (float(self.rng.uniform(xa, xb)), float(self.rng.uniform(ya, yb)))
            if footprints_clear(p, r, self.footprints, self.keep_outs, gap):
                return p
        raise RuntimeError(f"no free worktop spot for a footprint of radius {r:.3f} "
                           f"(keep-out {self.keep_outs}, {len(self.footprints)} objects placed)")

    def add_distractors(self, n_range=(1, 4), key: str = "distractor", prefix: str = "distr_counter",
                        gap: float = MIN_GAP) -> list[ObjectSpec]:
        """``rng.integers(*n_range)`` objects from ``key`` (a group of :mod:`clo.sim.objects`) on free
        worktop, named ``{prefix}_{i}``."""
        out = []
        for i in range(int(self.rng.integers(*n_range))):
            spec = sample_object(self.rng, key, name=f"{prefix}_{i}")
            x, y = self.free_spot(footprint_radius(spec), gap)
            out.append(self.add(self.on_counter(spec, x, y)))
        return out

    # ------------------------------------------------------------ result
    def _kitchen_elements(self) -> None:
        plan = self.plan
        if self._run is not None:
            self._counter_elements()
        wall_top = None if not (self._wall_top or plan.segment.wall) else max(self._wall_top or 0.0, layouts.WALL_HEIGHT)
        for element, cls in (layouts.run_elements(plan, self.depth, self.top_z, wall_top)
                             + layouts.corner_elements(plan, self.depth, self.top_z)
                             + layouts.behind_elements(plan, self.top_z)):
            self.add_fixture(element, cls)

    def variation(self) -> dict:
        """This scene's part of the case's variation record (contract 2 of issue 16)."""
        return {"layout_family": self.plan.family, "counter_segment": self.plan.segment.name,
                "object_category": sorted({o.category for o in self.objects})}

    def layout(self, meta: dict) -> Layout:
        if self.robot_pos is None:
            raise RuntimeError("place_robot() before layout()")
        self._kitchen_elements()
        frame = self.plan.frame()
        kitchen = ET.Element("body", name="kitchen", pos=fx._fmt(frame.pos),
                             quat=fx._fmt([np.cos(frame.yaw / 2), 0, 0, np.sin(frame.yaw / 2)]))
        kitchen.extend(self.fixtures)
        variation = {**meta.get("variation", {}), **self.variation()}
        meta = {**meta, "counter_keep_out": [list(b) for b in self.keep_outs], "variation": variation,
                "kitchen": self.plan.record()}
        return Layout(fixtures=[kitchen], fixture_classes=dict(self.classes),
                      robot_pos=frame.xy_to_world(self.robot_pos), robot_yaw=ROBOT_YAW + frame.yaw,
                      objects=list(self.objects), meta=meta, frame=frame.pose())

