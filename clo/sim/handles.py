"""Pull handles for drawer fronts and cabinet doors: bar, recessed pull and knob.

RoboCasa's styles give cabinets and drawers bar, boxed or knob handles (``fixtures/handles``: a
knob of radius 0.015 standing 0.034 off the panel). Ours are MJCF primitives in the parent
body's frame, whose front face is the plane ``y = face_y`` facing -y:

- ``bar``: a capsule on two posts (built by the fixture, which knows the bar's orientation);
- ``recessed``: a finger pocket open at the top, in a block standing ``POCKET_PROUD`` off the
  face: a front lip, two cheeks, a floor and a back plate. A closed gripper drops into the pocket
  and pulls on the lip (the gap is wide enough for the Panda's closed fingertips);
- ``knob``: a round head on a neck long enough for the fingertips to pinch the neck behind it.

Geoms are named ``{prefix}_handle_{part}``; each builder returns the local grasp point (where
the fingertips go).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from clo.sim.primitives import STEEL, _fmt, box

HANDLE_TYPES = ("bar", "recessed", "knob")

KNOB_NECK = 0.040        # neck length (face to the back of the head)
KNOB_NECK_RADIUS = 0.008
KNOB_RADIUS = 0.020      # head
KNOB_HEAD = 0.014        # head thickness
POCKET_PROUD = 0.060     # block depth in front of the face
POCKET_GAP = 0.036       # finger gap (y) between the back plate and the lip
POCKET_LIP = 0.012
POCKET_DEPTH = 0.045     # pocket depth below the block's top
POCKET_FLOOR = 0.010
POCKET_CHEEK = 0.010
POCKET_WIDTH = 0.14      # a drawer's recessed pull (x)
POCKET_HEIGHT = 0.065    # ... and its block's height


def knob_proud() -> float:
    """How far a knob stands off the face."""
    return KNOB_NECK + KNOB_HEAD


def knob(parent: ET.Element, prefix: str, x: float, face_y: float, z: float, rgba: str = STEEL) -> np.ndarray:
    """A knob on a neck along -y from the face point (x, face_y, z); returns the neck's middle."""
    y_head = face_y - KNOB_NECK
    ET.SubElement(parent, "geom", name=f"{prefix}_handle_neck", type="cylinder",
                  fromto=_fmt([x, face_y, z, x, y_head, z]), size=_fmt(KNOB_NECK_RADIUS), rgba=rgba, group="1")
    ET.SubElement(parent, "geom", name=f"{prefix}_handle_knob", type="cylinder",
                  fromto=_fmt([x, y_head, z, x, y_head - KNOB_HEAD, z]), size=_fmt(KNOB_RADIUS), rgba=rgba,
                  group="1")
    return np.array([x, face_y - KNOB_NECK / 2 - 0.003, z])


def pocket(parent: ET.Element, prefix: str, x: float, face_y: float, top: float, width: float,
           height: float, rgba: str) -> np.ndarray:
    """A recessed pull: a block ``width`` (x) by ``height`` (z, below ``top``) standing
    POCKET_PROUD off the face, with a finger pocket open at the top; returns the pocket's centre
    at half its depth."""
    hw, c = width / 2, POCKET_CHEEK
    y_lip = face_y - POCKET_PROUD
    y_gap0 = y_lip + POCKET_LIP            # front of the gap (the lip's back)
    y_gap1 = y_gap0 + POCKET_GAP           # back of the gap (the back plate's front)
    zc, hh = top - height / 2, height / 2
    box(parent, f"{prefix}_handle_lip", [x, y_lip + POCKET_LIP / 2, zc], [hw, POCKET_LIP / 2, hh], rgba)
    box(parent, f"{prefix}_handle_back", [x, (y_gap1 + face_y) / 2, zc], [hw, (face_y - y_gap1) / 2, hh], rgba)
    floor_top = top - POCKET_DEPTH
    floor_z0 = top - height
    box(parent, f"{prefix}_handle_floor", [x, (y_gap0 + y_gap1) / 2, (floor_z0 + floor_top) / 2],
        [hw - c, POCKET_GAP / 2, (floor_top - floor_z0) / 2], rgba)
    for side, sx in (("left", -1.0), ("right", 1.0)):
        box(parent, f"{prefix}_handle_cheek_{side}", [x + sx * (hw - c / 2), (y_gap0 + y_gap1) / 2, zc],
            [c / 2, POCKET_GAP / 2, hh], rgba)
    return np.array([x, (y_gap0 + y_gap1) / 2, top - POCKET_DEPTH / 2])
