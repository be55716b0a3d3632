"""A parametric countertop coffee machine (no joints), from MJCF primitives (the mug comes from
:mod:`clo.sim.objects`).

Local frame as in :mod:`clo.sim.fixtures`: x runs along the counter, the front face lies at
y = 0 and faces -y (towards the robot), z is up; ``(spec.x, spec.y, spec.z)`` places the
front-centre-bottom of the machine in the world (put ``z`` at the worktop surface).

The machine is a tower at the back (full height), a dispenser head at the top that overhangs
the front, a nozzle under the head, and a low drip tray at the front. Names follow RoboCasa's
coffee machine, prefixed with the instance name (every geom ``{name}_{part}``):

- ``{name}_receptacle_place_site``: on the drip tray's top surface, right under the nozzle;
- ``{name}_start_button``: a box geom on the head's front face beside the nozzle, or on the
  head's top near its front edge (``button_place``), on the left or right (``button_side``)
  (RoboCasa's models carry one or more ``start_button`` geoms; the task's latch listens to all
  of them).

Machines come in the sizes of :data:`COFFEE_MODELS` (RoboCasa's coffee machine models differ in
footprint, height, dispenser height and button position); tasks draw one per case.

The head's underside is high (``head_clearance`` above the tray) and the head covers only the
back of the mug: a mug carried by a forward-tilted gripper (fingertips ahead of the hand) fits
under it with the hand in front of the head. RoboCasa's machines are meshes of varied shapes.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from clo.sim.fixtures import _fmt, box

BODY_BLACK = "0.12 0.12 0.13 1"
BODY_STEEL = "0.62 0.63 0.65 1"
BODY_RED = "0.60 0.12 0.10 1"
BODY_COLOURS = [BODY_BLACK, BODY_STEEL, BODY_RED]
TRAY = "0.30 0.30 0.32 1"
NOZZLE = "0.75 0.76 0.78 1"
BUTTON = "0.15 0.65 0.25 1"
# The coffee tasks' mug (library category ``mug``, :mod:`clo.sim.objects`) has its handle at this
# angle in the mug frame, so that RoboCasa's mug yaw U(pi/4, pi/2) turns it towards the robot.
MUG_HANDLE_ANGLE = -7 * np.pi / 8
BUTTON_PLACES = ("front", "top")
# Size ranges (m) per model: footprint, height, and the head underside above the drip tray.
COFFEE_MODELS = {
    "compact": {"width": (0.17, 0.20), "depth": (0.27, 0.30), "height": (0.33, 0.36), "head_clearance": (0.20, 0.215)},
    "standard": {"width": (0.20, 0.24), "depth": (0.30, 0.34), "height": (0.38, 0.42), "head_clearance": (0.225, 0.245)},
    "tall": {"width": (0.24, 0.28), "depth": (0.33, 0.37), "height": (0.45, 0.49), "head_clearance": (0.26, 0.28)},
}


@dataclass(frozen=True)
class CoffeeMachineSpec:
    name: str = "coffee_machine"
    x: float = 0.0
    y: float = 0.12          # front face (local y = 0) in world y
    z: float = 0.93          # bottom (worktop surface)
    width: float = 0.22
    depth: float = 0.32
    height: float = 0.40
    tower_depth: float = 0.12
    tray_height: float = 0.010
    mug_gap: float = 0.048   # receptacle site distance in front of the tower
    head_cover: float = 0.015  # how far the head's front face is behind the receptacle site
    head_clearance: float = 0.235  # head underside above the tray top
    button_half: tuple = (0.022, 0.008, 0.014)
    button_place: str = "front"   # one of BUTTON_PLACES
    button_side: float = 1.0      # -1 left of the nozzle, +1 right
    rgba: str = BODY_BLACK

    @property
    def tower_front(self) -> float:
        return self.depth - self.tower_depth

    @property
    def receptacle_local(self) -> np.ndarray:
        return np.array([0.0, self.tower_front - self.mug_gap, self.tray_height])

    @property
    def head_front(self) -> float:
        return self.tower_front - self.mug_gap + self.head_cover

    @property
    def head_bottom(self) -> float:
        return self.tray_height + self.head_clearance

    @property
    def receptacle_site(self) -> str:
        return f"{self.name}_receptacle_place_site"

    @property
    def start_button(self) -> str:
        return f"{self.name}_start_button"

    def button_local(self) -> np.ndarray:
        """Centre of the start button box; a top button lies flat (half sizes x, z, y)."""
        bx, by, bz = self.button_half
        xc = self.button_side * (self.width / 2 - bx - 0.02)
        if self.button_place == "top":
            return np.array([xc, self.head_front + bz + 0.012, self.height + by])
        zc = self.head_bottom + 0.55 * (self.height - self.head_bottom)
        return np.array([xc, self.head_front - by, zc])

    @property
    def button_size(self) -> tuple:
        """Half sizes of the button box as built (a top button lies flat)."""
        bx, by, bz = self.button_half
        return (bx, bz, by) if self.button_place == "top" else (bx, by, bz)

    def world(self, local) -> np.ndarray:
        return np.asarray(local, dtype=float) + np.array([self.x, self.y, self.z])


def coffee_machine(spec: CoffeeMachineSpec) -> ET.Element:
    s = spec
    body = ET.Element("body", name=s.name, pos=_fmt([s.x, s.y, s.z]))
    hw = s.width / 2
    tf = s.tower_front
    box(body, f"{s.name}_tower", [0, (tf + s.depth) / 2, s.height / 2], [hw, s.tower_depth / 2, s.height / 2], s.rgba)
    hb = s.head_bottom
    box(body, f"{s.name}_head", [0, (s.head_front + tf) / 2 + 0.0005, (hb + s.height) / 2],
        [hw, (tf - s.head_front) / 2 + 0.0005, (s.height - hb) / 2], s.rgba)
    box(body, f"{s.name}_drip_tray", [0, tf / 2, s.tray_height / 2], [hw - 0.005, tf / 2, s.tray_height / 2], TRAY)
    r = s.receptacle_local
    ET.SubElement(body, "geom", name=f"{s.name}_nozzle", type="cylinder", pos=_fmt([0, r[1], hb - 0.005]),
                  size="0.012 0.005", rgba=NOZZLE, group="1")
    box(body, s.start_button, s.button_local(), s.button_size, BUTTON)
    ET.SubElement(body, "site", name=s.receptacle_site, pos=_fmt(r), size="0.01", rgba="0 1 0 0", group="5")
    return body

