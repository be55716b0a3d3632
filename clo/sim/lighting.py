"""Light set-ups for the kitchen scenes: which lights, where, how bright, how warm.

A set-up is drawn per case (:func:`draw_lighting`) and placed in the task frame relative to the
robot's position along the counter run, so it lights the workspace at any world yaw. Rendering is
software (Mesa), so a set-up has at most four lights and at most one that casts shadows (shadows
are only drawn where a renderer turns them on; the policy cameras keep them off). The headlight,
which moves with the camera, is part of the set-up too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LIGHT_SETUPS = ("overhead_daylight", "warm_pendants", "window_side", "dim_evening", "bright_studio")
MAX_LIGHTS = 4
NEUTRAL = np.array([1.0, 1.0, 1.0])
WARM = np.array([1.0, 0.84, 0.64])
COOL = np.array([0.86, 0.92, 1.0])

Vec = tuple[float, float, float]


@dataclass(frozen=True)
class LightSpec:
    """One MJCF light; ``pos`` and ``dir`` in the task frame, ``pos[0]`` relative to the robot's x."""

    pos: Vec
    dir: Vec
    diffuse: Vec
    ambient: Vec = (0.0, 0.0, 0.0)
    specular: Vec = (0.1, 0.1, 0.1)
    directional: bool = False
    castshadow: bool = False
    cutoff: float = 60.0       # spot cone half angle (degrees)
    exponent: float = 2.0      # spot fall-off towards the cone's edge


@dataclass(frozen=True)
class Lighting:
    setup: str
    lights: tuple[LightSpec, ...]
    headlight: tuple[float, float, float]   # ambient, diffuse, specular (grey levels)


def _vec(a) -> Vec:
    return tuple(round(float(v), 4) for v in a)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _tint(rng: np.random.Generator, base: np.ndarray, level: float) -> Vec:
    """``base`` colour at ``level``, each channel jittered by a few percent."""
    return _vec(np.clip(base * level * rng.uniform(0.96, 1.04, 3), 0.0, 1.0))


def _overhead_daylight(rng: np.random.Generator) -> tuple[list[LightSpec], tuple]:
    sun = LightSpec(pos=(0.0, -0.5, 3.0), dir=_vec(_unit([rng.uniform(-0.4, 0.4), rng.uniform(0.1, 0.5), -1.0])),
                    diffuse=_tint(rng, NEUTRAL, rng.uniform(0.40, 0.55)), ambient=_tint(rng, NEUTRAL, 0.12),
                    specular=_tint(rng, NEUTRAL, 0.3), directional=True, castshadow=True)
    ceiling = LightSpec(pos=_vec([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.2), rng.uniform(2.4, 2.7)]),
                        dir=(0.0, 0.0, -1.0), diffuse=_tint(rng, COOL, rng.uniform(0.2, 0.3)), cutoff=80.0,
                        exponent=1.0)
    return [sun, ceiling], (0.10, float(rng.uniform(0.25, 0.35)), 0.2)


def _warm_pendants(rng: np.random.Generator) -> tuple[list[LightSpec], tuple]:
    n = int(rng.integers(2, MAX_LIGHTS + 1))
    xs = np.linspace(-1.0, 1.0, n) * rng.uniform(0.5, 0.9) + rng.uniform(-0.2, 0.2)
    shadow = int(rng.integers(n))
    lights = [LightSpec(pos=_vec([x, rng.uniform(0.0, 0.5), rng.uniform(1.9, 2.3)]),
                        dir=_vec(_unit([rng.uniform(-0.1, 0.1), rng.uniform(-0.2, 0.1), -1.0])),
                        diffuse=_tint(rng, WARM, rng.uniform(0.55, 0.75) / np.sqrt(n)),
                        ambient=_tint(rng, WARM, 0.05), specular=_tint(rng, WARM, 0.2),
                        castshadow=i == shadow, cutoff=float(rng.uniform(50, 75)),
                        exponent=float(rng.uniform(1, 6)))
              for i, x in enumerate(xs)]
    return lights, (0.08, float(rng.uniform(0.25, 0.32)), 0.15)


def _window_side(rng: np.random.Generator) -> tuple[list[LightSpec], tuple]:
    side = float(rng.choice([-1.0, 1.0]))
    window = LightSpec(pos=_vec([side * 3.0, -0.5, 2.0]),
                       dir=_vec(_unit([-side, rng.uniform(0.1, 0.6), -rng.uniform(0.3, 0.7)])),
                       diffuse=_tint(rng, COOL, rng.uniform(0.55, 0.75)), ambient=_tint(rng, COOL, 0.10),
                       specular=_tint(rng, COOL, 0.4), directional=True, castshadow=True)
    fill = LightSpec(pos=_vec([-side * rng.uniform(0.3, 1.0), -0.8, 2.4]), dir=_vec(_unit([0.0, 0.5, -1.0])),
                     diffuse=_tint(rng, WARM, rng.uniform(0.12, 0.2)), cutoff=85.0, exponent=1.0)
    return [window, fill], (0.08, float(rng.uniform(0.2, 0.28)), 0.15)


def _dim_evening(rng: np.random.Generator) -> tuple[list[LightSpec], tuple]:
    n = int(rng.integers(1, 3))
    lights = [LightSpec(pos=_vec([rng.uniform(-1.2, 1.2), rng.uniform(-0.4, 0.4), rng.uniform(1.8, 2.3)]),
                        dir=_vec(_unit([rng.uniform(-0.3, 0.3), rng.uniform(-0.1, 0.4), -1.0])),
                        diffuse=_tint(rng, WARM, rng.uniform(0.25, 0.35)), ambient=_tint(rng, WARM, 0.03),
                        specular=_tint(rng, WARM, 0.1), castshadow=i == 0, cutoff=float(rng.uniform(60, 85)),
                        exponent=float(rng.uniform(1, 4)))
              for i in range(n)]
    return lights, (0.06, float(rng.uniform(0.34, 0.42)), 0.1)


def _bright_studio(rng: np.random.Generator) -> tuple[list[LightSpec], tuple]:
    key = LightSpec(pos=(1.0, 1.0, 1.5), dir=_vec(_unit([rng.uniform(-0.3, 0.3), rng.uniform(-0.4, 0.0), -1.0])),
                    diffuse=_tint(rng, NEUTRAL, rng.uniform(0.35, 0.5)), specular=_tint(rng, NEUTRAL, 0.3),
                    directional=True)
    return [key], (float(rng.uniform(0.10, 0.18)), float(rng.uniform(0.40, 0.50)), 0.4)


_SETUPS = {"overhead_daylight": _overhead_daylight, "warm_pendants": _warm_pendants,
           "window_side": _window_side, "dim_evening": _dim_evening, "bright_studio": _bright_studio}


def draw_lighting(rng: np.random.Generator) -> Lighting:
    setup = LIGHT_SETUPS[int(rng.integers(len(LIGHT_SETUPS)))]
    lights, headlight = _SETUPS[setup](rng)
    return Lighting(setup, tuple(lights), tuple(round(float(v), 4) for v in headlight))
