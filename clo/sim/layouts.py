"""Kitchen layout families after RoboCasa's blueprints, and the plan of one case's kitchen.

RoboCasa's layouts 0-9 (``kitchen_layouts/layout*.yaml``) are axis-aligned rooms built from
counter runs ("groups") along the walls, each turned by a multiple of 90 degrees, with corners
where two runs meet, a facing run in a galley, an island or a peninsula. The facts used here:
counters 0.65 m deep and 0.92 m high; wall cabinets 0.40 m deep, 0.92 m high, centred at 1.85 m
(bottom at 1.39 m); islands 2.25-2.75 m long and 1.0-1.6 m deep, 1.30-1.50 m from the run they
face; a galley's runs 1.9 m apart; a G's peninsula 1.9-2.55 m long, 2.2-3.1 m out from the main
run; runs that meet a corner run 1.1-3.0 m out from it. Which fixture types each run holds comes
from the blueprints too (the sink, the stove or cooktop, the microwave, the coffee machine; wall
cabinets and drawer stacks on most wall runs).

A task builds its scene in its task frame (:mod:`clo.sim.frame`); :func:`draw_plan` picks a
family and the segment the task's counter run is, and sizes the rest of the kitchen around the
task's working span; :meth:`KitchenPlan.elements` builds the other segments as plain boxes in
the task frame, and :meth:`KitchenPlan.frame` places the task frame in the family's world plan.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from clo.sim.frame import TaskFrame
from clo.sim.primitives import PANEL, STONE, _fmt, box

HALF_PI = float(np.pi / 2)
RUN_DEPTH = 0.65              # blueprint counter depth (the task's own run keeps its fixture's)
WALL_CAB_DEPTH = 0.40
WALL_CAB_Z = (1.39, 2.31)     # wall cabinets: bottom and top (0.92 high, centred at 1.85)
WALL_HEIGHT = 2.40
WALL_T = 0.02
SLAB = 0.03                   # worktop slab thickness (as clo.sim.fixtures.counter_top)
ISLAND_LENGTH = (2.25, 2.75)
ISLAND_DEPTH = (1.0, 1.6)
ISLAND_AISLE = (1.30, 1.50)   # island <-> the run it faces (front to front)
ISLAND_END_GAP = 1.30         # island end <-> a corner run's front (U-shaped with island)
GALLEY_AISLE = (1.80, 2.00)
PENINSULA_AISLE = (2.20, 3.10)
PENINSULA_LENGTH = (1.90, 2.55)
CORNER_RUN_LENGTH = (1.10, 3.00)
ROOM_DEPTH = 3.0              # side walls reach this far out from the back wall's run
CLEAR = 0.25                  # a corner run's front stays this far outside the span (the run goes on under it)
END_CLEAR = 0.40              # a side wall or an open run end: free worktop for distractors beside the span
END_SLACK = 0.9               # how much farther than needed an end may be
WALL_CAB_P = 0.7              # a wall-backed structure has wall cabinets with this probability
MIN_PIECE = 0.30              # wall cabinets shorter than this are left out

CLASS_KIND = {"housing_cabinet": "microwave"}   # a microwave's stack stands where a microwave does
ALL_KINDS = ("sink", "stove", "microwave", "coffee_machine", "cabinet", "drawer")


@dataclass(frozen=True)
class Segment:
    """One counter run of a family, as the task frame sees it when the task's fixture is on it.

    ``yaw``: world yaw of the run's task frame (RoboCasa's group_z_rot); ``anchor``: world xy
    the reference fixture lands on; ``left``/``right``: what the run meets at its -x/+x end
    (``corner``: a run turning towards the robot's side, ``wall``: a side wall, ``open``);
    ``behind``: what faces the run across the aisle (``none``, ``island``, ``run``, ``peninsula``);
    ``wall``: the run stands against a wall (an island does not); ``kinds``: fixture types the
    blueprints put on it."""

    name: str
    yaw: float
    anchor: tuple[float, float]
    left: str
    right: str
    behind: str
    wall: bool
    kinds: tuple[str, ...]


def _seg(name, yaw, anchor, left, right, behind="none", kinds=ALL_KINDS, wall=True) -> Segment:
    return Segment(name, float(yaw), anchor, left, right, behind, wall, tuple(kinds))


_ISLAND_KINDS = ("sink", "drawer")
FAMILIES: dict[str, tuple[Segment, ...]] = {
    "one_wall": (_seg("main", 0, (2.0, -0.65), "wall", "wall"),),
    "one_wall_island": (
        _seg("main", 0, (2.0, -0.65), "wall", "wall", "island",
             ("stove", "microwave", "coffee_machine", "cabinet", "drawer")),
        _seg("island", np.pi, (2.75, -1.95), "open", "open", "run", _ISLAND_KINDS, wall=False)),
    "L_shaped": (
        _seg("main", 0, (3.0, -0.65), "open", "corner", kinds=("sink", "cabinet", "drawer")),
        _seg("right", -HALF_PI, (4.55, -2.0), "corner", "open",
             kinds=("stove", "microwave", "coffee_machine", "cabinet", "drawer"))),
    "L_shaped_island": (
        _seg("main", 0, (2.2, -0.65), "corner", "open", "island", ("stove", "cabinet", "drawer")),
        _seg("left", HALF_PI, (0.65, -2.2), "open", "corner", "island",
             ("sink", "microwave", "coffee_machine", "cabinet", "drawer"))),
    "galley": (
        _seg("main", -HALF_PI, (2.55, -2.0), "wall", "open", "run",
             ("stove", "microwave", "coffee_machine", "cabinet", "drawer")),
        _seg("left", HALF_PI, (0.65, -2.0), "open", "wall", "run", ("sink", "cabinet", "drawer"))),
    "U_shaped": (
        _seg("main", 0, (2.2, -0.65), "corner", "corner", kinds=("sink", "cabinet", "drawer")),
        _seg("right", -HALF_PI, (3.75, -1.6), "corner", "open", kinds=("stove", "microwave", "cabinet", "drawer")),
        _seg("left", HALF_PI, (0.65, -1.6), "open", "corner", kinds=("coffee_machine", "cabinet", "drawer"))),
    "U_shaped_island": (
        _seg("main", 0, (3.2, -0.65), "corner", "corner", "island", ("stove", "cabinet", "drawer")),
        _seg("left", HALF_PI, (0.65, -2.0), "open", "corner", kinds=("microwave", "cabinet", "drawer")),
        _seg("right", -HALF_PI, (5.75, -2.0), "corner", "open", kinds=("coffee_machine", "cabinet", "drawer")),
        _seg("island", np.pi, (3.2, -1.95), "open", "open", "run", _ISLAND_KINDS, wall=False)),
    "G_shaped": (
        _seg("main", 0, (2.2, -0.65), "corner", "corner", "peninsula", ("cabinet", "drawer")),
        _seg("left", HALF_PI, (0.65, -2.2), "open", "corner",
             kinds=("stove", "microwave", "coffee_machine", "cabinet", "drawer")),
        _seg("right", -HALF_PI, (3.75, -1.8), "corner", "corner", kinds=("sink", "cabinet", "drawer"))),
}


def fixture_kind(cls: str) -> str:
    return CLASS_KIND.get(cls, cls)


def segments_for(kind: str) -> list[tuple[str, Segment]]:
    """Every (family, segment) whose blueprint puts a fixture of ``kind`` on that run."""
    return [(fam, s) for fam, segs in FAMILIES.items() for s in segs if kind in s.kinds]


@dataclass
class KitchenPlan:
    """One case's kitchen around the task's run, in the task frame (x0..x1: the run's ends)."""

    family: str
    segment: Segment
    ref_x: float
    x0: float
    x1: float
    corners: dict[str, float] = field(default_factory=dict)   # side -> corner run length (out along -y)
    behind: dict | None = None     # kind, aisle, depth, xa, xb
    wall_cabinets: dict[str, bool] = field(default_factory=dict)
    island_depth: float | None = None   # the task run is an island this deep (its far half: a plain counter)
    span: tuple[float, float] = (0.0, 0.0)   # the working span the plan was drawn around

    def frame(self) -> TaskFrame:
        """The task frame in the world: the reference fixture at the segment's anchor."""
        yaw = self.segment.yaw
        c, s = np.cos(yaw), np.sin(yaw)
        ax, ay = self.segment.anchor
        return TaskFrame((ax - c * self.ref_x, ay - s * self.ref_x, 0.0), yaw)

    def record(self) -> dict:
        return {"family": self.family, "segment": self.segment.name, "x0": self.x0, "x1": self.x1,
                "left": self.segment.left, "right": self.segment.right, "corners": dict(self.corners),
                "behind": None if self.behind is None else dict(self.behind), "island_depth": self.island_depth,
                "span": list(self.span)}


def _uniform(rng: np.random.Generator, lo_hi) -> float:
    return float(rng.uniform(*lo_hi))


def _end(rng, kind: str, need: float) -> float:
    """Distance from the span's edge out to a run end of ``kind`` (a corner: to its front face)."""
    clear = CLEAR if kind == "corner" else END_CLEAR
    return clear + need + float(rng.uniform(0.0, END_SLACK))


def draw_plan(rng: np.random.Generator, kind: str, ref_x: float, span: tuple[float, float],
              depth: float) -> KitchenPlan:
    """A family and segment for a fixture of ``kind`` (uniform over families, then segments), and
    the kitchen around the working ``span`` (task-frame x interval that must stay free)."""
    options = segments_for(kind) or segments_for("drawer")
    families = sorted({f for f, _ in options})
    family = families[int(rng.integers(len(families)))]
    segs = [s for f, s in options if f == family]
    seg = segs[int(rng.integers(len(segs)))]
    lo, hi = span
    plan = KitchenPlan(family, seg, float(ref_x), lo, hi, span=(float(lo), float(hi)))
    behind = _draw_behind(rng, seg, ref_x)
    if seg.name == "island":
        need = hi - lo + 2 * END_CLEAR
        length = max(_uniform(rng, ISLAND_LENGTH), need)
        plan.x0 = lo - END_CLEAR - float(rng.uniform(0.0, length - need))
        plan.x1 = plan.x0 + length
        plan.island_depth = max(_uniform(rng, ISLAND_DEPTH), depth)
    else:
        for side, end in (("left", seg.left), ("right", seg.right)):
            sign = -1.0 if side == "left" else 1.0
            edge = lo if side == "left" else hi
            need = 0.0
            if end == "corner" and behind is not None and behind["kind"] == "island":
                island_edge = behind["xa"] if side == "left" else behind["xb"]
                need = max(0.0, sign * (island_edge - edge) + ISLAND_END_GAP)
            out = _end(rng, end, need)
            if end == "corner":
                plan.corners[side] = _uniform(rng, CORNER_RUN_LENGTH)
                out += RUN_DEPTH
            if side == "left":
                plan.x0 = edge - out
            else:
                plan.x1 = edge + out
    if behind is not None and behind["kind"] in ("run", "peninsula"):
        _fit_behind(rng, plan, behind)
    plan.behind = behind
    for part in ("run", "left", "right", "behind"):
        plan.wall_cabinets[part] = bool(rng.random() < WALL_CAB_P)
    plan.wall_cabinets["run"] &= seg.wall
    return plan


def _draw_behind(rng, seg: Segment, ref_x: float) -> dict | None:
    if seg.behind == "none":
        return None
    if seg.behind == "island":
        length = _uniform(rng, ISLAND_LENGTH)
        c = ref_x + float(rng.uniform(-0.4, 0.4))
        return {"kind": "island", "aisle": _uniform(rng, ISLAND_AISLE), "depth": _uniform(rng, ISLAND_DEPTH),
                "xa": c - length / 2, "xb": c + length / 2}
    if seg.behind == "peninsula":
        return {"kind": "peninsula", "aisle": _uniform(rng, PENINSULA_AISLE), "depth": RUN_DEPTH,
                "length": _uniform(rng, PENINSULA_LENGTH)}
    aisle = GALLEY_AISLE if seg.wall else ISLAND_AISLE   # a galley's other run / the run an island faces
    return {"kind": "run", "aisle": _uniform(rng, aisle), "depth": RUN_DEPTH}


def _fit_behind(rng, plan: KitchenPlan, behind: dict) -> None:
    """The facing run spans the task run (and a little more); a peninsula hangs off the right corner."""
    if behind["kind"] == "run":   # an island faces a longer wall run; a galley's runs end at the same walls
        ext = 0.0 if plan.segment.wall else 0.6
        behind["xa"], behind["xb"] = plan.x0 - ext, plan.x1 + ext
        return
    face = plan.x1 - RUN_DEPTH
    behind["xa"], behind["xb"] = face - behind.pop("length"), face
    if "right" in plan.corners:   # the right corner run reaches out to the peninsula
        plan.corners["right"] = behind["aisle"] + RUN_DEPTH


# ---------------------------------------------------------------------------- geometry
def _box_body(name: str, xa, xb, ya, yb, za, zb, rgba: str, part: str = "body") -> ET.Element:
    """A fixture body holding one axis-aligned box (task frame) named ``{name}_{part}``."""
    body = ET.Element("body", name=name, pos=_fmt([(xa + xb) / 2, (ya + yb) / 2, 0.0]))
    box(body, f"{name}_{part}", [0, 0, (za + zb) / 2], [(xb - xa) / 2, (yb - ya) / 2, (zb - za) / 2], rgba)
    return body


def _counter(name: str, xa, xb, ya, yb, top_z: float) -> ET.Element:
    """A plain counter: cabinet block up to the slab, and the worktop slab (two boxes)."""
    body = _box_body(name, xa, xb, ya, yb, 0.0, top_z - SLAB, PANEL)
    box(body, f"{name}_slab", [0, 0, top_z - SLAB / 2], [(xb - xa) / 2, (yb - ya) / 2, SLAB / 2], STONE)
    return body


def _wall(name, xa, xb, ya, yb, top: float = WALL_HEIGHT) -> ET.Element:
    return _box_body(name, xa, xb, ya, yb, 0.0, top, "0.92 0.91 0.88 1")


def _wall_cab(name, xa, xb, ya, yb) -> ET.Element:
    return _box_body(name, xa, xb, ya, yb, *WALL_CAB_Z, PANEL)


def corner_elements(plan: KitchenPlan, depth: float, top_z: float) -> list[tuple[ET.Element, str]]:
    """The corner runs (counter, side wall, wall cabinets) and side walls at the run's ends."""
    out = []
    for side, end in (("left", plan.segment.left), ("right", plan.segment.right)):
        xw = plan.x0 if side == "left" else plan.x1
        sign = -1.0 if side == "left" else 1.0
        if end == "corner":
            length = plan.corners[side]
            inner = xw - sign * RUN_DEPTH
            out.append((_counter(f"corner_{side}", min(xw, inner), max(xw, inner), -length, 0.0, top_z), "counter"))
            if plan.wall_cabinets[side]:
                cab = xw - sign * WALL_CAB_DEPTH
                out.append((_wall_cab(f"wall_cab_{side}", min(xw, cab), max(xw, cab), -length, 0.0), "cabinet"))
            far = -length - 0.3
        elif end == "wall":
            far = -ROOM_DEPTH
        else:
            continue
        out.append((_wall(f"wall_{side}", min(xw, xw + sign * WALL_T), max(xw, xw + sign * WALL_T), far,
                          depth + WALL_T), "wall"))
    return out


def behind_elements(plan: KitchenPlan, top_z: float) -> list[tuple[ET.Element, str]]:
    """What faces the run across the aisle: an island, a facing run (with its wall) or a peninsula."""
    b = plan.behind
    if b is None:
        return []
    near = -b["aisle"]
    far = near - b["depth"]
    out = [(_counter(f"{b['kind']}_behind", b["xa"], b["xb"], far, near, top_z), "counter")]
    if b["kind"] == "run":
        out.append((_wall("wall_behind", b["xa"], b["xb"], far - WALL_T, far), "wall"))
        if plan.wall_cabinets["behind"]:
            out.append((_wall_cab("wall_cab_behind", b["xa"], b["xb"], far, far + WALL_CAB_DEPTH), "cabinet"))
    return out


def run_elements(plan: KitchenPlan, depth: float, top_z: float, wall_top: float | None) -> list[tuple[ET.Element, str]]:
    """The task run's back wall (up to ``wall_top``; None: no wall) and wall cabinets clear of the
    working span, or an island's far half."""
    out = []
    if plan.island_depth is not None and plan.island_depth > depth + 0.05:
        out.append((_counter("island_back", plan.x0, plan.x1, depth, plan.island_depth, top_z), "counter"))
    if wall_top is None:
        return out
    out.append((_wall("wall", plan.x0, plan.x1, depth, depth + WALL_T, wall_top), "wall"))
    if plan.wall_cabinets["run"]:
        lo, hi = plan.span[0] - 0.3, plan.span[1] + 0.3
        for name, xa, xb in (("wall_cab_run_left", plan.x0, lo), ("wall_cab_run_right", hi, plan.x1)):
            if xb - xa >= MIN_PIECE:
                out.append((_wall_cab(name, xa, xb, depth - WALL_CAB_DEPTH, depth), "cabinet"))
    return out
