"""MJCF primitives shared by the procedural fixtures: colours, number formatting, box and capsule geoms."""
from __future__ import annotations

import xml.etree.ElementTree as ET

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
