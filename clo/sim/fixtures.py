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

WOOD = "0.62 0.47 0.33 1"
PANEL = "0.86 0.84 0.80 1"
STEEL = "0.55 0.56 0.58 1"
STONE = "0.35 0.35 0.37 1"


def _fmt(v) -> str:
    return " ".join(f"{float(x):.6g}" for x in np.atleast_1d(v))


def box(parent: ET.Element, name: str, center, half, rgba: str, **attrib) -> ET.Element:
    return ET.SubElement(parent, "geom", name=name, type="box", pos=_fmt(center), size=_fmt(half),
                         rgba=rgba, group="1", **attrib)


def capsule(parent: ET.Element, name: str, p0, p1, radius: float, rgba: str) -> ET.Element:
    return ET.SubElement(parent, "geom", name=name, type="capsule", fromto=_fmt(np.r_[p0, p1]),
                         size=_fmt(radius), rgba=rgba, group="1")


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
    handle_length: float = 0.20
    rgba: str = PANEL

    @property
    def drawer_depth(self) -> float:
        return self.depth - 0.06

    @property
    def drawer_bottom(self) -> float:
        return self.drawer_top - self.drawer_height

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
    hz = s.drawer_height * 0.6
    hy = -t - s.handle_offset
    hl = s.handle_length / 2
    capsule(drawer, f"{s.name}_handle_bar", [-hl, hy, hz], [hl, hy, hz], 0.009, STEEL)
    for side, x in (("left", -hl + 0.01), ("right", hl - 0.01)):
        capsule(drawer, f"{s.name}_handle_post_{side}", [x, -t, hz], [x, hy, hz], 0.007, STEEL)
    ET.SubElement(drawer, "site", name=spec.handle_site, pos=_fmt([0, hy, hz]), size="0.01",
                  rgba="0 1 0 0", group="5")
    ET.SubElement(drawer, "site", name=spec.interior_site, pos=_fmt([0, dd / 2, t]), size="0.01",
                  rgba="0 0 1 0", group="5")
    return body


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
