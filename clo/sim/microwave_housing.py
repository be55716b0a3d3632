"""A tall cabinet stack with a built-in microwave (RoboCasa's ``wall_stack``: a base unit, a
``housing_cabinet`` around the microwave, a hinge cabinet on top), from MJCF primitives.

Frame as in :mod:`clo.sim.fixtures`: x along the counter run, the stack's front face at y = 0
facing -y, z up from the floor. The microwave (:mod:`clo.sim.microwave`, built separately) stands
in the housing's opening with its front face flush with the stack's front, so its door swings
out in front of the stack. Everything here is static; only the microwave door moves.

RoboCasa's stacks (kitchen_layouts/*.yaml): housings 0.80 m wide, 0.60-0.80 m deep and 0.55 m
tall around a 0.75 m microwave; below it either a drawer stack (its top at about 0.9 m) or a
drawer stack (0.5 m) plus an oven housing (0.70 m), which puts the microwave at about 1.25 m.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

from clo.sim.fixtures import _fmt, box, capsule

CARCASS = "0.80 0.78 0.74 1"
OVEN_FRONT = "0.16 0.16 0.17 1"
OVEN_GLASS = "0.05 0.05 0.06 1"
STEEL = "0.65 0.66 0.68 1"
BELOW_TYPES = ("drawers", "oven")
FRONT_GAP = 0.004     # gap between adjacent door and drawer fronts
PLINTH = 0.05         # toe kick height under the base unit


@dataclass(frozen=True)
class HousingSpec:
    """``shelf_z``: top of the shelf the microwave stands on; ``opening``: the housing's inner
    height; ``inner_width``: the opening's width (the microwave's width plus a small gap)."""

    name: str = "micro_housing"
    x: float = 0.0
    width: float = 0.80
    depth: float = 0.65
    shelf_z: float = 0.92
    opening: float = 0.55
    inner_width: float = 0.76
    top_z: float = 2.20
    below: str = "drawers"    # drawers | oven
    shelf: float = 0.02
    rgba: str = CARCASS

    @property
    def side(self) -> float:
        """Thickness of each side wall of the housing."""
        return (self.width - self.inner_width) / 2


def housing(spec: HousingSpec) -> ET.Element:
    """The stack: base unit (drawers or oven) up to the shelf, housing walls, top cabinet."""
    s = spec
    if s.below not in BELOW_TYPES:
        raise ValueError(f"below must be one of {BELOW_TYPES}, not {s.below!r}")
    body = ET.Element("body", name=s.name, pos=_fmt([s.x, 0.0, 0.0]))
    hw, hd = s.width / 2, s.depth / 2
    base_top = s.shelf_z - s.shelf
    box(body, f"{s.name}_base", [0, hd, base_top / 2], [hw, hd, base_top / 2], s.rgba)
    box(body, f"{s.name}_shelf", [0, hd, s.shelf_z - s.shelf / 2], [hw, hd, s.shelf / 2], s.rgba)
    roof = s.shelf_z + s.opening
    for part, sx in (("left", -1.0), ("right", 1.0)):
        box(body, f"{s.name}_side_{part}", [sx * (hw - s.side / 2), hd, (s.shelf_z + roof) / 2],
            [s.side / 2, hd, s.opening / 2], s.rgba)
    box(body, f"{s.name}_back", [0, s.depth - 0.01, (s.shelf_z + roof) / 2], [hw - s.side, 0.01, s.opening / 2],
        s.rgba)
    box(body, f"{s.name}_upper_cabinet", [0, hd, (roof + s.top_z) / 2], [hw, hd, (s.top_z - roof) / 2], s.rgba)
    _fronts(body, s, base_top, roof)
    return body


def _fronts(body: ET.Element, s: HousingSpec, base_top: float, roof: float) -> None:
    """Visual fronts: drawer fronts or an oven door below, a cabinet door on top (static)."""
    hw = s.width / 2 - FRONT_GAP
    if s.below == "oven":
        oven_bottom = base_top - 0.70
        _drawer_fronts(body, s, PLINTH, oven_bottom, 2)
        zc, hz = (oven_bottom + base_top) / 2, (base_top - oven_bottom) / 2 - FRONT_GAP
        box(body, f"{s.name}_oven_glass_door", [0, -0.01, zc], [hw, 0.01, hz], OVEN_FRONT)
        box(body, f"{s.name}_oven_window", [0, -0.021, zc - 0.05], [hw - 0.08, 0.001, hz - 0.16], OVEN_GLASS,
            contype="0", conaffinity="0")
        hz_bar = base_top - 0.08
        capsule(body, f"{s.name}_oven_handle", [-hw + 0.08, -0.06, hz_bar], [hw - 0.08, -0.06, hz_bar], 0.01, STEEL)
    else:
        _drawer_fronts(body, s, PLINTH, base_top, 2)
    zc = (roof + s.top_z) / 2
    box(body, f"{s.name}_upper_door", [0, -0.01, zc], [hw, 0.01, (s.top_z - roof) / 2 - FRONT_GAP], s.rgba)


def _drawer_fronts(body: ET.Element, s: HousingSpec, z0: float, z1: float, n: int) -> None:
    hw, step = s.width / 2 - FRONT_GAP, (z1 - z0) / n
    for i in range(n):
        zc = z0 + (i + 0.5) * step
        box(body, f"{s.name}_drawer_{i}", [0, -0.01, zc], [hw, 0.01, step / 2 - FRONT_GAP], s.rgba)
        capsule(body, f"{s.name}_drawer_{i}_pull", [-0.12, -0.04, zc + step / 2 - 0.06],
                [0.12, -0.04, zc + step / 2 - 0.06], 0.008, STEEL)
