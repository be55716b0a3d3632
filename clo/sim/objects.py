"""The object library: graspable objects, containers and cookware built from MJCF primitives.

Every object is one :class:`Category` (the RoboCasa category name that instructions use, e.g.
``apple``, ``mug``, ``cereal``, ``bottled_drink``): an envelope primitive with size ranges, an
optional composite shape recipe (a bottle with a neck and cap, a bottle lying on its side, a
carton with a gable top, a kettle, a cup on a saucer...; :mod:`clo.sim.object_parts`), density,
friction and a colour palette. Categories are grouped:

- by *kind* (what it is): ``mug``, ``cup``, ``bowl``, ``fruit``, ``vegetable``, ``can``, ``box``,
  ``bottle``, ``jar``, ``dairy``, ``baked``, ``utensil``, ``plate``, ``cookware``, ``cleaning``;
- by *role* (which tasks may use it): ``graspable`` (top-grasped and carried into a cabinet),
  ``washable`` (carried into a sink), ``sink_food`` (picked out of a sink onto a container; upright
  cylinders and boxes, since a primitive ball rolls off a flat plate), ``microwavable`` (on a plate
  inside a microwave), ``shelf`` / ``shelf_back`` (inside a wall cabinet), ``drawer`` (inside a
  drawer), ``distractor`` (on the counter), ``container`` (receptacles: plate, bowl), ``cookware``.

Grasps depend on yaw for boxes (the fingers close across the narrow side), lying bottles (across
the axis) and mugs (clear of the handle, whose angle is drawn over the full circle):
:mod:`clo.demos.grasp` plans them from :func:`grasp`. Graspable sections span at most
2 x :data:`GRIP_HALF_MAX` across the fingers (the Panda opens 8 cm). :func:`sample_object` draws
one object (category, size, colour, yaw, handle angle) with the case's ``rng``;
``fit_max``/``fit_min`` clip a draw to a space (envelope half extents). Colours come from
:data:`COLOURS`, each shared by several categories, so no object is known by its colour alone.
Masses follow from density x part volumes (most 0.02-0.25 kg; cookware up to ~1.6 kg). Sliding
frictions are 1.0 for everything the experts grasp or carry, 0.9 for cookware, 1.2 for sponges.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clo.sim.object_parts import GraspSection, grasp_section, part_radius_xy, part_volume, part_z_range
from clo.sim.object_parts import parts_of, tie_size
from clo.sim.spec import DEFAULT_FRICTION, ObjectSpec

YAW_RANGE = (-np.pi / 4, np.pi / 4)  # spec: object yaw U(-pi/4, pi/4) relative to the fixture
GRIPPER_OPENING = 0.08
GRIP_HALF_MAX = GRIPPER_OPENING / 2 - 0.006   # a graspable section's half width across the fingers

# ------------------------------------------------------------------ colours (RGBA)
# Every colour belongs to the palettes of several categories of different kinds, so no category
# is told apart by a flat colour of its own (tests check this).
COLOURS = {
    "red": (0.80, 0.18, 0.15), "green": (0.25, 0.60, 0.25), "blue": (0.20, 0.30, 0.80),
    "yellow": (0.95, 0.80, 0.20), "purple": (0.55, 0.30, 0.65), "orange": (0.95, 0.55, 0.15),
    "white": (0.95, 0.95, 0.92), "teal": (0.30, 0.72, 0.78), "cream": (0.92, 0.88, 0.78),
    "sky": (0.55, 0.70, 0.85), "terracotta": (0.85, 0.45, 0.40), "slate": (0.35, 0.45, 0.60),
    "steel": (0.70, 0.71, 0.73), "charcoal": (0.22, 0.22, 0.24), "brown": (0.55, 0.36, 0.20),
    "tan": (0.80, 0.60, 0.35), "pink": (0.95, 0.70, 0.75), "lime": (0.60, 0.78, 0.22),
}
BRIGHT = "red green blue yellow purple orange white teal"
CERAMIC = "white cream sky terracotta slate"
METAL = "steel red blue yellow"
GLASS = "green brown sky"
COOKWARE = "charcoal steel brown"
UTENSIL = "steel charcoal tan"
DAIRY = "white yellow sky pink"
BAKED = "tan brown pink"


@dataclass(frozen=True)
class Category:
    """One object category: an envelope primitive with size ranges, an optional shape recipe
    (:mod:`clo.sim.object_parts`), material and colours.

    ``size`` holds one (lo, hi) range per envelope size parameter: box (half x, half y, half z),
    cylinder (radius, half height), ball (radius). ``palette`` names :data:`COLOURS`.
    """

    name: str
    kind: str
    shape: str                              # box | cylinder | ball (the envelope)
    size: tuple[tuple[float, float], ...]
    density: float                          # kg/m^3
    palette: tuple = tuple(BRIGHT.split())
    friction: tuple[float, float, float] = DEFAULT_FRICTION
    handle: bool = False                    # mugs: a box handle, its angle drawn per object
    recipe: str | None = None               # a composite's shape recipe
    groups: frozenset = field(default_factory=frozenset)

    def half_extent_ranges(self) -> list[tuple[float, float]]:
        """(lo, hi) of the envelope's half extents (x, y, z) over the size ranges."""
        s = self.size
        if self.shape == "box":
            return [tuple(r) for r in s]
        if self.shape == "cylinder":
            return [tuple(s[0]), tuple(s[0]), tuple(s[1])]
        return [tuple(s[0])] * 3

    def clipped_size(self, fit_max=None, fit_min=None) -> list[tuple[float, float]] | None:
        """The size ranges clipped so the half extents lie in [fit_min, fit_max]; None if empty."""
        lo = np.zeros(3) if fit_min is None else np.asarray(fit_min, float)
        hi = np.full(3, np.inf) if fit_max is None else np.asarray(fit_max, float)
        dims = {"box": [[0], [1], [2]], "cylinder": [[0, 1], [2]], "ball": [[0, 1, 2]]}[self.shape]
        out = []
        for (a, b), idx in zip(self.size, dims, strict=True):
            a, b = max(a, float(lo[idx].max())), min(b, float(hi[idx].min()))
            if a > b + 1e-12:
                return None
            out.append((a, b))
        return out


def _cat(name, kind, shape, size, density, groups, palette=BRIGHT, **kw) -> Category:
    return Category(name, kind, shape, tuple(map(tuple, size)), density, palette=tuple(palette.split()),
                    groups=frozenset(groups.split()), **kw)


_COOK_FRICTION = (0.9, 0.005, 0.0001)
G_PICK = "graspable washable distractor"   # carried into a cabinet or a sink, and on counters
# Sizes in metres (envelope half sizes / radii). What is grasped closes the fingers across at most
# 2 x GRIP_HALF_MAX (a box's narrow side, a lying bottle's diameter, a bottle's neck); densities
# give masses near the real objects' where the grasp allows (a 0.2 kg mug, a 0.15 kg can); hollow
# things (cups, bowls) as solids of lower density.
CATEGORIES: dict[str, Category] = {c.name: c for c in [
    # drinkware and bottles
    _cat("cup", "cup", "cylinder", [(0.0285, 0.032), (0.042, 0.047)], 280.0,
         "graspable washable shelf shelf_back distractor", CERAMIC + " red green blue"),
    _cat("mug", "mug", "cylinder", [(0.031, 0.034), (0.042, 0.048)], 650.0,
         "graspable washable microwavable", CERAMIC + " " + BRIGHT, handle=True),
    _cat("coffee_cup", "cup", "cylinder", [(0.055, 0.062), (0.035, 0.040)], 300.0, "distractor", CERAMIC,
         recipe="coffee_cup"),
    _cat("bottle", "bottle", "cylinder", [(0.0257, 0.0285), (0.070, 0.076)], 300.0, "washable distractor",
         GLASS, recipe="bottle"),
    _cat("bottled_water", "bottle", "cylinder", [(0.030, 0.033), (0.090, 0.100)], 250.0, "distractor",
         "sky white blue", recipe="bottle"),
    # not "graspable": held by the neck, it tipped over as the leaning hand backed out of a cabinet
    _cat("condiment_bottle", "bottle", "cylinder", [(0.024, 0.028), (0.050, 0.058)], 500.0,
         "washable distractor", "red yellow brown green", recipe="bottle"),
    _cat("bottled_drink", "bottle", "box", [(0.075, 0.085), (0.026, 0.030), (0.026, 0.030)], 300.0, G_PICK,
         "green orange red sky brown lime", recipe="bottle_lying"),
    _cat("beer", "bottle", "box", [(0.085, 0.095), (0.027, 0.030), (0.027, 0.030)], 350.0, G_PICK,
         "brown green", recipe="bottle_lying"),
    _cat("wine", "bottle", "box", [(0.120, 0.130), (0.034, 0.037), (0.034, 0.037)], 300.0, "distractor",
         "green charcoal purple", recipe="bottle_lying"),
    _cat("jar", "jar", "cylinder", [(0.032, 0.036), (0.050, 0.060)], 500.0, "shelf shelf_back",
         GLASS + " white", recipe="jar"),
    # cans and boxes
    _cat("can", "can", "cylinder", [(0.0276, 0.031), (0.055, 0.058)], 420.0,
         "graspable washable shelf shelf_back distractor", METAL),
    _cat("canned_food", "can", "cylinder", [(0.0275, 0.029), (0.043, 0.045)], 600.0, "sink_food", METAL),
    _cat("box", "box", "box", [(0.026, 0.030), (0.022, 0.026), (0.040, 0.050)], 350.0,
         "graspable shelf shelf_back distractor"),
    _cat("boxed_food", "box", "box", [(0.042, 0.055), (0.020, 0.025), (0.035, 0.045)], 300.0,
         "graspable shelf distractor"),
    _cat("cereal", "box", "box", [(0.060, 0.075), (0.022, 0.028), (0.090, 0.110)], 150.0, "distractor"),
    _cat("boxed_drink", "box", "box", [(0.028, 0.032), (0.021, 0.025), (0.052, 0.060)], 400.0, G_PICK,
         "orange yellow green red white", recipe="carton"),
    _cat("milk", "dairy", "box", [(0.032, 0.035), (0.032, 0.035), (0.080, 0.090)], 300.0, "distractor",
         "white sky blue", recipe="carton"),
    _cat("chocolate", "box", "box", [(0.050, 0.060), (0.022, 0.026), (0.006, 0.008)], 900.0, "distractor",
         "brown purple red"),
    # fruit and vegetables
    _cat("apple", "fruit", "ball", [(0.031, 0.034)], 600.0, "washable microwavable distractor", "red lime yellow"),
    _cat("orange", "fruit", "ball", [(0.032, 0.034)], 600.0, "washable distractor", "orange yellow"),
    _cat("lemon", "fruit", "ball", [(0.0266, 0.028)], 600.0, "washable", "yellow lime"),
    _cat("lime", "fruit", "ball", [(0.023, 0.025)], 700.0, "washable distractor", "lime green"),
    _cat("peach", "fruit", "ball", [(0.030, 0.032)], 600.0, "washable", "pink orange"),
    _cat("kiwi", "fruit", "ball", [(0.024, 0.027)], 650.0, "washable", "brown tan"),
    _cat("pear", "fruit", "cylinder", [(0.030, 0.033), (0.045, 0.050)], 600.0, "distractor",
         "lime yellow green", recipe="pear"),
    _cat("tomato", "vegetable", "ball", [(0.028, 0.031)], 600.0, "microwavable", "red orange"),
    _cat("potato", "vegetable", "ball", [(0.028, 0.031)], 650.0, "microwavable", "tan brown"),
    _cat("onion", "vegetable", "ball", [(0.030, 0.034)], 600.0, "washable", "tan purple white"),
    _cat("garlic", "vegetable", "ball", [(0.018, 0.022)], 600.0, "distractor", "white cream"),
    _cat("bell_pepper", "vegetable", "cylinder", [(0.030, 0.033), (0.035, 0.042)], 400.0,
         "washable distractor", "red green yellow orange", recipe="bell_pepper"),
    _cat("mushroom", "vegetable", "cylinder", [(0.025, 0.030), (0.022, 0.027)], 500.0, "distractor",
         "cream tan brown", recipe="mushroom"),
    # packaged and baked food
    _cat("yogurt", "dairy", "cylinder", [(0.0265, 0.029), (0.033, 0.040)], 500.0, "graspable sink_food", DAIRY),
    _cat("cheese", "dairy", "box", [(0.0285, 0.035), (0.023, 0.030), (0.020, 0.025)], 600.0,
         "sink_food microwavable", "yellow orange"),
    _cat("butter", "dairy", "box", [(0.0266, 0.028), (0.021, 0.022), (0.024, 0.025)], 600.0, "sink_food",
         "white yellow"),
    _cat("tofu", "dairy", "box", [(0.0285, 0.030), (0.0266, 0.028), (0.025, 0.026)], 500.0, "sink_food",
         "white cream"),
    _cat("cupcake", "baked", "cylinder", [(0.0275, 0.029), (0.0266, 0.028)], 400.0, "sink_food", BAKED),
    _cat("bread", "baked", "box", [(0.040, 0.045), (0.030, 0.035), (0.022, 0.025)], 250.0, "microwavable",
         "tan brown"),
    _cat("donut", "baked", "cylinder", [(0.040, 0.048), (0.012, 0.015)], 300.0, "distractor", BAKED),
    # utensils (thin boxes, in drawers)
    _cat("spoon", "utensil", "box", [(0.065, 0.070), (0.011, 0.012), (0.008, 0.008)], 800.0, "drawer", UTENSIL),
    _cat("fork", "utensil", "box", [(0.062, 0.066), (0.013, 0.014), (0.008, 0.008)], 800.0, "drawer", UTENSIL),
    _cat("spatula", "utensil", "box", [(0.075, 0.080), (0.019, 0.020), (0.010, 0.010)], 800.0, "drawer", UTENSIL),
    _cat("knife", "utensil", "box", [(0.072, 0.076), (0.010, 0.010), (0.008, 0.008)], 800.0, "drawer", UTENSIL),
    _cat("ladle", "utensil", "box", [(0.095, 0.105), (0.028, 0.032), (0.014, 0.016)], 700.0, "distractor",
         UTENSIL, recipe="ladle"),
    # cleaning
    _cat("sponge", "cleaning", "box", [(0.040, 0.045), (0.028, 0.030), (0.012, 0.015)], 150.0, "distractor",
         "yellow green blue lime", friction=(1.2, 0.005, 0.0001)),
    _cat("bar_soap", "cleaning", "box", [(0.034, 0.040), (0.022, 0.025), (0.012, 0.015)], 900.0, "distractor",
         "white pink sky green"),
    _cat("spray", "cleaning", "cylinder", [(0.030, 0.035), (0.090, 0.100)], 300.0, "distractor",
         "blue green white teal", recipe="spray"),
    _cat("soap_dispenser", "cleaning", "cylinder", [(0.028, 0.032), (0.070, 0.080)], 500.0, "distractor",
         "white teal pink cream", recipe="soap_dispenser"),
    # containers (flat cylinders without a rim)
    _cat("plate", "plate", "cylinder", [(0.065, 0.115), (0.008, 0.010)], 600.0, "container", CERAMIC),
    _cat("bowl", "bowl", "cylinder", [(0.060, 0.095), (0.022, 0.025)], 600.0, "container shelf", CERAMIC),
    # cookware (not grasped)
    _cat("pan", "cookware", "cylinder", [(0.085, 0.100), (0.018, 0.025)], 700.0, "cookware", COOKWARE,
         friction=_COOK_FRICTION),
    _cat("pot", "cookware", "cylinder", [(0.075, 0.090), (0.045, 0.060)], 700.0, "cookware", COOKWARE,
         friction=_COOK_FRICTION),
    _cat("kettle", "cookware", "cylinder", [(0.060, 0.070), (0.080, 0.090)], 350.0, "distractor",
         "steel charcoal red white", friction=_COOK_FRICTION, recipe="kettle"),
    _cat("teapot", "cookware", "cylinder", [(0.055, 0.065), (0.060, 0.070)], 350.0, "distractor", CERAMIC,
         friction=_COOK_FRICTION, recipe="teapot"),
]}

KINDS: dict[str, list[str]] = {}
GROUPS: dict[str, list[str]] = {}
for _c in CATEGORIES.values():
    KINDS.setdefault(_c.kind, []).append(_c.name)
    for _g in sorted(_c.groups):
        GROUPS.setdefault(_g, []).append(_c.name)


def resolve(key: str) -> list[str]:
    """Category names for a category, kind or group name (in that order of precedence)."""
    if key in CATEGORIES:
        return [key]
    if key in KINDS:
        return list(KINDS[key])
    if key in GROUPS:
        return list(GROUPS[key])
    raise KeyError(f"unknown object category, kind or group {key!r}; categories: {sorted(CATEGORIES)}, "
                   f"kinds: {sorted(KINDS)}, groups: {sorted(GROUPS)}")


def category_phrase(category: str) -> str:
    """How an instruction names a category: RoboCasa's language uses words, ``bottled drink``."""
    return category.replace("_", " ")


def sample_object(rng: np.random.Generator, key: str, name: str | None = None, *, pos=None,
                  yaw: float | None = None, yaw_range=YAW_RANGE, fit_max=None, fit_min=None,
                  exclude=(), handle_angle: float | None = None) -> ObjectSpec:
    """Draw one object from a category, kind or group with ``rng``.

    The category is uniform over ``resolve(key)`` (less ``exclude``, and less categories whose size
    ranges cannot meet ``fit_max``/``fit_min``: the envelope's half extents (x, y, z)), then each
    size parameter is uniform in its (clipped) range, the colour uniform over the palette, the yaw
    uniform in ``yaw_range`` unless ``yaw`` is given, and a handle's angle in the object frame
    uniform over the full circle unless ``handle_angle`` is given. ``name`` defaults to
    ``obj_{category}``. ``pos`` defaults to the origin (place it afterwards).
    """
    names = [c for c in resolve(key) if c not in set(exclude)]
    fits = [(c, CATEGORIES[c].clipped_size(fit_max, fit_min)) for c in names]
    fits = [(c, s) for c, s in fits if s is not None]
    if not fits:
        raise ValueError(f"no object in {key!r} fits half extents in [{fit_min}, {fit_max}]")
    cname, ranges = fits[int(rng.integers(len(fits)))]
    cat = CATEGORIES[cname]
    size = tie_size(cat.recipe, [float(rng.uniform(a, b)) for a, b in ranges])
    rgba = [*COLOURS[cat.palette[int(rng.integers(len(cat.palette)))]], 1.0]
    if yaw is None:
        yaw = float(rng.uniform(*yaw_range))
    handle = None
    if cat.handle:
        handle = float(rng.uniform(-np.pi, np.pi)) if handle_angle is None else float(handle_angle)
    return ObjectSpec(name=name or f"obj_{cname}", category=cname, shape=cat.shape, size=size, rgba=rgba,
                      pos=[0.0, 0.0, 0.0] if pos is None else [float(v) for v in pos], yaw=float(yaw),
                      density=cat.density, friction=list(cat.friction), handle=handle, recipe=cat.recipe)


# ------------------------------------------------------------------ geometry of a spec
def half_extents(shape: str, size) -> np.ndarray:
    """Half sizes of the envelope's bounding box in its own frame (without a mug's handle)."""
    if shape == "box":
        return np.asarray(size[:3], dtype=float)
    if shape == "cylinder":
        return np.array([size[0], size[0], size[1]], dtype=float)
    return np.full(3, float(size[0]))


def parts(spec: ObjectSpec):
    """The spec's primitives (:class:`clo.sim.object_parts.Part`), in the object frame."""
    return parts_of(spec.shape, spec.size, spec.recipe, spec.handle)


def footprint_radius(spec: ObjectSpec) -> float:
    """Radius of a circle about the object's axis that covers its footprint at any yaw (handles,
    spouts and the like included)."""
    return max(part_radius_xy(p) for p in parts(spec))


def grasp(spec: ObjectSpec) -> GraspSection:
    """The section of the object the fingers close on (:func:`clo.sim.object_parts.grasp_section`)."""
    return grasp_section(spec.shape, spec.size, spec.recipe)


def graspable_width(spec: ObjectSpec) -> float:
    """The narrowest span the fingers can close across on the grasp section (m)."""
    g = grasp(spec)
    return 2.0 * (g.half_x if g.round else min(g.half_x, g.half_y))


def handle_direction(spec: ObjectSpec, yaw: float | None = None) -> np.ndarray | None:
    """Unit xy vector (the frame the yaw is in) from the mug's axis towards its handle."""
    if spec.handle is None:
        return None
    a = (spec.yaw if yaw is None else yaw) + spec.handle
    return np.array([np.cos(a), np.sin(a)])


def volume(spec: ObjectSpec) -> float:
    """Volume (m^3): the sum of the parts' (overlaps counted twice, as MuJoCo's mass does)."""
    return float(sum(part_volume(p) for p in parts(spec)))


def mass(spec: ObjectSpec) -> float:
    """Mass (kg): density x volume (what MuJoCo computes for the built object)."""
    return float(spec.density * volume(spec))


# ------------------------------------------------------------------ building
def build_object(spec: ObjectSpec):
    """A robosuite object for a spec, with a free joint at the envelope centre: a single primitive
    (geoms ``{name}_g0``, ``{name}_g0_vis``), or a composite of the recipe's parts (geoms
    ``{name}_{part}``: a mug's ``{name}_body`` and ``{name}_handle``)."""
    import clo.sim.quiet_robosuite  # noqa: F401
    from robosuite.models.objects import BallObject, BoxObject, CompositeObject, CylinderObject

    friction = list(spec.friction)
    ps = parts(spec)
    if spec.recipe is None and spec.handle is None:
        cls = {"box": BoxObject, "cylinder": CylinderObject, "ball": BallObject}[spec.shape]
        return cls(name=spec.name, size=spec.size, rgba=spec.rgba, density=spec.density, friction=friction,
                   duplicate_collision_geoms=True)
    r = footprint_radius(spec)
    zs = [part_z_range(p) for p in ps]
    hz = max(max(abs(a), abs(b)) for a, b in zs)
    return CompositeObject(
        name=spec.name, total_size=[r, r, hz], geom_types=[p.type for p in ps],
        geom_sizes=[list(p.size) for p in ps], geom_locations=[list(p.pos) for p in ps],
        geom_quats=[list(p.quat) for p in ps], geom_names=[p.name for p in ps],
        geom_rgbas=[spec.rgba] * len(ps), geom_frictions=[friction] * len(ps), density=spec.density,
        locations_relative_to_center=True)
