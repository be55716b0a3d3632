"""A parametric countertop microwave built from MJCF primitives.

Local frame as in :mod:`clo.sim.fixtures`: x runs along the counter, the front face lies at
y = 0 and faces -y (towards the robot), z is up; z = 0 is the bottom of the microwave (put the
body at counter height). The box has a cavity on the hinge side and a control panel on the other
side. Names follow RoboCasa: the door hinge is ``{name}_microjoint`` (about z, range
[-pi/2, 0], q = 0 closed, q = -pi/2 open 90 degrees towards the robot), the control panel carries
box geoms ``{name}_start_button`` and ``{name}_stop_button``, and ``{name}_tray`` is a
non-colliding region box inside the cavity (RoboCasa's ``tray`` region). The start button
sits above the stop button on the panel, both protruding from the front face. Sites (group 5):
``{name}_handle_site`` (the point a gripper pulls the door by), ``{name}_hinge_site`` (on the
hinge axis). Every geom is named ``{name}_{part}``.

Handles (``handle``), each with a real gap for the Panda's fingers:

- ``bar``: ``{name}_door_handle``, a horizontal bar on two posts across the lower door front; a
  downward-pointing gripper hooks its closed fingertips into the slot behind it;
- ``knob``: ``{name}_door_handle``, a disc on a neck near the door's free edge, standing far
  enough off the door that open fingers straddle the neck and pinch it;
- ``recess``: a flush pull, a pocket cut down from the top edge of a thicker door near its free
  edge; the door's front skin before it is the lip (``{name}_door_handle``), so closed fingertips
  that drop into the pocket from above hook it.

RoboCasa's microwaves are left-hinged (the joint value is negated "as micro joints are left door
hinges"); ``hinge="right"`` mirrors the fixture (axis -z, so the range stays [-pi/2, 0]).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from clo.sim.fixtures import _fmt, box, capsule

BODY_WHITE = "0.90 0.90 0.88 1"
BODY_BLACK = "0.12 0.12 0.13 1"
BODY_STEEL = "0.62 0.63 0.65 1"
DOOR_GLASS = "0.08 0.09 0.10 1"
INTERIOR = "0.80 0.80 0.76 1"
START_GREEN = "0.15 0.65 0.25 1"
STOP_RED = "0.80 0.15 0.12 1"
HANDLE = "0.70 0.71 0.73 1"
DOOR_GAP = 0.003
HANDLE_TYPES = ("bar", "recess", "knob")
EDGE_INSET = 0.05       # knob axis / recess centre from the door's free edge
KNOB_NECK = (0.008, 0.055)   # neck radius, length (the fingers straddle it)
KNOB_DISC = (0.022, 0.008)   # disc radius, half thickness
RECESS = dict(half_width=0.032, drop=0.05, skin=0.010, back=0.006, depth=0.030)  # pocket in the top edge


@dataclass(frozen=True)
class MicrowaveSpec:
    """Sizes in metres; ``x, y, z`` place the local frame (front-face centre bottom) in the world."""

    name: str = "microwave"
    x: float = 0.0
    y: float = 0.10           # front face (local y = 0) in world y
    z: float = 0.93           # bottom of the microwave (counter top)
    width: float = 0.54
    depth: float = 0.38
    height: float = 0.30
    wall: float = 0.015
    panel_width: float = 0.13
    hinge: str = "left"       # left | right (RoboCasa: left)
    door_thickness: float = 0.02
    handle_offset: float = 0.075  # bar centre in front of the door's front face
    handle_height: float = 0.35   # bar height as a fraction of the microwave height
    handle_radius: float = 0.009
    handle: str = "bar"           # bar | recess | knob (HANDLE_TYPES)
    button_half: tuple = (0.035, 0.011, 0.016)  # half sizes (x, protrusion / 2, z)
    damping: float = 1.0
    rgba: str = BODY_WHITE
    door_rgba: str = DOOR_GLASS

    # ------------------------------------------------------------ derived geometry
    @property
    def sign(self) -> float:
        """+1 for a left hinge (door free edge towards +x), -1 for a right hinge."""
        if self.hinge not in ("left", "right"):
            raise ValueError(f"hinge must be 'left' or 'right', not {self.hinge!r}")
        return 1.0 if self.hinge == "left" else -1.0

    @property
    def door_width(self) -> float:
        return self.width - self.panel_width

    @property
    def door_depth(self) -> float:
        """Door thickness: a recessed pull needs room for its pocket behind the front skin."""
        if self.handle not in HANDLE_TYPES:
            raise ValueError(f"handle must be one of {HANDLE_TYPES}, not {self.handle!r}")
        if self.handle == "recess":
            return max(self.door_thickness, RECESS["back"] + RECESS["depth"] + RECESS["skin"])
        return self.door_thickness

    @property
    def hook(self) -> tuple[float, float, float]:
        """The handle site in door terms: (distance from the hinge axis along the door, distance in
        front of the door's back face, height above the microwave's bottom): on the bar, in the
        middle of the knob's neck, in the recess's pocket just above its floor."""
        dt = self.door_depth
        if self.handle == "bar":
            return self.hook_radius, dt + self.handle_offset, self.handle_height * self.height
        if self.handle == "knob":
            return self.door_width - EDGE_INSET, dt + KNOB_NECK[1] / 2, 0.5 * self.height
        r = RECESS
        return self.door_width - EDGE_INSET, r["back"] + r["depth"] / 2, self.height - 0.003 - r["drop"] + 0.012

    @property
    def hinge_x(self) -> float:
        """Local x of the hinge axis (the outer edge of the cavity side)."""
        return -self.sign * self.width / 2

    @property
    def panel_x(self) -> float:
        """Local x of the control panel's centre."""
        return self.sign * (self.width / 2 - self.panel_width / 2)

    @property
    def handle_span(self) -> tuple[float, float]:
        """Distances from the hinge axis of the bar's two ends."""
        return 0.10, min(0.30, self.door_width - 0.08)

    @property
    def hook_radius(self) -> float:
        """Distance from the hinge of the handle site (where the expert hooks the bar)."""
        r0, r1 = self.handle_span
        return (r0 + r1) / 2

    @property
    def slot_offset(self) -> float:
        """Distance in front of the door face of the middle of the bar-door slot."""
        return (self.handle_offset - self.handle_radius) / 2

    @property
    def joint_name(self) -> str:
        return f"{self.name}_microjoint"

    @property
    def door_body(self) -> str:
        return f"{self.name}_door"

    @property
    def start_button(self) -> str:
        return f"{self.name}_start_button"

    @property
    def stop_button(self) -> str:
        return f"{self.name}_stop_button"

    @property
    def tray(self) -> str:
        return f"{self.name}_tray"

    @property
    def handle_site(self) -> str:
        return f"{self.name}_handle_site"

    @property
    def hinge_site(self) -> str:
        return f"{self.name}_hinge_site"

    @property
    def cavity(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half size) of the inner cavity in the local frame."""
        w, s = self.wall, self.sign
        x_out = -s * (self.width / 2 - w)              # inner face of the hinge-side wall
        x_in = s * (self.width / 2 - self.panel_width)  # face of the panel block
        lo, hi = min(x_out, x_in), max(x_out, x_in)
        centre = np.array([(lo + hi) / 2, (self.depth - w) / 2, self.height / 2])
        half = np.array([(hi - lo) / 2, (self.depth - w) / 2, self.height / 2 - w])
        return centre, half

    @property
    def tray_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half size) of the tray region in the local frame: the lower cavity."""
        c, h = self.cavity
        hz = min(0.08, h[2])
        return (np.array([c[0], c[1] + 0.01, self.wall + hz]),
                np.array([h[0] - 0.02, h[1] - 0.03, hz]))

    def world(self, local) -> np.ndarray:
        return np.asarray(local, dtype=float) + np.array([self.x, self.y, self.z])

    @property
    def button_size(self) -> tuple[float, float, float]:
        """Button half sizes: a button stands at least as far out as the door's front face (a
        thicker door would otherwise keep the pressing hand off it)."""
        bx, by, bz = self.button_half
        return bx, max(by, (self.door_depth + 0.002) / 2), bz

    def button_local(self, which: str) -> np.ndarray:
        bx, by, bz = self.button_size
        zc = {"start": 0.74, "stop": 0.50}[which] * self.height
        return np.array([self.panel_x, -by, zc])


def microwave(spec: MicrowaveSpec) -> ET.Element:
    s, w, sg = spec, spec.wall, spec.sign
    body = ET.Element("body", name=s.name, pos=_fmt([s.x, s.y, s.z]))
    hw, hd, hh = s.width / 2, s.depth / 2, s.height / 2
    # Shell: bottom, top, back, hinge-side wall, and a solid control-panel block on the other side.
    box(body, f"{s.name}_bottom", [0, hd, w / 2], [hw, hd, w / 2], s.rgba)
    box(body, f"{s.name}_top", [0, hd, s.height - w / 2], [hw, hd, w / 2], s.rgba)
    box(body, f"{s.name}_back", [0, s.depth - w / 2, hh], [hw, w / 2, hh - w], s.rgba)
    box(body, f"{s.name}_side_wall", [-sg * (hw - w / 2), hd, hh], [w / 2, hd, hh - w], s.rgba)
    box(body, f"{s.name}_panel", [s.panel_x, hd, hh], [s.panel_width / 2, hd, hh - w], s.rgba)
    # Cavity interior lining (thin, visual colour only) and a turntable the food sits on.
    c, ch = s.cavity
    box(body, f"{s.name}_floor", [c[0], c[1], w + 0.002], [ch[0], ch[1], 0.002], INTERIOR)
    radius = min(ch[0], ch[1]) - 0.015
    ET.SubElement(body, "geom", name=f"{s.name}_turntable", type="cylinder",
                  pos=_fmt([c[0], c[1], w + 0.006]), size=_fmt([radius, 0.002]),
                  rgba="0.75 0.80 0.82 1", group="1")
    # Control panel: a display and the two buttons, protruding from the front face.
    box(body, f"{s.name}_display", [s.panel_x, -0.002, s.height - w - 0.02],
        [s.panel_width / 2 - 0.02, 0.002, 0.013], "0.05 0.15 0.10 1", contype="0", conaffinity="0")
    bh = s.button_size
    box(body, s.start_button, s.button_local("start"), bh, START_GREEN)
    box(body, s.stop_button, s.button_local("stop"), bh, STOP_RED)
    # The tray region: a non-colliding, invisible box in the lower cavity.
    tc, th = s.tray_box
    box(body, s.tray, tc, th, "0 1 0 0", contype="0", conaffinity="0").set("group", "5")

    _door(body, s)
    ET.SubElement(body, "site", name=s.hinge_site, pos=_fmt([s.hinge_x, -DOOR_GAP, 0.80 * s.height]),
                  size="0.01", rgba="1 0 0 0", group="5")
    return body


def _door(body: ET.Element, s: MicrowaveSpec) -> None:
    """The door: hinge on the outer edge of the cavity side, door in front of the face (y < 0)."""
    sg, dw, dt, hh = s.sign, s.door_width, s.door_depth, s.height / 2
    # The door's back face stands DOOR_GAP in front of the shell: the door body's parent is static,
    # so MuJoCo's parent filter does not apply and touching faces would rub.
    door = ET.SubElement(body, "body", name=s.door_body, pos=_fmt([s.hinge_x, -DOOR_GAP, 0.0]))
    ET.SubElement(door, "inertial", pos=_fmt([sg * dw / 2, -dt / 2, hh]), mass="1.0",
                  diaginertia="0.02 0.02 0.01")
    ET.SubElement(door, "joint", name=s.joint_name, type="hinge", axis=_fmt([0, 0, sg]),
                  range=_fmt([-np.pi / 2, 0.0]), limited="true", damping=_fmt(s.damping),
                  armature="0.01", frictionloss="0.02")
    if s.handle == "recess":
        _recess_panel(door, s)
    else:
        box(door, f"{s.name}_door_panel", [sg * dw / 2, -dt / 2, hh], [dw / 2 - 0.002, dt / 2, hh - 0.003],
            s.rgba)
    box(door, f"{s.name}_door_window", [sg * (dw / 2 - 0.02), -dt - 0.001, hh],
        [dw / 2 - 0.06, 0.001, hh - 0.05], s.door_rgba, contype="0", conaffinity="0")
    {"bar": _bar, "knob": _knob, "recess": lambda door, s: None}[s.handle](door, s)
    r, out, z = s.hook
    ET.SubElement(door, "site", name=s.handle_site, pos=_fmt([sg * r, -out, z]), size="0.01",
                  rgba="0 1 0 0", group="5")


def _bar(door: ET.Element, s: MicrowaveSpec) -> None:
    """A horizontal bar across the lower door front, standing off on two posts; the closed
    fingertips hook into the slot between the bar and the door from above."""
    sg, dt = s.sign, s.door_depth
    hy = -dt - s.handle_offset
    hz = s.handle_height * s.height
    r0, r1 = s.handle_span
    capsule(door, f"{s.name}_door_handle", [sg * r0, hy, hz], [sg * r1, hy, hz], s.handle_radius, HANDLE)
    for part, r in (("inner", r0 + 0.01), ("outer", r1 - 0.01)):
        capsule(door, f"{s.name}_handle_post_{part}", [sg * r, -dt, hz], [sg * r, hy, hz], 0.007, HANDLE)


def _knob(door: ET.Element, s: MicrowaveSpec) -> None:
    """A disc on a neck near the free edge, its axis normal to the door."""
    x, dt, z = s.sign * (s.door_width - EDGE_INSET), s.door_depth, 0.5 * s.height
    (nr, nl), (kr, kt) = KNOB_NECK, KNOB_DISC
    ET.SubElement(door, "geom", name=f"{s.name}_handle_neck", type="cylinder",
                  fromto=_fmt([x, -dt + 0.002, z, x, -dt - nl, z]), size=_fmt(nr), rgba=HANDLE, group="1")
    ET.SubElement(door, "geom", name=f"{s.name}_door_handle", type="cylinder",
                  fromto=_fmt([x, -dt - nl, z, x, -dt - nl - 2 * kt, z]), size=_fmt(kr), rgba=HANDLE,
                  group="1")


def _recess_panel(door: ET.Element, s: MicrowaveSpec) -> None:
    """The door slab of a recessed pull: full-depth columns beside and below a pocket cut down
    from the door's top edge; in front of the pocket the door's front skin is the lip
    (``{name}_door_handle``), behind it a thin back wall."""
    r, sg, dw, dt = RECESS, s.sign, s.door_width, s.door_depth
    xc, hw = dw - EDGE_INSET, r["half_width"]
    top = s.height - 0.003
    z0 = top - r["drop"]                       # the pocket's floor

    def part(name, u0, u1, z_lo, z_hi, y0, y1):
        box(door, f"{s.name}_{name}", [sg * (u0 + u1) / 2, -(y0 + y1) / 2, (z_lo + z_hi) / 2],
            [(u1 - u0) / 2, (y1 - y0) / 2, (z_hi - z_lo) / 2], s.rgba)

    part("door_panel", 0.002, xc - hw, 0.003, top, 0.0, dt)
    part("door_free_side", xc + hw, dw - 0.002, 0.003, top, 0.0, dt)
    part("door_below_pocket", xc - hw, xc + hw, 0.003, z0, 0.0, dt)
    part("door_pocket_back", xc - hw, xc + hw, z0, top, 0.0, r["back"])
    part("door_handle", xc - hw, xc + hw, z0, top, dt - r["skin"], dt)
