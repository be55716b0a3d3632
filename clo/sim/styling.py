"""Write a :class:`~clo.sim.appearance.Style` into a scene's MJCF: textures, materials, lights.

:func:`apply_style` works on the assembled model (arena, fixtures, robot, objects): it adds one
texture and material per surface role, gives every visible fixture geom the material of its
role (found from the geom's part name, ``{instance}_{part}``, then from the fixture's class; a
neutral material otherwise), restyles the arena's floor and drops its (visual-only) room walls,
replaces the arena's lights with the style's set-up and sets the headlight. The robot and the
free objects keep their own colours. Nothing that collides or moves changes: the physics is the same.
"""
from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np

from clo.sim import textures
from clo.sim.appearance import ROLES, Style, Surface
from clo.sim.frame import TaskFrame
from clo.sim.lighting import LightSpec

PREFIX = "clo_style_"
CUBE = "_cube"   # suffix of the per-face (cube-textured) variant of a material
# Part name -> role, first match wins (part = geom name without its fixture instance).
PART_ROLES = (
    (r"_fin$", "dark"),                                        # a stove knob's angle mark
    (r"handle|knob|button|pull|lever|hub|faucet|spout", "metal"),
    (r"basin|burner|nozzle|grate", "metal"),
    (r"window|display|glass|cooktop|screen|drip_tray", "dark"),
    (r"slab|^top_|countertop|worktop", "counter"),
    (r"^drawer_(bottom|left|right|back)$|interior|shelf|^back$|lining|^floor$|turntable", "interior"),
)
HARDWARE = re.compile(PART_ROLES[1][0])
# Fixture class -> role of the parts no rule names.
CLASS_ROLES = {"counter": "panel", "drawer": "panel", "cabinet": "panel", "sink": "panel", "stove": "panel",
               "microwave": "appliance", "coffee_machine": "appliance", "wall": "wall"}
PANEL_CLASSES = ("counter", "drawer", "cabinet")   # whose handles may match the panel
ARENA_WALL = re.compile(r"wall_\w+_visual")   # EmptyArena's room walls (visual only)
FLOOR_HALF = 12.0


def _fmt(v) -> str:
    return " ".join(f"{float(x):.4g}" for x in np.atleast_1d(v))


def part_role(part: str, cls: str, matching_handles: bool = False) -> str:
    """The role of a fixture part (``part`` without the instance prefix) of class ``cls``."""
    for pattern, role in PART_ROLES:
        if re.search(pattern, part):
            if role == "metal" and matching_handles and cls in PANEL_CLASSES and HARDWARE.search(part):
                return "panel"
            return role
    return CLASS_ROLES.get(cls, "neutral")


def _texture(name: str, s: Surface, kind: str) -> ET.Element | None:
    """The texture element of a surface (``kind``: "2d" or "cube"; see :func:`add_materials`).

    A cube texture shows one image per face, so a checker there would be four tiles per face
    (a metre or more each on a counter front): cube variants of checker surfaces are speckled
    in the same two colours instead, and cube noise is finer since it stretches with the face.
    """
    attrs = {"name": name, "type": kind}
    family = "noise" if s.family == "checker" and kind == "cube" else s.family
    if family in textures.IMAGE_FAMILIES:
        attrs["file"] = str(textures.texture_path(family, s.variant))
    elif family in ("checker", "gradient"):
        attrs.update(builtin=family, rgb1=_fmt(s.rgb), rgb2=_fmt(s.rgb2), width="64", height="64")
    elif family == "noise":
        px = "256" if kind == "cube" else "128"   # 512 would add ~0.14 s to every compile
        attrs.update(builtin="flat", mark="random", random=_fmt(s.random), rgb1=_fmt(s.rgb),
                     markrgb=_fmt(s.rgb2), width=px, height=px)
    else:
        return None
    return ET.Element("texture", attrs)


def _material(name: str, s: Surface, texture: ET.Element | None, uniform: bool) -> ET.Element:
    tint = s.rgb if s.family in (*textures.IMAGE_FAMILIES, "flat") else (1.0, 1.0, 1.0)
    mat = ET.Element("material", name=name, rgba=_fmt([*tint, 1.0]), specular=_fmt(s.specular),
                     shininess=_fmt(s.shininess), reflectance="0")
    if texture is not None:
        mat.set("texture", texture.get("name"))
        mat.set("texuniform", str(uniform).lower())
        if uniform:
            mat.set("texrepeat", _fmt([s.repeat, s.repeat]))
    return mat


def add_materials(asset: ET.Element, style: Style) -> None:
    """Per role: ``clo_style_{role}`` (a 2D texture, uniform in metres) for planes and boxes whose
    broad faces are their local xy faces (worktops, the floor, the arena's walls), and
    ``clo_style_{role}_cube`` (one image per face) for every other solid. MuJoCo projects a 2D
    texture along local z, so it only fits the xy faces; a cube texture fits every face of a
    solid but stretches with it (no repeats)."""
    for role in ROLES:
        s = style.surfaces[role]
        for suffix, kind, uniform in (("", "2d", True), (CUBE, "cube", False)):
            tex = _texture(f"{PREFIX}tex_{role}{suffix}", s, kind)
            if tex is not None:
                asset.append(tex)
            asset.append(_material(f"{PREFIX}{role}{suffix}", s, tex, uniform))


def _visible(geom: ET.Element) -> bool:
    rgba = geom.get("rgba")
    alpha = float(rgba.split()[3]) if rgba and len(rgba.split()) == 4 else 1.0
    return alpha > 0.0 and geom.get("group", "0") not in ("3", "4", "5")


def _flat_in_xy(geom: ET.Element) -> bool:
    """A plane, or a box whose thinnest half size is along its local z."""
    if geom.get("type") == "plane":
        return True
    size = [float(v) for v in geom.get("size", "").split()]
    return geom.get("type") == "box" and len(size) == 3 and size[2] <= min(size[0], size[1])


def _set_material(geom: ET.Element, role: str) -> None:
    geom.set("material", f"{PREFIX}{role}{'' if _flat_in_xy(geom) else CUBE}")
    geom.attrib.pop("rgba", None)   # a geom's own rgba would override the material's colour


def style_fixtures(worldbody: ET.Element, classes: dict[str, str], style: Style) -> dict[str, str]:
    """Give every visible geom of every fixture body its role's material; return {geom: role}."""
    roles = {}
    for body in worldbody.iter("body"):
        instance = body.get("name")
        if instance not in classes:
            continue
        for geom in body.iter("geom"):
            name = geom.get("name", "")
            if not _visible(geom):
                continue
            part = name[len(instance) + 1:] if name.startswith(instance + "_") else name
            roles[name] = part_role(part, classes[instance], style.matching_handles)
            _set_material(geom, roles[name])
    return roles


def style_arena(worldbody: ET.Element) -> None:
    """The arena's world geoms: the floor plane gets the floor material and is drawn out to
    ``FLOOR_HALF`` (a plane collides everywhere whatever its size; the size only bounds its
    drawing), and EmptyArena's visual room walls go: the kitchen layout builds its own walls, and
    the arena's fixed room would cut through a kitchen placed elsewhere in the world."""
    for geom in worldbody.findall("geom"):
        name = geom.get("name", "")
        if name == "floor":
            _set_material(geom, "floor")
            geom.set("size", _fmt([FLOOR_HALF, FLOOR_HALF, 0.125]))
        elif ARENA_WALL.fullmatch(name):
            worldbody.remove(geom)


def _light_element(spec: LightSpec, frame: TaskFrame, anchor_x: float) -> ET.Element:
    pos = frame.point_to_world(np.array(spec.pos) + np.array([anchor_x, 0.0, 0.0]))
    attrs = {"pos": _fmt(pos), "dir": _fmt(frame.to_world(spec.dir)), "diffuse": _fmt(spec.diffuse),
             "ambient": _fmt(spec.ambient), "specular": _fmt(spec.specular),
             "directional": str(spec.directional).lower(), "castshadow": str(spec.castshadow).lower()}
    if not spec.directional:
        attrs.update(cutoff=_fmt(spec.cutoff), exponent=_fmt(spec.exponent))
    return ET.Element("light", attrs)


def set_lights(root: ET.Element, worldbody: ET.Element, style: Style, frame: TaskFrame, anchor_x: float) -> None:
    """Replace the world's lights with the style's set-up and set the headlight."""
    for light in worldbody.findall("light"):
        worldbody.remove(light)
    for i, spec in enumerate(style.lighting.lights):
        light = _light_element(spec, frame, anchor_x)
        light.set("name", f"{PREFIX}light{i}")
        worldbody.insert(i, light)
    visual = root.find("visual")
    if visual is None:
        visual = ET.SubElement(root, "visual")
    head = visual.find("headlight")
    if head is None:
        head = ET.SubElement(visual, "headlight")
    ambient, diffuse, specular = style.lighting.headlight
    head.attrib.update(ambient=_fmt([ambient] * 3), diffuse=_fmt([diffuse] * 3), specular=_fmt([specular] * 3))


def prune_assets(root: ET.Element, asset: ET.Element) -> None:
    """Drop materials no element uses and textures no material uses (the arena's replaced ones)."""
    used = {el.get("material") for el in root.iter() if el.get("material")}
    for mat in asset.findall("material"):
        if mat.get("name") not in used:
            asset.remove(mat)
    used_tex = {m.get("texture") for m in asset.findall("material")}
    for tex in asset.findall("texture"):
        if tex.get("type") != "skybox" and tex.get("name") not in used_tex:
            asset.remove(tex)


def apply_style(model, style: Style, classes: dict[str, str], frame: TaskFrame, anchor_x: float) -> dict[str, str]:
    """Style an assembled robosuite model (``model.root``, ``.asset``, ``.worldbody``) in place.

    ``anchor_x`` is the robot's x in the task frame (lights are placed around it). Returns the
    role given to each fixture geom.
    """
    add_materials(model.asset, style)
    roles = style_fixtures(model.worldbody, classes, style)
    style_arena(model.worldbody)
    set_lights(model.root, model.worldbody, style, frame, anchor_x)
    prune_assets(model.root, model.asset)
    return roles
