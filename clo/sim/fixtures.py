"""Procedural kitchen fixtures built from MJCF primitives.

Each builder returns an MJCF ``<body>`` element in the fixture's local frame: x runs along the
counter, the front face lies at y = 0 and faces -y (towards the robot), z is up. Geoms are named
``{instance}_{part}`` so GT-Geom labels can name the part (for example ``drawer_handle_bar``).
Names of joints follow RoboCasa (``{instance}_slidejoint`` for drawers).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from clo.sim import handles
from clo.sim.primitives import PANEL, STEEL, STONE, WOOD, _fmt, box, capsule  # noqa: F401 (fixture modules import them from here)


@dataclass(frozen=True)
class DrawerCabinetSpec:
    """A base cabinet with one top drawer; heights in metres above the floor."""

    name: str
    x: float
    width: float = 0.50
    depth: float = 0.60
    height: float = 0.90
    drawer_top: float = 0.86
    drawer_height: float = 0.14
    thickness: float = 0.02
    handle_offset: float = 0.055  # bar centre distance in front of the drawer face
    handle_length: float = 0.20   # bar length; a recessed pull's block is POCKET_WIDTH wide
    handle: str = "bar"           # bar | recessed | knob (clo.sim.handles)
    rgba: str = PANEL

    def __post_init__(self):
        if self.handle not in handles.HANDLE_TYPES:
            raise ValueError(f"handle must be bar, recessed or knob, not {self.handle!r}")

    @property
    def drawer_depth(self) -> float:
        return self.depth - 0.06

    @property
    def drawer_bottom(self) -> float:
        return self.drawer_top - self.drawer_height

    @property
    def handle_z(self) -> float:
        """Height of the handle above the drawer's bottom edge (drawer-local z)."""
        return self.drawer_height * 0.6

    @property
    def hook_offset(self) -> np.ndarray:
        """From the handle site to where the fingertips (the grip site) go: behind a bar (closed
        fingers hook it), in a recessed pull's pocket (closed), round a knob's neck (open, then
        pinched)."""
        if self.handle == "bar":
            return np.array([0.0, self.handle_offset / 2 - 0.004, -0.018])
        return np.zeros(3)

    @property
    def hook_slack(self) -> float:
        """How far along the handle (x) from its middle the fingers can still hook it."""
        if self.handle == "bar":
            return self.handle_length / 2 - 0.03
        if self.handle == "recessed":
            return handles.POCKET_WIDTH / 2 - handles.POCKET_CHEEK - 0.025
        return 0.0

    @property
    def pinch(self) -> bool:
        """Whether the handle is pinched (open fingers, closed on it) rather than hooked."""
        return self.handle == "knob"

    @property
    def joint_name(self) -> str:
        return f"{self.name}_slidejoint"

    @property
    def handle_site(self) -> str:
        return f"{self.name}_handle_site"

    @property
    def interior_site(self) -> str:
        return f"{self.name}_interior_site"


def drawer_cabinet(spec: DrawerCabinetSpec) -> ET.Element:
    s, t = spec, spec.thickness
    body = ET.Element("body", name=s.name, pos=_fmt([s.x, 0.0, 0.0]))
    hw, hd, hh = s.width / 2, s.depth / 2, s.height / 2
    box(body, f"{s.name}_left_wall", [-hw + t / 2, hd, hh], [t / 2, hd, hh], s.rgba)
    box(body, f"{s.name}_right_wall", [hw - t / 2, hd, hh], [t / 2, hd, hh], s.rgba)
    box(body, f"{s.name}_back_wall", [0, s.depth - t / 2, hh], [hw, t / 2, hh], s.rgba)
    low = s.drawer_bottom - 0.01
    box(body, f"{s.name}_lower_front", [0, t / 2, low / 2], [hw, t / 2, low / 2], s.rgba)
    box(body, f"{s.name}_shelf", [0, hd, low - t / 2], [hw - t, hd - t, t / 2], s.rgba)
    top_gap = s.height - s.drawer_top
    if top_gap > 0.005:
        box(body, f"{s.name}_rail", [0, t / 2, s.drawer_top + top_gap / 2], [hw, t / 2, top_gap / 2], s.rgba)

    # The drawer: an open box on a slide joint along y (negative q pulls it out towards -y).
    dw, dd, dh = s.width - 2 * t - 0.01, s.drawer_depth, s.drawer_height - 0.01
    drawer = ET.SubElement(body, "body", name=f"{s.name}_drawer", pos=_fmt([0, 0, s.drawer_bottom]))
    ET.SubElement(drawer, "inertial", pos=_fmt([0, dd / 2, dh / 2]), mass="2.0",
                  diaginertia="0.05 0.05 0.05")
    ET.SubElement(drawer, "joint", name=spec.joint_name, type="slide", axis="0 1 0",
                  range=_fmt([-dd, 0.0]), limited="true", damping="10", armature="0.01")
    box(drawer, f"{s.name}_drawer_front", [0, -t / 2, (s.drawer_height - 0.005) / 2],
        [s.width / 2 - 0.004, t / 2, (s.drawer_height - 0.005) / 2], s.rgba)
    box(drawer, f"{s.name}_drawer_bottom", [0, dd / 2, t / 4], [dw / 2, dd / 2, t / 4], WOOD)
    box(drawer, f"{s.name}_drawer_left", [-dw / 2 + t / 4, dd / 2, dh / 2], [t / 4, dd / 2, dh / 2], WOOD)
    box(drawer, f"{s.name}_drawer_right", [dw / 2 - t / 4, dd / 2, dh / 2], [t / 4, dd / 2, dh / 2], WOOD)
    box(drawer, f"{s.name}_drawer_back", [0, dd - t / 4, dh / 2], [dw / 2, t / 4, dh / 2], WOOD)
    _drawer_handle(drawer, s)
    ET.SubElement(drawer, "site", name=spec.interior_site, pos=_fmt([0, dd / 2, t]), size="0.01",
                  rgba="0 0 1 0", group="5")
    return body


def _drawer_handle(drawer: ET.Element, s: DrawerCabinetSpec) -> None:
    """The drawer front's handle (``s.handle``) and ``handle_site``: on the bar's axis, in a
    recessed pull's pocket, at the middle of a knob's neck."""
    t, hz = s.thickness, s.handle_z
    if s.handle == "bar":
        hy, hl = -t - s.handle_offset, s.handle_length / 2
        capsule(drawer, f"{s.name}_handle_bar", [-hl, hy, hz], [hl, hy, hz], 0.009, STEEL)
        for side, x in (("left", -hl + 0.01), ("right", hl - 0.01)):
            capsule(drawer, f"{s.name}_handle_post_{side}", [x, -t, hz], [x, hy, hz], 0.007, STEEL)
        site = np.array([0.0, hy, hz])
    elif s.handle == "knob":
        site = handles.knob(drawer, s.name, 0.0, -t, hz)
    else:
        site = handles.pocket(drawer, s.name, 0.0, -t, hz + handles.POCKET_DEPTH / 2 + 0.005,
                              handles.POCKET_WIDTH, handles.POCKET_HEIGHT, STEEL)
    ET.SubElement(drawer, "site", name=s.handle_site, pos=_fmt(site), size="0.01", rgba="0 1 0 0", group="5")


def counter_block(name: str, x0: float, x1: float, depth: float = 0.60, height: float = 0.90,
                  rgba: str = PANEL) -> ET.Element:
    """A plain base cabinet between x0 and x1 (no articulation)."""
    body = ET.Element("body", name=name, pos=_fmt([(x0 + x1) / 2, 0.0, 0.0]))
    box(body, f"{name}_body", [0, depth / 2, height / 2], [(x1 - x0) / 2, depth / 2, height / 2], rgba)
    return body


def counter_top(name: str, x0: float, x1: float, depth: float = 0.62, z: float = 0.90,
                thickness: float = 0.03, rgba: str = STONE) -> ET.Element:
    """The worktop slab over a run of base cabinets; its top surface is at z + thickness."""
    body = ET.Element("body", name=name, pos=_fmt([(x0 + x1) / 2, 0.0, 0.0]))
    box(body, f"{name}_slab", [0, depth / 2 - 0.02, z + thickness / 2], [(x1 - x0) / 2, depth / 2, thickness / 2], rgba)
    return body
