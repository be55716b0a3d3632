"""Shared kitchen layout rules: robot placement and the counter run around a fixture.

The spec's placement (tasks.md): the robot base stands 0.20 m out from the front face of the
fixture it faces, lined up sideways with the task's reference fixture, jittered U(+-0.15 m)
sideways and U(+-0.05 m) in depth. Fixtures sit in one straight counter run along x.
"""
from __future__ import annotations

import numpy as np

from clo.sim import fixtures as fx

BASE_CLEARANCE = 0.20        # base front 0.20 m out from the fixture front face
BASE_FRONT_EXTENT = 0.15     # the Omron footprint reaches 0.15 m in front of its origin
ROBOT_LATERAL_JITTER = 0.15
ROBOT_DEPTH_JITTER = 0.05
COUNTER_RUN = 1.6            # counter length on each side of the reference fixture's centre
COUNTER_DEPTH = 0.60


def robot_facing(rng: np.random.Generator, ref_x: float, depth_offset: float = 0.0) -> list[float]:
    """Base (x, y) lined up with ``ref_x``, facing the counter (+y), with the spec's jitter."""
    lateral = ref_x + float(rng.uniform(-ROBOT_LATERAL_JITTER, ROBOT_LATERAL_JITTER))
    y = -(BASE_CLEARANCE + BASE_FRONT_EXTENT + depth_offset) + float(rng.uniform(-ROBOT_DEPTH_JITTER,
                                                                                   ROBOT_DEPTH_JITTER))
    return [lateral, y]


def counter_run_around(x: float, half_width: float, depth: float = COUNTER_DEPTH,
                       run: float = COUNTER_RUN) -> tuple[list, dict]:
    """Base cabinets and worktops left and right of a built-in fixture of width 2*half_width at x."""
    fixtures = [
        fx.counter_block("counter_left", x - run, x - half_width, depth=depth),
        fx.counter_block("counter_right", x + half_width, x + run, depth=depth),
        fx.counter_top("countertop_left", x - run, x - half_width, depth=depth + 0.02),
        fx.counter_top("countertop_right", x + half_width, x + run, depth=depth + 0.02),
    ]
    classes = {"counter_left": "counter", "counter_right": "counter",
               "countertop_left": "counter", "countertop_right": "counter"}
    return fixtures, classes
