"""Per-case appearance: a kitchen style, its palette, a texture per surface, and a light set-up.

:func:`draw_style` is a pure function of the case (its own random stream, independent of the
layout's): one of RoboCasa's 12 kitchen styles (``kitchen_styles/*.yaml``: cabinet colour and
finish, counter top, floor, wall, handle finish), the colours jittered per case, a texture family
per surface (wood- and marble-like images from :mod:`clo.sim.textures`; MuJoCo's builtin
checker, gradient and noise; a flat colour only sometimes) and a light set-up
(:mod:`clo.sim.lighting`). :mod:`clo.sim.styling` writes a Style into a scene's MJCF.

No target is given a colour of its own: handles, knobs, buttons and faucet parts share the style's
metal material (basins, burner rings, nozzles have it too) or, in some cases, the cabinet panel's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clo.sim import textures
from clo.sim.cases import Case
from clo.sim.lighting import Lighting, draw_lighting

STYLE_STREAM = 0x5717E   # tags the appearance stream of a case (independent of the layout's)
STYLES = ("industrial", "scandinavian", "coastal", "modern_1", "modern_2", "traditional_1",
          "traditional_2", "farmhouse", "rustic", "mediterranean", "transitional_1", "transitional_2")
FAMILIES = ("wood", "marble", "checker", "gradient", "noise", "flat")
ROLES = ("panel", "counter", "wall", "floor", "metal", "appliance", "dark", "interior", "neutral")
PREFERRED_P = 0.6        # a surface takes its style's family with this probability

# Families a surface may take when it does not take its style's (with weights).
ALTERNATIVES = {
    "panel": {"wood": 3, "noise": 3, "gradient": 2, "flat": 1},
    "counter": {"marble": 3, "noise": 3, "wood": 2, "checker": 2, "gradient": 1, "flat": 1},
    "wall": {"checker": 3, "noise": 3, "marble": 1, "wood": 1, "gradient": 1, "flat": 1},
    "floor": {"wood": 3, "checker": 3, "marble": 1, "noise": 2},
    "metal": {"noise": 2, "gradient": 2, "flat": 1},
    "appliance": {"noise": 2, "gradient": 2, "flat": 1},
    "dark": {"gradient": 1, "flat": 2},     # glass and black plastic: no speckles
    "interior": {"wood": 2, "noise": 2, "flat": 1},
    "neutral": {"noise": 1, "flat": 1},
}
# Texture repeats per metre (texuniform): about 0.5-1 m of wood or stone per image, tiles of 8-20 cm.
REPEAT = {"wood": (1.0, 2.0), "marble": (0.8, 1.6), "checker": (2.5, 6.0), "gradient": (0.4, 1.0),
          "noise": (1.0, 3.0), "flat": (1.0, 1.0)}
REPEAT_SCALE = {"floor": 0.6}   # floor tiles and boards come larger
# (specular, shininess) ranges per surface.
FINISH = {"panel": ((0.05, 0.3), (0.1, 0.4)), "counter": ((0.2, 0.6), (0.3, 0.8)),
          "wall": ((0.02, 0.15), (0.05, 0.2)), "floor": ((0.05, 0.3), (0.1, 0.5)),
          "metal": ((0.5, 0.9), (0.6, 0.95)), "appliance": ((0.3, 0.6), (0.4, 0.8)),
          "dark": ((0.5, 0.8), (0.6, 0.9)), "interior": ((0.02, 0.1), (0.05, 0.2)),
          "neutral": ((0.1, 0.3), (0.2, 0.4))}

Rgb = tuple[float, float, float]


@dataclass(frozen=True)
class Palette:
    """A style's colours (and preferred family) per surface, after RoboCasa's kitchen_styles."""

    panel: tuple[Rgb, str]
    counter: tuple[Rgb, str]
    wall: tuple[Rgb, str]
    floor: tuple[Rgb, str]
    metal: Rgb                  # handle finish: chrome, brass, dark grey, black
    appliance: tuple[str, ...]  # appliance finishes this style uses (APPLIANCE)
    matching_handles: float     # probability that handles take the panel material


APPLIANCE = {"steel": (0.62, 0.63, 0.65), "black": (0.12, 0.12, 0.13), "white": (0.90, 0.90, 0.88)}
CHROME, BRASS, DARK_GREY, BLACK = (0.78, 0.79, 0.81), (0.76, 0.60, 0.30), (0.28, 0.28, 0.30), (0.10, 0.10, 0.11)
PALETTES = {
    "industrial": Palette(((0.52, 0.53, 0.55), "noise"), ((0.62, 0.62, 0.63), "marble"),
                          ((0.60, 0.30, 0.22), "checker"), ((0.55, 0.55, 0.53), "checker"),
                          DARK_GREY, ("steel", "black"), 0.1),
    "scandinavian": Palette(((0.93, 0.93, 0.91), "flat"), ((0.86, 0.85, 0.81), "noise"),
                            ((0.95, 0.95, 0.94), "checker"), ((0.82, 0.70, 0.54), "wood"),
                            CHROME, ("white", "steel"), 0.4),
    "coastal": Palette(((0.16, 0.25, 0.42), "gradient"), ((0.92, 0.92, 0.90), "marble"),
                       ((0.94, 0.94, 0.92), "checker"), ((0.84, 0.79, 0.68), "checker"),
                       BRASS, ("white", "steel"), 0.1),
    "modern_1": Palette(((0.42, 0.50, 0.58), "flat"), ((0.95, 0.95, 0.94), "noise"),
                        ((0.90, 0.89, 0.87), "marble"), ((0.78, 0.64, 0.46), "wood"),
                        DARK_GREY, ("steel", "black"), 0.4),
    "modern_2": Palette(((0.22, 0.23, 0.25), "noise"), ((0.94, 0.94, 0.93), "marble"),
                        ((0.16, 0.16, 0.17), "marble"), ((0.55, 0.38, 0.24), "wood"),
                        BRASS, ("black", "steel"), 0.2),
    "traditional_1": Palette(((0.92, 0.91, 0.87), "gradient"), ((0.93, 0.92, 0.90), "marble"),
                             ((0.86, 0.83, 0.78), "marble"), ((0.62, 0.42, 0.25), "wood"),
                             CHROME, ("steel", "white"), 0.1),
    "traditional_2": Palette(((0.42, 0.28, 0.18), "wood"), ((0.32, 0.30, 0.29), "noise"),
                             ((0.86, 0.82, 0.74), "checker"), ((0.50, 0.35, 0.22), "wood"),
                             DARK_GREY, ("steel", "black"), 0.1),
    "farmhouse": Palette(((0.62, 0.62, 0.60), "wood"), ((0.80, 0.80, 0.79), "marble"),
                         ((0.93, 0.92, 0.90), "checker"), ((0.58, 0.55, 0.50), "wood"),
                         BLACK, ("white", "steel"), 0.1),
    "rustic": Palette(((0.56, 0.66, 0.52), "noise"), ((0.62, 0.44, 0.27), "wood"),
                      ((0.72, 0.56, 0.38), "wood"), ((0.48, 0.33, 0.20), "wood"),
                      BLACK, ("steel", "black"), 0.1),
    "mediterranean": Palette(((0.68, 0.47, 0.29), "wood"), ((0.26, 0.25, 0.25), "marble"),
                             ((0.86, 0.60, 0.38), "checker"), ((0.78, 0.45, 0.26), "checker"),
                             BRASS, ("steel", "white"), 0.1),
    "transitional_1": Palette(((0.79, 0.80, 0.80), "gradient"), ((0.93, 0.93, 0.92), "marble"),
                              ((0.88, 0.87, 0.85), "marble"), ((0.32, 0.22, 0.15), "wood"),
                              BLACK, ("steel", "black"), 0.2),
    "transitional_2": Palette(((0.72, 0.73, 0.73), "noise"), ((0.70, 0.70, 0.71), "marble"),
                              ((0.94, 0.94, 0.93), "checker"), ((0.35, 0.24, 0.16), "wood"),
                              CHROME, ("steel", "white"), 0.2),
}


@dataclass(frozen=True)
class Surface:
    """The look of one surface role: a texture family, colours and a finish.

    ``rgb`` is the main colour (the tint of an image, a checker's first tile, a gradient's top, a
    noise ground); ``rgb2`` the second (other tile, gradient bottom, noise speckles). ``variant``
    picks the bank image (wood, marble); ``random`` is a noise texture's speckle density.
    """

    family: str
    rgb: Rgb
    rgb2: Rgb
    repeat: float
    specular: float
    shininess: float
    variant: int = 0
    random: float = 0.0


@dataclass(frozen=True)
class Style:
    name: str
    surfaces: dict[str, Surface]
    lighting: Lighting
    matching_handles: bool    # handles, knobs of cabinets and drawers take the panel material

    def variation(self) -> dict[str, str]:
        """``texture_family`` is the counter top's (the worktop every task's objects stand on)."""
        return {"style": self.name, "texture_family": self.surfaces["counter"].family,
                "light_setup": self.lighting.setup}


def _rgb(a) -> Rgb:
    return tuple(round(float(v), 4) for v in np.clip(a, 0.0, 1.0))


def jitter(rng: np.random.Generator, rgb) -> Rgb:
    """A per-case variant of a palette colour: brightness +-12 %, each channel +-5 %."""
    return _rgb(np.asarray(rgb) * rng.uniform(0.88, 1.12) * rng.uniform(0.95, 1.05, 3))


def _second_colour(rng: np.random.Generator, family: str, rgb: Rgb) -> Rgb:
    """Checker: a second tile or grout a shade off; gradient: darker; noise: darker or lighter speckles."""
    base = np.asarray(rgb)
    if family == "noise":
        return _rgb(base * rng.uniform(0.65, 0.85) if base.mean() > 0.35 else base + rng.uniform(0.12, 0.25))
    if family == "checker":   # tiles a shade apart, not a chessboard
        return _rgb(base * rng.uniform(0.72, 0.9) if base.mean() > 0.3 else base + rng.uniform(0.08, 0.18))
    return _rgb(base * rng.uniform(0.7, 0.85))


def pick_family(rng: np.random.Generator, role: str, preferred: str | None) -> str:
    if preferred is not None and rng.random() < PREFERRED_P:
        return preferred
    options = ALTERNATIVES[role]
    weights = np.array(list(options.values()), dtype=float)
    return list(options)[int(rng.choice(len(options), p=weights / weights.sum()))]


def draw_surface(rng: np.random.Generator, role: str, rgb, preferred: str | None = None) -> Surface:
    family = pick_family(rng, role, preferred)
    main = jitter(rng, rgb)
    (s0, s1), (h0, h1) = FINISH[role]
    return Surface(family=family, rgb=main, rgb2=_second_colour(rng, family, main),
                   repeat=round(float(rng.uniform(*REPEAT[family])) * REPEAT_SCALE.get(role, 1.0), 3),
                   specular=round(float(rng.uniform(s0, s1)), 3), shininess=round(float(rng.uniform(h0, h1)), 3),
                   variant=int(rng.integers(textures.VARIANTS)),
                   random=round(float(rng.uniform(0.08, 0.3)), 3))


def _surfaces(rng: np.random.Generator, p: Palette) -> dict[str, Surface]:
    finish = p.appliance[int(rng.integers(len(p.appliance)))]
    interior = np.asarray(p.panel[0]) * 0.5 + 0.5 * np.array([0.78, 0.66, 0.50])
    out = {role: draw_surface(rng, role, *getattr(p, role)) for role in ("panel", "counter", "wall", "floor")}
    out["metal"] = draw_surface(rng, "metal", p.metal)
    out["appliance"] = draw_surface(rng, "appliance", APPLIANCE[finish])
    out["dark"] = draw_surface(rng, "dark", (0.09, 0.09, 0.10))
    out["interior"] = draw_surface(rng, "interior", interior)
    out["neutral"] = draw_surface(rng, "neutral", (0.70, 0.70, 0.69))
    if all(s.family == "flat" for s in out.values()):   # never a flat-only scene
        out["counter"] = draw_surface(rng, "counter", p.counter[0], "marble")
    return out


def draw_style(case: Case) -> Style:
    """The case's appearance: a pure function of ``case.seed`` (no simulator)."""
    rng = np.random.default_rng(np.random.SeedSequence([case.seed, STYLE_STREAM]))
    name = STYLES[int(rng.integers(len(STYLES)))]
    palette = PALETTES[name]
    surfaces = _surfaces(rng, palette)
    matching = bool(rng.random() < palette.matching_handles)
    return Style(name=name, surfaces=surfaces, lighting=draw_lighting(rng), matching_handles=matching)
