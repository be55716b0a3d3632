"""A parametric cooktop built into the counter, from MJCF primitives.

Local frame as in :mod:`clo.sim.fixtures`: x runs along the counter, the front face lies at
y = 0 and faces -y (towards the robot), z is up; the body is placed at ``(spec.x, 0, 0)``. The
fixture is a base cabinet of ``width`` with a dark glass cooktop slab on top (its surface at
``spec.top_z``, flush with the neighbouring worktop) carrying 4, 5 or 6 burners
(``spec.burners``, :data:`BURNER_SETS`), and one control knob per burner, in a row either on the
cabinet's front face just below the slab (``knob_panel="front"``) or on a strip at the front of
the slab (``knob_panel="top"``). Names follow RoboCasa's stove (prefixed with the instance name,
every geom ``{name}_{part}``):

- ``{name}_knob_{loc}_joint``: hinge about the knob's own axis, which points out of the front
  face (axis (0, -1, 0)) or up out of the slab (axis (0, 0, 1)); unlimited (RoboCasa's knobs
  turn past pi; the "on" test is on ``q mod 2pi``); damping and friction loss keep a knob where
  it was turned. q = 0 is off, with the knob's lever fin pointing straight up (front knobs) or
  away from the robot (top knobs).
- ``{name}_burner_on_{loc}``: the flame site (a flat cylinder over the burner), drawn with alpha
  0 when the knob is off; tasks set its alpha from the knob angle after every control step
  (:func:`flame_alpha`).
- ``{name}_burner_{loc}_place_site``: the centre of the burner on the cooktop surface (where
  cookware is placed).

``loc`` is one of RoboCasa's stove locations (:data:`BURNER_LOCS` and ``center``). The knob row,
left to right, is :func:`knob_order`: the two knobs of a burner column sit side by side, the
front burner's knob on the inner side, a centre burner's knob in the middle. Each knob is a
short cylinder on a shaft with a radial lever fin; the fingers can pinch the fin or the cap, or
push the fin sideways to twist the knob.

Deviations from RoboCasa: RoboCasa's stoves and cooktops are meshes of many models; these are
boxes and cylinders, and the flames are sites whose alpha is 0 or 0.8 (RoboCasa scales the flame
with the knob angle).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from clo.sim.fixtures import PANEL, _fmt, box

BURNER_LOCS = ("front_left", "front_center", "front_right", "rear_left", "rear_center", "rear_right")
# The knob row left to right: left column (rear, front), the middle, right column (front, rear).
KNOB_ROW = ("rear_left", "front_left", "rear_center", "center", "front_center", "front_right", "rear_right")
# Burner sets by count (RoboCasa's stove locations include "center" for five-burner models).
BURNER_SETS = {
    4: ("front_left", "front_right", "rear_left", "rear_right"),
    5: ("front_left", "front_right", "rear_left", "rear_right", "center"),
    6: BURNER_LOCS,
}
KNOB_PANELS = ("front", "top")
GLASS = "0.07 0.07 0.08 1"
BURNER_RING = "0.30 0.30 0.32 1"
KNOB_RGBA = "0.82 0.82 0.84 1"
FIN_RGBA = "0.20 0.20 0.22 1"
FLAME = "1.0 0.35 0.05"
ON_MIN = 0.35  # RoboCasa: a knob is on when 0.35 <= abs(q mod 2pi) <= 2pi - 0.35


def knob_on(q: float, th: float = ON_MIN) -> bool:
    """RoboCasa's Stove knob test: ``0.35 <= abs(q mod 2pi) <= 2pi - 0.35``."""
    qm = abs(float(q) % (2 * np.pi))
    return bool(th <= qm <= 2 * np.pi - th)


def flame_alpha(q: float) -> float:
    """Alpha of a burner's flame site for its knob angle (0 when off)."""
    return 0.8 if knob_on(q) else 0.0


def knob_order(burners) -> tuple[str, ...]:
    """The knob row left to right for a burner set (:data:`KNOB_ROW`)."""
    return tuple(loc for loc in KNOB_ROW if loc in burners)


def loc_words(loc: str) -> str:
    """``front_left`` -> ``front left`` (the instruction's wording)."""
    return loc.replace("_", " ")


@dataclass(frozen=True)
class StoveSpec:
    """Sizes in metres; heights above the floor."""

    name: str = "stove"
    x: float = 0.0
    width: float = 0.80
    depth: float = 0.60
    height: float = 0.90           # cabinet top (under the cooktop slab)
    top_thickness: float = 0.03
    knob_z: float = 0.845          # knob axis height
    knob_pitch: float = 0.095      # spacing of the knobs along x
    knob_radius: float = 0.020
    knob_length: float = 0.024     # knob cylinder length along the axis
    shaft_length: float = 0.022    # from the front face to the knob's back
    fin_half: tuple = (0.005, 0.011, 0.0175)  # fin half sizes (x, along the axis, radial)
    burner_x: float = 0.26         # left/right burner column offset from the centre
    burner_front_y: float = 0.18
    burner_rear_y: float = 0.42
    burner_radius: float = 0.085
    friction: float = 0.03         # knob friction loss (N m): it stays where it is turned
    damping: float = 0.02
    rgba: str = PANEL
    burners: tuple = BURNER_LOCS   # the burner locations present (a value of BURNER_SETS)
    knob_panel: str = "front"      # one of KNOB_PANELS
    knob_top_y: float = 0.055      # top knobs: the knob row's distance behind the front edge

    @property
    def top_z(self) -> float:
        return self.height + self.top_thickness

    @property
    def knob_order(self) -> tuple[str, ...]:
        return knob_order(self.burners)

    @property
    def knob_axis(self) -> np.ndarray:
        return np.array([0.0, 0.0, 1.0]) if self.knob_panel == "top" else np.array([0.0, -1.0, 0.0])

    def joint_name(self, loc: str) -> str:
        return f"{self.name}_knob_{loc}_joint"

    def knob_body(self, loc: str) -> str:
        return f"{self.name}_knob_{loc}"

    def flame_site(self, loc: str) -> str:
        return f"{self.name}_burner_on_{loc}"

    def place_site(self, loc: str) -> str:
        return f"{self.name}_burner_{loc}_place_site"

    def knob_site(self, loc: str) -> str:
        """A fixed site (on the stove body) at the knob's centre, on its axis."""
        return f"{self.name}_knob_{loc}_site"

    def knob_local(self, loc: str) -> np.ndarray:
        """Knob centre (on its axis, mid-cylinder) in the fixture frame."""
        order = self.knob_order
        x = (order.index(loc) - (len(order) - 1) / 2) * self.knob_pitch
        out = self.shaft_length + self.knob_length / 2
        if self.knob_panel == "top":
            return np.array([x, self.knob_top_y, self.top_z + out])
        return np.array([x, -out, self.knob_z])

    def burner_local(self, loc: str) -> np.ndarray:
        if loc == "center":
            return np.array([0.0, (self.burner_front_y + self.burner_rear_y) / 2, self.top_z])
        row, col = loc.split("_")
        x = {"left": -self.burner_x, "center": 0.0, "right": self.burner_x}[col]
        y = self.burner_front_y if row == "front" else self.burner_rear_y
        return np.array([x, y, self.top_z])

    @property
    def fin_tip_radius(self) -> float:
        return self.knob_radius * 0.3 + 2 * self.fin_half[2]


def stove(spec: StoveSpec) -> ET.Element:
    s = spec
    body = ET.Element("body", name=s.name, pos=_fmt([s.x, 0.0, 0.0]))
    hw, hd = s.width / 2, s.depth / 2
    box(body, f"{s.name}_cabinet", [0, hd, s.height / 2], [hw, hd, s.height / 2], s.rgba)
    t = s.top_thickness
    # The glass slab, flush with the cabinet front (no overhang over the knobs).
    box(body, f"{s.name}_cooktop", [0, hd, s.height + t / 2], [hw, hd, t / 2], GLASS)
    for loc in s.burners:
        c = s.burner_local(loc)
        ET.SubElement(body, "geom", name=f"{s.name}_burner_{loc}", type="cylinder",
                      pos=_fmt(c + [0, 0, 0.001]), size=_fmt([s.burner_radius, 0.001]), rgba=BURNER_RING,
                      group="1", contype="0", conaffinity="0")
        ET.SubElement(body, "site", name=s.flame_site(loc), type="cylinder", pos=_fmt(c + [0, 0, 0.004]),
                      size=_fmt([s.burner_radius * 0.8, 0.003]), rgba=FLAME + " 0", group="1")
        ET.SubElement(body, "site", name=s.place_site(loc), pos=_fmt(c), size="0.01", rgba="0 1 0 0",
                      group="5")
    for loc in s.burners:
        _knob(body, s, loc)
    return body


def _knob(body: ET.Element, s: StoveSpec, loc: str) -> None:
    """Shaft + cylinder on a hinge about the knob axis, with a radial lever fin. Built along -y
    (front knobs) and turned -90 deg about x for top knobs (-y onto +z; the fin then points at +y)."""
    c = s.knob_local(loc)
    top = s.knob_panel == "top"
    knob = ET.SubElement(body, "body", name=s.knob_body(loc), pos=_fmt(c),
                         **({"quat": "0.707107 -0.707107 0 0"} if top else {}))
    ET.SubElement(knob, "inertial", pos="0 0 0", mass="0.05", diaginertia="2e-5 2e-5 2e-5")
    ET.SubElement(knob, "joint", name=s.joint_name(loc), type="hinge", axis="0 -1 0", limited="false",
                  damping=_fmt(s.damping), frictionloss=_fmt(s.friction), armature="0.0005")
    quat_y = "0.707107 0.707107 0 0"  # cylinder axis (local z) -> along y
    shaft_c = s.knob_length / 2 + s.shaft_length / 2
    ET.SubElement(knob, "geom", name=f"{s.name}_knob_{loc}_shaft", type="cylinder",
                  pos=_fmt([0, shaft_c - 0.001, 0]), quat=quat_y, size=_fmt([0.007, s.shaft_length / 2 - 0.001]),
                  rgba=KNOB_RGBA, group="1", contype="0", conaffinity="0")
    ET.SubElement(knob, "geom", name=f"{s.name}_knob_{loc}_cap", type="cylinder", pos="0 0 0", quat=quat_y,
                  size=_fmt([s.knob_radius, s.knob_length / 2]), rgba=KNOB_RGBA, group="1")
    fx, fy, fr = s.fin_half
    box(knob, f"{s.name}_knob_{loc}_fin", [0, -0.002, s.knob_radius * 0.3 + fr], [fx, fy, fr], FIN_RGBA)
    ET.SubElement(knob, "site", name=f"{s.name}_knob_{loc}_fin_site",
                  pos=_fmt([0, -0.002, s.fin_tip_radius]), size="0.005", rgba="1 0 0 0", group="5")
    ET.SubElement(body, "site", name=s.knob_site(loc), pos=_fmt(c), size="0.005", rgba="0 0 1 0", group="5")
