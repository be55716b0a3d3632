"""Parametric upper (wall) cabinets built from MJCF primitives: single-door and double-door.

Local frame as in :mod:`clo.sim.fixtures`: x runs along the counter, the front face of the shell
lies at local y = 0 and faces -y (towards the robot), z is up; local z = 0 is the bottom of the
cabinet. The body is placed at ``(spec.x, spec.y, spec.z)``, so ``spec.y`` is the world y of the
front face and ``spec.z`` the world height of the cabinet's underside (it hangs above the counter,
its back against the wall).

Joint names follow RoboCasa's hinge cabinets; all hinges turn about +z, damping 2:

- single door: ``{name}_doorhinge``; hinged on the left (door free edge towards +x) the range is
  [-1.57, 0], hinged on the right [0, 1.57];
- double door: ``{name}_leftdoorhinge`` [-1.57, 0] and ``{name}_rightdoorhinge`` [0, 1.57].

q = 0 is closed; |q| = 1.57 is open 90 degrees towards the robot. Each door carries a handle
(``spec.handle``, :mod:`clo.sim.handles`) near its free edge, low on the door (as on wall
cabinets): a vertical ``bar`` standing off the door on two posts, running ``handle_overhang``
above its upper post so that a gripper pointing down can straddle and grasp its top; a
``recessed`` pull (a finger pocket open at the top); or a ``knob`` on a neck. Sites:
``{name}_{door}_handle_site`` (the grasp point, in the door body: the bar's top, the pocket, the
knob's neck) and ``{name}_{door}_hinge_site`` (on the hinge axis, in the shell), ``{door}`` being
``door`` (single) or ``leftdoor`` / ``rightdoor``.

The interior (one compartment, no intermediate shelf board) is recorded as an axis-aligned
region box (:meth:`WallCabinetSpec.shelf_region`) for ``obj_inside_of``; an invisible box site
``{name}_shelf_region`` (group 5) marks it in the model. RoboCasa counts a cabinet for these
tasks when it has a shelf surface at z 1.0-1.5 m; here that is the cabinet floor
(:data:`SHELF_Z_RANGE`, checked by the task's sampler). Every geom is named ``{name}_{part}``.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from clo.sim import handles
from clo.sim.primitives import PANEL, STEEL, _fmt, box, capsule

DOOR_GAP = 0.003        # the doors' back faces stand this far in front of the shell (no rubbing)
SEAM = 0.004            # gap between the two doors of a double-door cabinet
HINGE_RANGE = 1.57
SHELF_Z_RANGE = (1.0, 1.5)  # RoboCasa: a cabinet shelf surface (here the floor) at this height
POCKET_WIDTH = 0.08         # a door's recessed pull (along the door) ...
POCKET_HEIGHT = 0.10        # ... and its block's height
KNOB_ABOVE = 0.06           # a knob's axis above the door's bottom edge
INTERIOR = "0.78 0.74 0.68 1"


@dataclass(frozen=True)
class DoorInfo:
    """One door: its key (``door``/``leftdoor``/``rightdoor``), joint, range and hinge geometry."""

    key: str
    joint: str
    qmin: float
    qmax: float
    sign: float        # +1: hinge on the left, free edge towards +x (opens with q < 0); -1 mirrored
    hinge_x: float     # local x of the hinge axis
    width: float       # door width (hinge axis to free edge)

    @property
    def open_q(self) -> float:
        """The joint value of the fully open door."""
        return self.qmin if self.qmin < 0 else self.qmax


@dataclass(frozen=True)
class WallCabinetSpec:
    """Sizes in metres; ``x, y, z`` place the local frame (front-face centre, bottom) in the world."""

    name: str = "cabinet"
    x: float = 0.0
    y: float = 0.28            # world y of the shell's front face
    z: float = 1.05            # world z of the cabinet's underside
    width: float = 0.60
    depth: float = 0.32
    height: float = 0.45
    doors: str = "double"      # single | double
    hinge: str = "left"        # hinge side of a single door
    thickness: float = 0.018   # shell panels
    door_thickness: float = 0.018
    handle_offset: float = 0.05    # bar centre in front of the door's front face
    handle_inset: float = 0.05     # bar distance from the door's free edge
    handle_bottom: float = 0.03    # bar bottom above the door's bottom edge
    handle_length: float = 0.18
    handle_overhang: float = 0.06  # bar length above its upper post (grasped from above)
    handle_radius: float = 0.008
    handle: str = "bar"            # bar | recessed | knob
    damping: float = 2.0
    rgba: str = PANEL
    door_rgba: str = PANEL

    def __post_init__(self):
        if self.doors not in ("single", "double"):
            raise ValueError(f"doors must be 'single' or 'double', not {self.doors!r}")
        if self.hinge not in ("left", "right"):
            raise ValueError(f"hinge must be 'left' or 'right', not {self.hinge!r}")
        if self.handle not in handles.HANDLE_TYPES:
            raise ValueError(f"handle must be one of {handles.HANDLE_TYPES}, not {self.handle!r}")

    # ------------------------------------------------------------ doors
    @property
    def door_infos(self) -> list[DoorInfo]:
        hw = self.width / 2
        if self.doors == "single":
            dw = self.width - 2 * DOOR_GAP
            if self.hinge == "left":
                return [DoorInfo("door", f"{self.name}_doorhinge", -HINGE_RANGE, 0.0, 1.0, -hw + DOOR_GAP, dw)]
            return [DoorInfo("door", f"{self.name}_doorhinge", 0.0, HINGE_RANGE, -1.0, hw - DOOR_GAP, dw)]
        dw = hw - DOOR_GAP - SEAM / 2
        return [DoorInfo("leftdoor", f"{self.name}_leftdoorhinge", -HINGE_RANGE, 0.0, 1.0, -hw + DOOR_GAP, dw),
                DoorInfo("rightdoor", f"{self.name}_rightdoorhinge", 0.0, HINGE_RANGE, -1.0, hw - DOOR_GAP, dw)]

    @property
    def joint_names(self) -> list[str]:
        return [d.joint for d in self.door_infos]

    def door(self, key: str) -> DoorInfo:
        return next(d for d in self.door_infos if d.key == key)

    def handle_site(self, key: str) -> str:
        return f"{self.name}_{key}_handle_site"

    def hinge_site(self, key: str) -> str:
        return f"{self.name}_{key}_hinge_site"

    def grasp_local(self, d: DoorInfo) -> np.ndarray:
        """The handle's grasp point in door ``d``'s body frame (origin on the hinge axis)."""
        x = d.sign * (d.width - self.handle_inset)
        if self.handle == "bar":
            return np.array([x, -self.door_thickness - self.handle_offset, self.grasp_height])
        if self.handle == "knob":
            return np.array([x, -self.door_thickness - handles.KNOB_NECK / 2 - 0.003, KNOB_ABOVE])
        y = -self.door_thickness - handles.POCKET_PROUD + handles.POCKET_LIP + handles.POCKET_GAP / 2
        return np.array([x, y, self.pocket_top - handles.POCKET_DEPTH / 2])

    @property
    def pinch(self) -> bool:
        """Whether the grasp closes on the handle (bar, knob) rather than hooking it (recessed)."""
        return self.handle != "recessed"

    @property
    def pocket_top(self) -> float:
        """Local z of a recessed pull's top (door-local, above the door's bottom edge)."""
        return self.handle_bottom + POCKET_HEIGHT

    @property
    def handle_radius_from_hinge(self) -> float:
        """Distance along the door from the hinge axis to the handle."""
        return self.door_infos[0].width - self.handle_inset

    @property
    def handle_out(self) -> float:
        """Distance of the grasp point in front of the hinge plane (the doors' back faces)."""
        return float(-self.grasp_local(self.door_infos[0])[1])

    @property
    def grasp_height(self) -> float:
        """Local z of a bar handle's grasp point (the middle of the overhang above the upper post)."""
        return self.handle_bottom + self.handle_length - self.handle_overhang / 2 + 0.003

    # ------------------------------------------------------------ interior
    @property
    def interior(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the inner cavity in the local frame."""
        t = self.thickness
        return (np.array([-self.width / 2 + t, 0.0, t]),
                np.array([self.width / 2 - t, self.depth - t, self.height - t]))

    @property
    def floor_z(self) -> float:
        """World height of the interior floor (the top of the bottom panel)."""
        return self.z + self.thickness

    def shelf_region(self) -> tuple[list[float], list[float]]:
        """Task-frame (lo, hi) of the shelf region: the cavity."""
        lo, hi = self.interior
        off = np.array([self.x, self.y, self.z])
        return (lo + off).tolist(), (hi + off).tolist()

    def world(self, local) -> np.ndarray:
        return np.asarray(local, dtype=float) + np.array([self.x, self.y, self.z])


def _door(parent: ET.Element, s: WallCabinetSpec, d: DoorInfo) -> ET.Element:
    sg, dw, dt = d.sign, d.width, s.door_thickness
    hh = s.height / 2
    door = ET.SubElement(parent, "body", name=f"{s.name}_{d.key}", pos=_fmt([d.hinge_x, -DOOR_GAP, 0.0]))
    ET.SubElement(door, "inertial", pos=_fmt([sg * dw / 2, -dt / 2, hh]), mass="1.0",
                  diaginertia="0.02 0.02 0.01")
    ET.SubElement(door, "joint", name=d.joint, type="hinge", axis="0 0 1", range=_fmt([d.qmin, d.qmax]),
                  limited="true", damping=_fmt(s.damping), armature="0.01", frictionloss="0.01")
    box(door, f"{s.name}_{d.key}_panel", [sg * dw / 2, -dt / 2, hh], [dw / 2, dt / 2, hh - DOOR_GAP],
        s.door_rgba)
    grasp = s.grasp_local(d)
    _handle(door, s, d, grasp)
    ET.SubElement(door, "site", name=s.handle_site(d.key), pos=_fmt(grasp), size="0.01", rgba="0 1 0 0",
                  group="5")
    ET.SubElement(parent, "site", name=s.hinge_site(d.key), pos=_fmt([d.hinge_x, -DOOR_GAP, grasp[2]]),
                  size="0.01", rgba="1 0 0 0", group="5")
    return door


def _handle(door: ET.Element, s: WallCabinetSpec, d: DoorInfo, grasp: np.ndarray) -> None:
    """The door's handle (``s.handle``) near its free edge, low on the door."""
    prefix, dt, hx = f"{s.name}_{d.key}", s.door_thickness, grasp[0]
    if s.handle == "knob":
        handles.knob(door, prefix, hx, -dt, KNOB_ABOVE)
        return
    if s.handle == "recessed":
        handles.pocket(door, prefix, hx, -dt, s.pocket_top, POCKET_WIDTH, POCKET_HEIGHT, STEEL)
        return
    # A vertical bar; its top overhangs the upper post (grasped from above).
    hy = -dt - s.handle_offset
    z0, z1 = s.handle_bottom, s.handle_bottom + s.handle_length
    capsule(door, f"{prefix}_handle", [hx, hy, z0], [hx, hy, z1], s.handle_radius, STEEL)
    for part, z in (("lower", z0 + 0.012), ("upper", z1 - s.handle_overhang)):
        capsule(door, f"{prefix}_handle_post_{part}", [hx, -dt, z], [hx, hy, z], 0.006, STEEL)


def wall_cabinet(spec: WallCabinetSpec) -> ET.Element:
    s, t = spec, spec.thickness
    body = ET.Element("body", name=s.name, pos=_fmt([s.x, s.y, s.z]))
    hw, hd, hh = s.width / 2, s.depth / 2, s.height / 2
    box(body, f"{s.name}_bottom", [0, hd, t / 2], [hw, hd, t / 2], s.rgba)
    box(body, f"{s.name}_top", [0, hd, s.height - t / 2], [hw, hd, t / 2], s.rgba)
    box(body, f"{s.name}_back", [0, s.depth - t / 2, hh], [hw - t, t / 2, hh - t], INTERIOR)
    box(body, f"{s.name}_left_wall", [-hw + t / 2, hd, hh], [t / 2, hd, hh - t], s.rgba)
    box(body, f"{s.name}_right_wall", [hw - t / 2, hd, hh], [t / 2, hd, hh - t], s.rgba)
    lo_w, hi_w = (np.array(v) for v in s.shelf_region())
    off = np.array([s.x, s.y, s.z])
    c, h = (lo_w + hi_w) / 2 - off, (hi_w - lo_w) / 2
    ET.SubElement(body, "site", name=f"{s.name}_shelf_region", type="box", pos=_fmt(c),
                  size=_fmt(np.maximum(h, 1e-3)), rgba="0 1 0 0", group="5")
    for d in s.door_infos:
        _door(body, s, d)
    return body
