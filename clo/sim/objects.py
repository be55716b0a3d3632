"""The object library: graspable objects, containers and cookware built from MJCF primitives.

Every object is one :class:`Category` (the RoboCasa category name that instructions use, e.g.
``apple``, ``mug``, ``plate``) with a primitive shape, size ranges, density, friction and a colour
palette. Categories are grouped:

- by *kind* (what it is): ``mug``, ``cup``, ``bowl``, ``fruit``, ``vegetable``, ``can``, ``box``,
  ``bottle``, ``jar``, ``dairy``, ``baked``, ``utensil``, ``plate``, ``cookware``, ``cleaning``;
- by *role* (which tasks may use it): ``graspable`` (top-grasped and carried into a cabinet),
  ``washable`` (carried into a sink), ``sink_food`` (picked out of a sink onto a container; upright
  cylinders and boxes, since a primitive ball rolls off a flat plate), ``microwavable`` (on a plate
  inside a microwave), ``shelf`` / ``shelf_back`` (inside a wall cabinet), ``drawer`` (inside a
  drawer), ``distractor`` (on the counter), ``container`` (receptacles: plate, bowl), ``cookware``.

:func:`sample_object` draws one object (category, size, colour, yaw) from a category, kind or
group name with the case's ``rng``. Sizes: graspable categories stay 5.1-6.8 cm across (the Panda
gripper opens 8 cm); ``fit_max``/``fit_min`` clip a draw to a space (bounding-box half extents),
e.g. a plate that fits inside a microwave. Mugs carry a box handle (a spec's ``handle`` is its
angle in the mug frame, :data:`MUG_HANDLE_ANGLE` by default). Masses follow from density x
primitive volume (most 0.02-0.25 kg; cookware up to ~1.6 kg). Sliding frictions are 1.0 for
everything the experts grasp or carry, 0.9 for cookware, 1.2 for sponges (MuJoCo's default
torsional/rolling terms).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from clo.sim.spec import DEFAULT_FRICTION, ObjectSpec

MUG_HANDLE_ANGLE = -np.pi / 2      # default handle direction in the mug frame (about z, from +x):
                                    # towards the robot at yaw 0, so U(-pi/4, pi/4) keeps it +-45 deg
                                    # from -y, clear of fingers that close along x
MUG_HANDLE = (0.014, 0.006)         # handle half sizes: radial, thickness (height 0.55 x half height)
YAW_RANGE = (-np.pi / 4, np.pi / 4)  # spec: object yaw U(-pi/4, pi/4) relative to the fixture
GRIPPER_OPENING = 0.08

# ------------------------------------------------------------------ palettes (RGBA)
BRIGHT = [[0.8, 0.2, 0.2, 1], [0.2, 0.6, 0.2, 1], [0.2, 0.3, 0.8, 1], [0.9, 0.7, 0.1, 1],
          [0.6, 0.3, 0.7, 1], [0.9, 0.5, 0.2, 1], [0.95, 0.95, 0.92, 1], [0.3, 0.75, 0.8, 1]]
CERAMIC = [[0.95, 0.95, 0.93, 1], [0.92, 0.88, 0.78, 1], [0.55, 0.70, 0.85, 1], [0.85, 0.45, 0.40, 1],
           [0.35, 0.45, 0.60, 1]]
METAL = [[0.70, 0.71, 0.73, 1], [0.80, 0.20, 0.20, 1], [0.20, 0.40, 0.75, 1], [0.90, 0.75, 0.20, 1]]
GLASS = [[0.30, 0.60, 0.35, 1], [0.55, 0.35, 0.20, 1], [0.75, 0.85, 0.90, 1]]
COOKWARE = [[0.25, 0.25, 0.27, 1], [0.55, 0.56, 0.58, 1], [0.45, 0.20, 0.12, 1]]
UTENSIL = [[0.75, 0.76, 0.78, 1], [0.20, 0.20, 0.22, 1], [0.85, 0.55, 0.25, 1]]
APPLE = [[0.80, 0.12, 0.10, 1], [0.55, 0.75, 0.20, 1], [0.90, 0.80, 0.25, 1]]
ORANGE = [[0.95, 0.55, 0.10, 1], [0.98, 0.62, 0.18, 1]]
LEMON = [[0.97, 0.88, 0.25, 1], [0.90, 0.92, 0.35, 1]]
PEACH = [[0.98, 0.70, 0.50, 1], [0.95, 0.60, 0.45, 1]]
TOMATO = [[0.85, 0.15, 0.10, 1], [0.95, 0.30, 0.15, 1]]
POTATO = [[0.72, 0.58, 0.38, 1], [0.62, 0.48, 0.30, 1]]
DAIRY = [[0.98, 0.96, 0.88, 1], [0.95, 0.85, 0.45, 1], [0.60, 0.80, 0.95, 1], [0.95, 0.70, 0.75, 1]]
BAKED = [[0.80, 0.58, 0.32, 1], [0.62, 0.40, 0.22, 1], [0.95, 0.75, 0.80, 1]]
SPONGE = [[0.95, 0.85, 0.20, 1], [0.30, 0.70, 0.35, 1], [0.35, 0.55, 0.90, 1]]


@dataclass(frozen=True)
class Category:
    """One object category: a primitive shape with size ranges, material and colours.

    ``size`` holds one (lo, hi) range per primitive size parameter: box (half x, half y, half z),
    cylinder (radius, half height), ball (radius).
    """

    name: str
    kind: str
    shape: str                              # box | cylinder | ball
    size: tuple[tuple[float, float], ...]
    density: float                          # kg/m^3
    palette: tuple = tuple(map(tuple, BRIGHT))
    friction: tuple[float, float, float] = DEFAULT_FRICTION
    handle: float | None = None             # mugs: a box handle at this angle in the object frame
    groups: frozenset = field(default_factory=frozenset)

    def half_extent_ranges(self) -> list[tuple[float, float]]:
        """(lo, hi) of the bounding-box half extents (x, y, z) over the size ranges (body only)."""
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


def _cat(name, kind, shape, size, density, groups, **kw) -> Category:
    if "palette" in kw:
        kw["palette"] = tuple(map(tuple, kw["palette"]))
    return Category(name, kind, shape, tuple(map(tuple, size)), density, groups=frozenset(groups), **kw)


# Sizes in metres (half sizes / radii). Graspable footprints: radius <= 0.034, box half <= 0.030
# on the axis the fingers close across. Densities give masses near the real objects' where the
# grasp allows (a 0.2 kg mug, a 0.15 kg can); hollow things (cups, bowls) as solids of lower density.
CATEGORIES: dict[str, Category] = {c.name: c for c in [
    # drinkware
    _cat("cup", "cup", "cylinder", [(0.0285, 0.032), (0.042, 0.047)], 280.0,
         {"graspable", "washable", "shelf", "shelf_back", "distractor"}, palette=CERAMIC + BRIGHT[:3]),
    _cat("mug", "mug", "cylinder", [(0.031, 0.034), (0.042, 0.048)], 650.0,
         {"graspable", "washable", "microwavable"}, palette=CERAMIC + BRIGHT, handle=MUG_HANDLE_ANGLE),
    _cat("bottle", "bottle", "cylinder", [(0.0257, 0.0285), (0.070, 0.076)], 300.0,
         {"washable", "distractor"}, palette=GLASS),
    _cat("jar", "jar", "cylinder", [(0.032, 0.036), (0.050, 0.060)], 500.0,
         {"shelf", "shelf_back"}, palette=GLASS + DAIRY[:1]),
    # cans and boxes
    _cat("can", "can", "cylinder", [(0.0276, 0.031), (0.055, 0.058)], 420.0,
         {"graspable", "washable", "shelf", "shelf_back", "distractor"}, palette=METAL),
    _cat("canned_food", "can", "cylinder", [(0.0275, 0.029), (0.043, 0.045)], 600.0,
         {"sink_food"}, palette=METAL),
    _cat("box", "box", "box", [(0.026, 0.030), (0.022, 0.026), (0.040, 0.050)], 350.0,
         {"graspable", "shelf", "shelf_back", "distractor"}, palette=BRIGHT),
    # fruit and vegetables (balls)
    _cat("apple", "fruit", "ball", [(0.031, 0.034)], 600.0,
         {"washable", "microwavable", "distractor"}, palette=APPLE),
    _cat("orange", "fruit", "ball", [(0.032, 0.034)], 600.0, {"washable", "distractor"}, palette=ORANGE),
    _cat("lemon", "fruit", "ball", [(0.0266, 0.028)], 600.0, {"washable"}, palette=LEMON),
    _cat("peach", "fruit", "ball", [(0.030, 0.032)], 600.0, {"washable"}, palette=PEACH),
    _cat("tomato", "vegetable", "ball", [(0.028, 0.031)], 600.0, {"microwavable"}, palette=TOMATO),
    _cat("potato", "vegetable", "ball", [(0.028, 0.031)], 650.0, {"microwavable"}, palette=POTATO),
    # packaged and baked food
    _cat("yogurt", "dairy", "cylinder", [(0.0265, 0.029), (0.033, 0.040)], 500.0,
         {"graspable", "sink_food"}, palette=DAIRY),
    _cat("cheese", "dairy", "box", [(0.0285, 0.035), (0.023, 0.030), (0.020, 0.025)], 600.0,
         {"sink_food", "microwavable"}, palette=DAIRY[1:2] + [[0.98, 0.80, 0.30, 1]]),
    _cat("butter", "dairy", "box", [(0.0266, 0.028), (0.021, 0.022), (0.024, 0.025)], 600.0,
         {"sink_food"}, palette=DAIRY[:2]),
    _cat("tofu", "dairy", "box", [(0.0285, 0.030), (0.0266, 0.028), (0.025, 0.026)], 500.0,
         {"sink_food"}, palette=DAIRY[:1]),
    _cat("cupcake", "baked", "cylinder", [(0.0275, 0.029), (0.0266, 0.028)], 400.0,
         {"sink_food"}, palette=BAKED),
    _cat("bread", "baked", "box", [(0.040, 0.045), (0.030, 0.035), (0.022, 0.025)], 250.0,
         {"microwavable"}, palette=BAKED[:2]),
    # utensils (thin boxes, in drawers)
    _cat("spoon", "utensil", "box", [(0.065, 0.070), (0.011, 0.012), (0.008, 0.008)], 800.0,
         {"drawer"}, palette=UTENSIL),
    _cat("fork", "utensil", "box", [(0.062, 0.066), (0.013, 0.014), (0.008, 0.008)], 800.0,
         {"drawer"}, palette=UTENSIL),
    _cat("spatula", "utensil", "box", [(0.075, 0.080), (0.019, 0.020), (0.010, 0.010)], 800.0,
         {"drawer"}, palette=UTENSIL),
    _cat("knife", "utensil", "box", [(0.072, 0.076), (0.010, 0.010), (0.008, 0.008)], 800.0,
         {"drawer"}, palette=UTENSIL),
    # cleaning
    _cat("sponge", "cleaning", "box", [(0.040, 0.045), (0.028, 0.030), (0.012, 0.015)], 150.0,
         {"distractor"}, palette=SPONGE, friction=(1.2, 0.005, 0.0001)),
    # containers (flat cylinders without a rim)
    _cat("plate", "plate", "cylinder", [(0.065, 0.115), (0.008, 0.010)], 600.0,
         {"container"}, palette=CERAMIC),
    _cat("bowl", "bowl", "cylinder", [(0.060, 0.095), (0.022, 0.025)], 600.0,
         {"container", "shelf"}, palette=CERAMIC),
    # cookware (not grasped)
    _cat("pan", "cookware", "cylinder", [(0.085, 0.100), (0.018, 0.025)], 700.0,
         {"cookware"}, palette=COOKWARE, friction=(0.9, 0.005, 0.0001)),
    _cat("pot", "cookware", "cylinder", [(0.075, 0.090), (0.045, 0.060)], 700.0,
         {"cookware"}, palette=COOKWARE, friction=(0.9, 0.005, 0.0001)),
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


def sample_object(rng: np.random.Generator, key: str, name: str | None = None, *, pos=None,
                  yaw: float | None = None, yaw_range=YAW_RANGE, fit_max=None, fit_min=None,
                  exclude=(), handle_angle: float | None = None) -> ObjectSpec:
    """Draw one object from a category, kind or group with ``rng``.

    The category is uniform over ``resolve(key)`` (less ``exclude``, and less categories whose size
    ranges cannot meet ``fit_max``/``fit_min``: bounding-box half extents (x, y, z) of the body),
    then each size parameter is uniform in its (clipped) range, the colour uniform over the
    palette, the yaw uniform in ``yaw_range`` unless ``yaw`` is given. ``name`` defaults to
    ``obj_{category}``. ``pos`` defaults to the origin (place it afterwards). ``handle_angle``
    overrides a handled category's handle angle (in the object frame).
    """
    names = [c for c in resolve(key) if c not in set(exclude)]
    fits = [(c, CATEGORIES[c].clipped_size(fit_max, fit_min)) for c in names]
    fits = [(c, s) for c, s in fits if s is not None]
    if not fits:
        raise ValueError(f"no object in {key!r} fits half extents in [{fit_min}, {fit_max}]")
    cname, ranges = fits[int(rng.integers(len(fits)))]
    cat = CATEGORIES[cname]
    size = [float(rng.uniform(a, b)) for a, b in ranges]
    rgba = [float(v) for v in cat.palette[int(rng.integers(len(cat.palette)))]]
    if yaw is None:
        yaw = float(rng.uniform(*yaw_range))
    return ObjectSpec(name=name or f"obj_{cname}", category=cname, shape=cat.shape, size=size, rgba=rgba,
                      pos=[0.0, 0.0, 0.0] if pos is None else [float(v) for v in pos], yaw=float(yaw),
                      density=cat.density, friction=list(cat.friction),
                      handle=None if cat.handle is None else float(cat.handle if handle_angle is None
                                                                    else handle_angle))


# ------------------------------------------------------------------ geometry of a spec
def half_extents(shape: str, size) -> np.ndarray:
    """Half sizes of a primitive's bounding box in its own frame (the body, without a handle)."""
    if shape == "box":
        return np.asarray(size[:3], dtype=float)
    if shape == "cylinder":
        return np.array([size[0], size[0], size[1]], dtype=float)
    return np.full(3, float(size[0]))


def footprint_radius(spec: ObjectSpec) -> float:
    """Radius of a circle that covers the object's footprint at any yaw (handle included)."""
    h = half_extents(spec.shape, spec.size)
    r = float(np.hypot(h[0], h[1])) if spec.shape == "box" else float(h[0])
    if spec.handle is not None:
        r += 2 * MUG_HANDLE[0] - 0.003
    return r


def handle_direction(spec: ObjectSpec, yaw: float | None = None) -> np.ndarray | None:
    """World xy unit vector from the mug's axis towards its handle at body yaw ``yaw``."""
    if spec.handle is None:
        return None
    a = (spec.yaw if yaw is None else yaw) + spec.handle
    return np.array([np.cos(a), np.sin(a)])


def volume(spec: ObjectSpec) -> float:
    """Volume of the body primitive (m^3), without a handle."""
    s = spec.size
    if spec.shape == "box":
        return 8.0 * s[0] * s[1] * s[2]
    if spec.shape == "cylinder":
        return np.pi * s[0] ** 2 * 2.0 * s[1]
    return 4.0 / 3.0 * np.pi * s[0] ** 3


def mass(spec: ObjectSpec) -> float:
    """Approximate mass (kg): density x body volume."""
    return float(spec.density * volume(spec))


# ------------------------------------------------------------------ building
def build_object(spec: ObjectSpec):
    """A robosuite object for a spec: one primitive (geoms ``{name}_g0``, ``{name}_g0_vis``), or for
    a mug a cylinder body plus a box handle (geoms ``{name}_body``, ``{name}_handle``); a free
    joint at the body centre either way."""
    import clo.sim.quiet_robosuite  # noqa: F401
    from robosuite.models.objects import BallObject, BoxObject, CompositeObject, CylinderObject

    friction = list(spec.friction)
    if spec.handle is not None:
        r, hh = spec.size
        hl, ht = MUG_HANDLE
        hz, ang = 0.55 * hh, float(spec.handle)
        c, s_ = np.cos(ang), np.sin(ang)
        hc = r + hl - 0.003
        quat = [np.cos(ang / 2), 0.0, 0.0, np.sin(ang / 2)]
        return CompositeObject(
            name=spec.name, total_size=[r + 2 * hl, r + 2 * hl, hh],
            geom_types=["cylinder", "box"], geom_sizes=[[r, hh], [hl, ht, hz]],
            geom_locations=[[0, 0, 0], [hc * c, hc * s_, -0.15 * hh]], geom_quats=[[1, 0, 0, 0], quat],
            geom_names=["body", "handle"], geom_rgbas=[spec.rgba, spec.rgba],
            geom_frictions=[friction] * 2, density=spec.density, locations_relative_to_center=True)
    cls = {"box": BoxObject, "cylinder": CylinderObject, "ball": BallObject}[spec.shape]
    return cls(name=spec.name, size=spec.size, rgba=spec.rgba, density=spec.density, friction=friction,
               duplicate_collision_geoms=True)
