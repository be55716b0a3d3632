"""A procedural kitchen sink: a counter cabinet with a recessed basin and a faucet whose handle is
a lever or a knob (``SinkSpec.handle_type``, :data:`HANDLE_TYPES`).

Local frame as in :mod:`clo.sim.fixtures`: x along the counter, the front face at y = 0 facing -y,
z up; the body is placed at ``(spec.x, 0, 0)``. Geoms are named ``{name}_{part}`` and drawn in
group 1. Joint and site names follow RoboCasa's sink:

- ``{name}_handle_joint``: range [0, 0.52] rad for both handle types. Lever: hinge about the
  fixture's y axis; the lever arm points along -x from the pivot, so a positive angle lifts its
  knob (lifting turns water on). Knob: a round knob on a neck, standing on the deck beside the
  spout column (``knob_side`` * ``knob_offset`` along x), hinge about z; turning it
  counter-clockwise (seen from above) turns the water on. The fingers pinch its cap and the
  wrist turns.
- ``{name}_handle_temp_joint``: lever: hinge about the lever's long axis (x at q = 0); knob: a
  temperature collar at the knob's foot, hinge about z (a separate body, so turning the knob
  does not turn it); range +-0.785.
- ``{name}_spout_joint``: hinge about z, range +-1.57.
- ``{name}_water`` site: a thin cylinder under the spout outlet; tasks show it (alpha 1) when the
  water is on and hide it (alpha 0) otherwise.

The basin interior is recorded as an axis-aligned box (:meth:`SinkSpec.basin_region`, world frame)
for ``obj_inside_of``; a ``{name}_basin_region`` site of that size marks it in the model.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from clo.sim.fixtures import PANEL, STONE, _fmt, box

BASIN_STEEL = "0.70 0.72 0.74 1"
CHROME = "0.80 0.81 0.83 1"
KNOB = "0.15 0.15 0.16 1"
WATER = "0.45 0.65 0.95 0"

HANDLE_RANGE = (0.0, 0.52)
TEMP_RANGE = (-0.785, 0.785)
SPOUT_RANGE = (-1.57, 1.57)
HANDLE_TYPES = ("lever", "knob")


@dataclass(frozen=True)
class SinkSpec:
    """A sink cabinet of ``width`` along the counter; heights in metres above the floor."""

    name: str
    x: float
    width: float = 0.70
    depth: float = 0.60
    height: float = 0.90           # cabinet top (under the worktop slab)
    top_thickness: float = 0.03
    basin_width: float = 0.50      # interior, along x
    basin_depth: float = 0.32      # interior, along y
    basin_height: float = 0.17     # interior, from the worktop surface down to the basin floor
    basin_front: float = 0.07      # worktop strip between the front face and the basin
    wall: float = 0.012
    faucet_x: float = 0.0          # faucet column offset along x from the sink centre
    faucet_gap: float = 0.05       # column centre behind the basin's back wall
    column_height: float = 0.30
    spout_reach: float = 0.20
    handle_z: float = 0.12         # lever pivot height above the worktop
    lever_length: float = 0.10
    knob_radius: float = 0.018    # lever: the ball at the lever's end
    handle_type: str = "lever"     # one of HANDLE_TYPES
    knob_side: float = 1.0         # knob handle: -1 left of the column, +1 right
    knob_offset: float = 0.10      # knob handle: axis distance from the column along x
    knob_forward: float = 0.015    # knob handle: axis this far in front of the column (towards -y)
    knob_neck: float = 0.045       # knob handle: cap bottom above the worktop
    cap_radius: float = 0.021      # knob handle: the cap the fingers pinch
    cap_half: float = 0.014        # knob handle: half height of the cap
    rgba: str = PANEL
    top_rgba: str = STONE
    basin_rgba: str = BASIN_STEEL
    faucet_rgba: str = CHROME

    # ------------------------------------------------------------ derived geometry (local frame)
    @property
    def top_z(self) -> float:
        return self.height + self.top_thickness

    @property
    def floor_z(self) -> float:
        """Top surface of the basin floor."""
        return self.top_z - self.basin_height

    @property
    def basin_y(self) -> tuple[float, float]:
        return self.basin_front, self.basin_front + self.basin_depth

    @property
    def faucet_y(self) -> float:
        return self.basin_y[1] + self.wall + self.faucet_gap

    @property
    def pivot_local(self) -> np.ndarray:
        """The handle's hinge point (local frame): the lever's pivot, or the knob axis's foot."""
        if self.handle_type == "knob":
            x = self.faucet_x + self.knob_side * self.knob_offset
            return np.array([x, self.faucet_y - self.knob_forward, self.top_z])
        return np.array([self.faucet_x - 0.03, self.faucet_y, self.top_z + self.handle_z])

    @property
    def cap_z(self) -> float:
        """Knob handle: the cap centre's height above the worktop."""
        return self.knob_neck + self.cap_half

    # ------------------------------------------------------------ names
    @property
    def handle_joint(self) -> str:
        return f"{self.name}_handle_joint"

    @property
    def temp_joint(self) -> str:
        return f"{self.name}_handle_temp_joint"

    @property
    def spout_joint(self) -> str:
        return f"{self.name}_spout_joint"

    @property
    def water_site(self) -> str:
        return f"{self.name}_water"

    @property
    def knob_site(self) -> str:
        return f"{self.name}_handle_knob_site"

    @property
    def pivot_site(self) -> str:
        return f"{self.name}_handle_pivot_site"

    @property
    def region_site(self) -> str:
        return f"{self.name}_basin_region"

    # ------------------------------------------------------------ world-frame facts
    def basin_region(self) -> tuple[list[float], list[float]]:
        """(lo, hi) corners of the basin interior box in the world frame."""
        y0, y1 = self.basin_y
        hw = self.basin_width / 2
        return ([self.x - hw, y0, self.floor_z], [self.x + hw, y1, self.top_z])

    def counter_span(self) -> tuple[float, float]:
        return self.x - self.width / 2, self.x + self.width / 2


class _Cut(NamedTuple):
    """The basin cut-out in the sink's local frame, shared by the cabinet, basin and worktop."""

    w: float     # wall thickness
    hw: float    # half width of the cabinet
    bw2: float   # half width of the basin interior
    y0: float    # basin interior front and back
    y1: float
    zb: float    # underside of the basin floor plate
    sw: float    # half width of the blocks left and right of the basin
    my: float    # centre and half depth of the cavity (basin interior grown by the wall)
    mh: float


def _cut(s: SinkSpec) -> _Cut:
    w, hw, bw2 = s.wall, s.width / 2, s.basin_width / 2
    y0, y1 = s.basin_y
    return _Cut(w=w, hw=hw, bw2=bw2, y0=y0, y1=y1, zb=s.floor_z - w, sw=(hw - (bw2 + w)) / 2,
                my=(y0 + y1) / 2, mh=(y1 - y0) / 2 + w)


def sink(spec: SinkSpec) -> ET.Element:
    """Build the sink cabinet, worktop with basin cut-out, basin, and faucet."""
    body = ET.Element("body", name=spec.name, pos=_fmt([spec.x, 0.0, 0.0]))
    c = _cut(spec)
    _cabinet(body, spec, c)
    _basin(body, spec, c)
    _worktop(body, spec, c)
    faucet = _faucet(body, spec)
    (_knob if spec.handle_type == "knob" else _lever)(faucet, spec)
    return body


def _cabinet(body: ET.Element, s: SinkSpec, c: _Cut) -> None:
    """Solid blocks around the basin cavity (cavity = basin interior grown by the wall)."""
    hd, w = s.depth / 2, c.w
    box(body, f"{s.name}_cabinet_base", [0, hd, c.zb / 2], [c.hw, hd, c.zb / 2], s.rgba)
    hz, cz = (s.height - c.zb) / 2, (s.height + c.zb) / 2
    fy = (c.y0 - w) / 2
    box(body, f"{s.name}_cabinet_front", [0, fy, cz], [c.hw, fy, hz], s.rgba)
    by = (s.depth - (c.y1 + w)) / 2
    box(body, f"{s.name}_cabinet_back", [0, c.y1 + w + by, cz], [c.hw, by, hz], s.rgba)
    for side, sign in (("left", -1), ("right", 1)):
        box(body, f"{s.name}_cabinet_{side}", [sign * (c.bw2 + w + c.sw), c.my, cz], [c.sw, c.mh, hz], s.rgba)


def _basin(body: ET.Element, s: SinkSpec, c: _Cut) -> None:
    """Floor plate and four walls (open top), lining the cavity up to the worktop surface."""
    w, zb, zt, y0, y1 = c.w, c.zb, s.top_z, c.y0, c.y1
    box(body, f"{s.name}_basin_bottom", [0, c.my, zb + w / 2], [c.bw2 + w, c.mh, w / 2], s.basin_rgba)
    wz, wh = (zb + zt) / 2, (zt - zb) / 2
    box(body, f"{s.name}_basin_wall_front", [0, y0 - w / 2, wz], [c.bw2 + w, w / 2, wh], s.basin_rgba)
    box(body, f"{s.name}_basin_wall_back", [0, y1 + w / 2, wz], [c.bw2 + w, w / 2, wh], s.basin_rgba)
    for side, sign in (("left", -1), ("right", 1)):
        box(body, f"{s.name}_basin_wall_{side}", [sign * (c.bw2 + w / 2), c.my, wz], [w / 2, (y1 - y0) / 2, wh],
            s.basin_rgba)


def _worktop(body: ET.Element, s: SinkSpec, c: _Cut) -> None:
    """Worktop strips around the cut-out (the slab overhangs the front by 0.02 like counter_top),
    and the basin-region site."""
    w, y0, y1, hw = c.w, c.y0, c.y1, c.hw
    th, tz = s.top_thickness / 2, s.height + s.top_thickness / 2
    fy0, fy1 = -0.02, y0 - w
    box(body, f"{s.name}_top_front", [0, (fy0 + fy1) / 2, tz], [hw, (fy1 - fy0) / 2, th], s.top_rgba)
    box(body, f"{s.name}_top_back", [0, (y1 + w + s.depth) / 2, tz], [hw, (s.depth - y1 - w) / 2, th], s.top_rgba)
    for side, sign in (("left", -1), ("right", 1)):
        box(body, f"{s.name}_top_{side}", [sign * (c.bw2 + w + c.sw), c.my, tz], [c.sw, c.mh, th], s.top_rgba)
    zf, zt = s.floor_z, s.top_z
    ET.SubElement(body, "site", name=s.region_site, type="box", pos=_fmt([0, c.my, (zf + zt) / 2]),
                  size=_fmt([c.bw2, (y1 - y0) / 2, (zt - zf) / 2]), rgba="0 1 0 0", group="5")


def _faucet(body: ET.Element, s: SinkSpec) -> ET.Element:
    """A fixed base and column; the spout swings about z. Returns the faucet body."""
    zt = s.top_z
    faucet = ET.SubElement(body, "body", name=f"{s.name}_faucet", pos=_fmt([s.faucet_x, s.faucet_y, zt]))
    ET.SubElement(faucet, "geom", name=f"{s.name}_faucet_base", type="cylinder", pos="0 0 0.01",
                  size="0.035 0.01", rgba=s.faucet_rgba, group="1")
    spout = ET.SubElement(faucet, "body", name=f"{s.name}_spout", pos="0 0 0.02")
    ET.SubElement(spout, "inertial", pos="0 0 0.15", mass="0.5", diaginertia="0.005 0.005 0.001")
    ET.SubElement(spout, "joint", name=s.spout_joint, type="hinge", axis="0 0 1", range=_fmt(SPOUT_RANGE),
                  limited="true", damping="5", frictionloss="2", armature="0.01")
    ch = s.column_height
    ET.SubElement(spout, "geom", name=f"{s.name}_spout_column", type="cylinder", pos=_fmt([0, 0, ch / 2]),
                  size=_fmt([0.018, ch / 2]), rgba=s.faucet_rgba, group="1")
    ET.SubElement(spout, "geom", name=f"{s.name}_spout_neck", type="capsule",
                  fromto=_fmt([0, 0, ch, 0, -s.spout_reach, ch]), size="0.014", rgba=s.faucet_rgba, group="1")
    ET.SubElement(spout, "geom", name=f"{s.name}_spout_outlet", type="cylinder",
                  pos=_fmt([0, -s.spout_reach, ch - 0.02]), size="0.018 0.02", rgba=s.faucet_rgba, group="1")
    stream = ch - 0.04 - (s.floor_z - zt + 0.02)  # from the outlet down to just above the basin floor
    ET.SubElement(spout, "site", name=s.water_site, type="cylinder",
                  pos=_fmt([0, -s.spout_reach, ch - 0.04 - stream / 2]), size=_fmt([0.012, stream / 2]),
                  rgba=WATER, group="1")
    return faucet


def _lever(faucet: ET.Element, s: SinkSpec) -> None:
    """The handle body hinges about y at the pivot; the temperature joint spins the lever about its
    own long axis (so pushing the knob up or down does not turn it)."""
    pv = s.pivot_local - np.array([s.faucet_x, s.faucet_y, s.top_z])
    ET.SubElement(faucet, "geom", name=f"{s.name}_handle_hub", type="cylinder", pos=_fmt(pv + [0.016, 0, 0]),
                  size="0.016 0.013", euler="0 1.5708 0", rgba=s.faucet_rgba, group="1",
                  contype="0", conaffinity="0")  # decorative: it overlaps the spout column
    handle = ET.SubElement(faucet, "body", name=f"{s.name}_handle", pos=_fmt(pv))
    ET.SubElement(handle, "inertial", pos="0 0 0", mass="0.02", diaginertia="1e-5 1e-5 1e-5")
    ET.SubElement(handle, "joint", name=s.handle_joint, type="hinge", axis="0 1 0", range=_fmt(HANDLE_RANGE),
                  limited="true", damping="3", frictionloss="0.3", armature="0.01")
    lever = ET.SubElement(handle, "body", name=f"{s.name}_handle_lever", pos="0 0 0")
    L = s.lever_length
    ET.SubElement(lever, "inertial", pos="0 0 0", mass="0.1", diaginertia="0.0002 0.0002 0.0002")
    ET.SubElement(lever, "joint", name=s.temp_joint, type="hinge", axis="1 0 0", range=_fmt(TEMP_RANGE),
                  limited="true", damping="2", frictionloss="0.5", armature="0.01")
    ET.SubElement(lever, "geom", name=f"{s.name}_handle_lever", type="capsule",
                  fromto=_fmt([-0.012, 0, 0, -L, 0, 0]), size="0.009", rgba=s.faucet_rgba, group="1")
    ET.SubElement(lever, "geom", name=f"{s.name}_handle_knob", type="sphere", pos=_fmt([-L, 0, 0]),
                  size=_fmt(s.knob_radius), rgba=KNOB, group="1")
    ET.SubElement(lever, "site", name=s.knob_site, pos=_fmt([-L, 0, 0]), size="0.01", rgba="1 0 0 0",
                  group="5")
    ET.SubElement(faucet, "site", name=s.pivot_site, pos=_fmt(pv), size="0.01", rgba="1 0 0 0", group="5")


def _knob(faucet: ET.Element, s: SinkSpec) -> None:
    """A temperature collar on the deck and, above it, the knob (neck, cap, pointer ridge) on a
    hinge about z. The knob site is the cap centre, the pivot site the axis's foot."""
    pv = s.pivot_local - np.array([s.faucet_x, s.faucet_y, s.top_z])
    collar = ET.SubElement(faucet, "body", name=f"{s.name}_handle_collar", pos=_fmt(pv))
    ET.SubElement(collar, "inertial", pos="0 0 0.005", mass="0.05", diaginertia="2e-5 2e-5 2e-5")
    ET.SubElement(collar, "joint", name=s.temp_joint, type="hinge", axis="0 0 1", range=_fmt(TEMP_RANGE),
                  limited="true", damping="2", frictionloss="0.5", armature="0.01")
    ET.SubElement(collar, "geom", name=f"{s.name}_handle_collar", type="cylinder", pos="0 0 0.005",
                  size="0.026 0.005", rgba=s.faucet_rgba, group="1")
    handle = ET.SubElement(faucet, "body", name=f"{s.name}_handle", pos=_fmt(pv))
    ET.SubElement(handle, "inertial", pos=_fmt([0, 0, s.cap_z]), mass="0.05", diaginertia="2e-5 2e-5 2e-5")
    ET.SubElement(handle, "joint", name=s.handle_joint, type="hinge", axis="0 0 1", range=_fmt(HANDLE_RANGE),
                  limited="true", damping="0.05", frictionloss="0.05", armature="0.002")
    neck_lo = 0.011
    ET.SubElement(handle, "geom", name=f"{s.name}_handle_neck", type="cylinder",
                  pos=_fmt([0, 0, (neck_lo + s.knob_neck) / 2]), size=_fmt([0.009, (s.knob_neck - neck_lo) / 2]),
                  rgba=s.faucet_rgba, group="1")
    ET.SubElement(handle, "geom", name=f"{s.name}_handle_knob", type="cylinder", pos=_fmt([0, 0, s.cap_z]),
                  size=_fmt([s.cap_radius, s.cap_half]), rgba=KNOB, group="1", friction="1.5 0.01 0.001")
    box(handle, f"{s.name}_handle_pointer", [0, -s.cap_radius / 2, s.cap_z + s.cap_half + 0.003],
        [0.004, s.cap_radius / 2, 0.003], s.faucet_rgba)
    ET.SubElement(handle, "site", name=s.knob_site, pos=_fmt([0, 0, s.cap_z]), size="0.01", rgba="1 0 0 0",
                  group="5")
    ET.SubElement(faucet, "site", name=s.pivot_site, pos=_fmt(pv), size="0.01", rgba="1 0 0 0", group="5")
