"""Composite objects: named shape recipes that turn a spec's envelope size into MJCF primitives.

A spec's ``shape``/``size`` stay its *envelope*, the primitive the object's body is measured by
(a box's half sizes, a cylinder's radius and half height), so placement code keeps working from
``half_height`` and ``size``. A ``recipe`` names how the envelope is filled with parts
(:class:`Part`, in the object frame: origin at the envelope centre, z up, the spec's yaw turns it
about z). Each recipe also names the section the fingers close on (:class:`GraspSection`).

Stability: every recipe rests on a flat face or on a round base wider than its centre of mass is
high off-centre. A lying bottle (``bottle_lying``) is a horizontal cylinder fused with a flat-faced
box of the same height and 0.7 x its width: it lies on the box's flat face, so it cannot roll (a
capsule or a bare cylinder rests on a line and rolls off at the first touch).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MUG_HANDLE = (0.014, 0.006)    # mug handle half sizes: radial, thickness (height 0.55 x half height)
_Q0 = (1.0, 0.0, 0.0, 0.0)
_QX = (np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0)   # a cylinder's axis turned from z onto x


def _qz(a: float) -> tuple:
    return (float(np.cos(a / 2)), 0.0, 0.0, float(np.sin(a / 2)))


def _qy(a: float) -> tuple:
    return (float(np.cos(a / 2)), 0.0, float(np.sin(a / 2)), 0.0)


@dataclass(frozen=True)
class Part:
    """One primitive geom of a composite, in the object frame (MJCF type and size)."""

    name: str
    type: str            # box | cylinder | sphere
    size: tuple
    pos: tuple
    quat: tuple = _Q0


@dataclass(frozen=True)
class GraspSection:
    """The part of an object the fingers close on: its centre offset (object frame, xy), its half
    widths along the object's x and y, whether it is round (any finger axis spans 2 x radius) and
    the object-frame z of the object's top (the palm must stay above it)."""

    offset: tuple
    half_x: float
    half_y: float
    round: bool
    top: float


def _cyl(name, r, hh, x=0.0, y=0.0, z=0.0) -> Part:
    return Part(name, "cylinder", (r, hh), (x, y, z))


def _box(name, hx, hy, hz, x=0.0, y=0.0, z=0.0, quat=_Q0) -> Part:
    return Part(name, "box", (hx, hy, hz), (x, y, z), quat)


# ------------------------------------------------------------------ recipes (size, handle) -> parts
def mug(size, handle) -> list[Part]:
    """A cylinder and a box handle pointing at ``handle`` (rad, object frame)."""
    r, hh = size
    hl, ht = MUG_HANDLE
    hc = r + hl - 0.003
    c, s = np.cos(handle), np.sin(handle)
    return [_cyl("body", r, hh),
            _box("handle", hl, ht, 0.55 * hh, hc * c, hc * s, -0.15 * hh, _qz(handle))]


def bottle(size, handle=None) -> list[Part]:
    """Standing bottle: body, shoulder, a long neck and a cap along z."""
    r, hh = size
    return [_cyl("body", r, 0.6 * hh, z=-0.4 * hh), _cyl("shoulder", 0.72 * r, 0.06 * hh, z=0.26 * hh),
            _cyl("neck", 0.4 * r, 0.27 * hh, z=0.59 * hh), _cyl("cap", 0.46 * r, 0.07 * hh, z=0.93 * hh)]


def bottle_lying(size, handle=None) -> list[Part]:
    """Lying bottle along x (envelope box: half length, radius, radius): a cylinder fused with a
    flat-faced box so it rests on a face; shoulder, neck and cap towards +x, clear of the counter."""
    hx, r = size[0], size[2]
    b = 0.62 * hx
    axis = [("shoulder", 0.72 * r, 0.05 * hx, 0.29 * hx), ("neck", 0.4 * r, 0.26 * hx, 0.6 * hx),
            ("cap", 0.46 * r, 0.07 * hx, 0.93 * hx)]
    parts = [Part("body", "cylinder", (r, b), (-hx + b, 0.0, 0.0), _QX),
             _box("flat", b, 0.7 * r, r, -hx + b)]
    return parts + [Part(n, "cylinder", (rr, h), (x, 0.0, 0.0), _QX) for n, rr, h, x in axis]


def jar(size, handle=None) -> list[Part]:
    r, hh = size
    return [_cyl("body", 0.93 * r, 0.82 * hh, z=-0.18 * hh), _cyl("lid", r, 0.18 * hh, z=0.82 * hh)]


def carton(size, handle=None) -> list[Part]:
    """A box body under a gable top (a box turned 45 deg about x) on its upper 40 %."""
    hx, hy, hh = size
    a = min(hy, 0.4 * hh) / np.sqrt(2)
    return [_box("body", hx, hy, 0.8 * hh, z=-0.2 * hh),
            _box("gable", hx * 0.98, a, a, z=0.6 * hh, quat=(np.cos(np.pi / 8), np.sin(np.pi / 8), 0.0, 0.0))]


def spray(size, handle=None) -> list[Part]:
    """Spray bottle: body, neck, a trigger head with its nozzle towards +x."""
    r, hh = size
    return [_cyl("body", r, 0.7 * hh, z=-0.3 * hh), _cyl("neck", 0.45 * r, 0.1 * hh, z=0.5 * hh),
            _box("head", 0.85 * r, 0.45 * r, 0.2 * hh, 0.3 * r, 0.0, 0.8 * hh),
            _box("trigger", 0.12 * r, 0.2 * r, 0.15 * hh, 0.75 * r, 0.0, 0.45 * hh)]


def soap_dispenser(size, handle=None) -> list[Part]:
    r, hh = size
    return [_cyl("body", r, 0.8 * hh, z=-0.2 * hh), _cyl("pump", 0.22 * r, 0.12 * hh, z=0.72 * hh),
            _box("nozzle", 0.5 * r, 0.12 * r, 0.06 * hh, 0.35 * r, 0.0, 0.9 * hh)]


def kettle(size, handle=None) -> list[Part]:
    """Body, lid and knob, a spout angled up towards +x and a bridge handle over the top."""
    r, hh = size
    return [_cyl("body", r, 0.7 * hh, z=-0.3 * hh), _cyl("lid", 0.7 * r, 0.05 * hh, z=0.45 * hh),
            Part("knob", "sphere", (0.14 * r,), (0.0, 0.0, 0.52 * hh)),
            _box("spout", 0.4 * r, 0.1 * r, 0.07 * hh, 1.2 * r, 0.0, 0.05 * hh, _qy(-0.7)),
            _box("post_l", 0.07 * r, 0.08 * r, 0.2 * hh, -0.5 * r, 0.0, 0.6 * hh),
            _box("post_r", 0.07 * r, 0.08 * r, 0.2 * hh, 0.5 * r, 0.0, 0.6 * hh),
            _box("grip", 0.57 * r, 0.08 * r, 0.05 * hh, 0.0, 0.0, 0.8 * hh)]


def teapot(size, handle=None) -> list[Part]:
    """A squat body with a domed lid, a spout towards +x and a side handle towards -x."""
    r, hh = size
    return [_cyl("body", r, 0.6 * hh, z=-0.4 * hh), _cyl("lid", 0.65 * r, 0.12 * hh, z=0.32 * hh),
            Part("knob", "sphere", (0.14 * r,), (0.0, 0.0, 0.52 * hh)),
            _box("spout", 0.4 * r, 0.09 * r, 0.08 * hh, 1.15 * r, 0.0, -0.2 * hh, _qy(-0.8)),
            _box("handle", 0.1 * r, 0.06 * r, 0.35 * hh, -1.08 * r, 0.0, -0.35 * hh)]


def coffee_cup(size, handle=None) -> list[Part]:
    """A cup with a small handle standing on a saucer (envelope: the saucer's radius)."""
    R, hh = size
    r, t = 0.55 * R, 0.07 * hh
    return [_cyl("saucer", R, t, z=-hh + t), _cyl("body", r, hh - t, z=t),
            _box("handle", 0.012, 0.004, 0.4 * hh, r + 0.009, 0.0, 0.25 * hh)]


def pear(size, handle=None) -> list[Part]:
    """Two stacked spheres (the lower one sets the radius) and a stem."""
    r, hh = size
    lower = (r, -hh + r)
    upper = 0.62 * r
    zu = hh - 0.08 * hh - upper
    return [Part("body", "sphere", (r,), (0.0, 0.0, lower[1])), Part("top", "sphere", (upper,), (0.0, 0.0, zu)),
            _cyl("stem", 0.003, 0.04 * hh, z=hh - 0.04 * hh)]


def bell_pepper(size, handle=None) -> list[Part]:
    r, hh = size
    return [_cyl("body", r, 0.85 * hh, z=-0.15 * hh), _cyl("stem", 0.18 * r, 0.15 * hh, z=0.85 * hh)]


def mushroom(size, handle=None) -> list[Part]:
    """A wide cap on a stem (envelope: the cap's radius)."""
    r, hh = size
    return [_cyl("stem", 0.35 * r, 0.6 * hh, z=-0.4 * hh), _cyl("cap", r, 0.4 * hh, z=0.6 * hh)]


def ladle(size, handle=None) -> list[Part]:
    """A shallow round bowl at -x and a flat handle along +x lying on the same plane (a handle
    held up in the air would tip the ladle onto its end)."""
    hx, hy, hh = size
    return [_cyl("bowl", hy, hh, x=-hx + hy), _box("handle", hx - hy, 0.008, 0.3 * hh, hy, 0.0, -0.7 * hh)]


RECIPES = {f.__name__: f for f in (mug, bottle, bottle_lying, jar, carton, spray, soap_dispenser,
                                   kettle, teapot, coffee_cup, pear, bell_pepper, mushroom, ladle)}


def tie_size(recipe: str | None, size: list[float]) -> list[float]:
    """Sizes a recipe ties together (a lying bottle's envelope height is its radius)."""
    if recipe == "bottle_lying":
        return [size[0], size[1], size[1]]
    return size


def parts_of(shape: str, size, recipe: str | None, handle: float | None) -> list[Part]:
    """The parts of a spec: its recipe's, a mug's (a handle), or its single primitive."""
    if recipe is None and handle is not None:
        recipe = "mug"
    if recipe is not None:
        return RECIPES[recipe](list(size), handle)
    mj = {"ball": "sphere"}.get(shape, shape)
    return [Part("g0", mj, tuple(size), (0.0, 0.0, 0.0))]


def grasp_section(shape: str, size, recipe: str | None) -> GraspSection:
    """Where the fingers close: a lying bottle across its body, a carton on its box body, a
    bottle on its neck, any other round object on its envelope radius, a box on its box."""
    if recipe == "bottle_lying":
        hx, r = size[0], size[2]
        return GraspSection((-0.38 * hx, 0.0), 0.62 * hx, r, False, r)
    if recipe == "bottle":
        return GraspSection((0.0, 0.0), 0.46 * size[0], 0.46 * size[0], True, size[1])
    if shape == "box":
        return GraspSection((0.0, 0.0), size[0], size[1], False, size[2])
    top = size[1] if shape == "cylinder" else size[0]
    return GraspSection((0.0, 0.0), size[0], size[0], True, top)


# ------------------------------------------------------------------ geometry of parts
def _rot(quat) -> np.ndarray:
    w, x, y, z = quat
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def part_volume(p: Part) -> float:
    s = p.size
    if p.type == "box":
        return 8.0 * s[0] * s[1] * s[2]
    if p.type == "cylinder":
        return np.pi * s[0] ** 2 * 2.0 * s[1]
    return 4.0 / 3.0 * np.pi * s[0] ** 3


def part_radius_xy(p: Part) -> float:
    """Radius about the object's z axis that covers the part's footprint."""
    c = np.asarray(p.pos, float)
    R = _rot(p.quat)
    if p.type == "sphere" or (p.type == "cylinder" and abs(R[2, 2]) > 1 - 1e-9):
        return float(np.hypot(c[0], c[1]) + p.size[0])
    h = np.array([p.size[0], p.size[0], p.size[1]]) if p.type == "cylinder" else np.asarray(p.size, float)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    pts = c + corners @ R.T
    return float(np.max(np.hypot(pts[:, 0], pts[:, 1])))


def part_z_range(p: Part) -> tuple[float, float]:
    """(lowest, highest) object-frame z of a part (bounding box of a turned part)."""
    R = _rot(p.quat)
    if p.type == "sphere":
        return p.pos[2] - p.size[0], p.pos[2] + p.size[0]
    h = np.array([p.size[0], p.size[0], p.size[1]]) if p.type == "cylinder" else np.asarray(p.size, float)
    if p.type == "cylinder":  # a round cross-section: its exact vertical extent
        ax = R[:, 2]
        ext = abs(ax[2]) * h[2] + np.sqrt(max(1 - ax[2] ** 2, 0.0)) * h[0]
    else:
        ext = float(np.abs(R[2]) @ h)
    return p.pos[2] - ext, p.pos[2] + ext
