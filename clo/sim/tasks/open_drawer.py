"""OpenDrawer (RoboCasa source task), rebuilt from MJCF primitives.

Deviations from RoboCasa, by necessity: the cabinet is a procedural box cabinet (no meshes); the
counter layout is one straight run (:class:`clo.sim.scene.KitchenScene`); objects come from the
primitive library :mod:`clo.sim.objects` with RoboCasa category names.

Variety per case: the drawer's centre at U(0.70, 0.88 - h/2) m for a front h high (RoboCasa's
top drawer is a drawer whose position, its centre, is 0.7-0.9 m high; ours stop 2 cm under the
worktop, so the top lies at 0.76-0.88 m), width U(0.40, 0.60) m, depth, and the handle: bar,
recessed pull or knob (:mod:`clo.sim.handles`). ``meta["variation"]`` records
``fixture_variant`` (the width class, :func:`width_class`) and ``handle_type``.
"""
from __future__ import annotations

import numpy as np

from clo.sim import fixtures as fx
from clo.sim.handles import HANDLE_TYPES
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.objects import sample_object
from clo.sim.scene import KitchenScene, fixture_rgba
from clo.sim.spec import Layout

OPEN_SUCCESS = 0.95
ROBOT_DEPTH_OFFSET = 0.10   # RoboCasa: robot at (+-(width/2 + 0.20), -0.10) from the drawer
ARM_KEEP_OUT = 0.20         # no distractor within this of the robot's x (the arm works there)
DRAWER_CENTRE_MIN = 0.70    # RoboCasa's top drawer: centre 0.7-0.9 m high
DRAWER_TOP_MAX = 0.88       # 2 cm under the worktop's underside
DRAWER_WIDTH = (0.40, 0.60)
WIDTH_CLASSES = ((0.47, "narrow_drawer"), (0.54, "medium_drawer"), (np.inf, "wide_drawer"))


def width_class(width: float) -> str:
    """The drawer's ``fixture_variant``: narrow (< 0.47 m), medium (< 0.54 m) or wide."""
    return next(name for limit, name in WIDTH_CLASSES if width < limit)


def drawer_open_fraction(q: float, depth: float) -> float:
    """RoboCasa's normalisation: open fraction = normalize(-q, 0, 0.55 * depth), clipped to [0, 1]."""
    return float(np.clip(-q / (0.55 * depth), 0.0, 1.0))


class OpenDrawer(KitchenEnv):
    task_name = "OpenDrawer"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        width = float(rng.uniform(*DRAWER_WIDTH))
        depth = float(rng.uniform(0.55, 0.62))
        drawer_h = float(rng.uniform(0.12, 0.15))
        drawer_top = float(rng.uniform(DRAWER_CENTRE_MIN, DRAWER_TOP_MAX - drawer_h / 2)) + drawer_h / 2
        handle = str(rng.choice(HANDLE_TYPES))
        side = str(rng.choice(["left", "right"]))
        sx = float(rng.uniform(-0.6, 0.6))  # where along the kitchen run the drawer cabinet stands
        spec = fx.DrawerCabinetSpec("drawer", sx, width=width, depth=depth, drawer_top=drawer_top,
                                    drawer_height=drawer_h, handle=handle, rgba=fixture_rgba(rng))
        self.drawer = spec
        scene = KitchenScene(rng, sx, depth=depth)
        scene.add_fixture(fx.drawer_cabinet(spec), "drawer")
        scene.counter_run(gap=(sx - width / 2, sx + width / 2))
        # The robot stands beside the drawer, on the side the instruction names, facing the counter.
        # "left drawer": the drawer is on the robot's left, so the robot stands to its right (+x).
        sign = 1.0 if side == "left" else -1.0
        lateral, _ = scene.place_robot(sx + sign * (width / 2 + 0.20), depth_offset=ROBOT_DEPTH_OFFSET)
        dd = spec.drawer_depth
        utensil = sample_object(rng, "drawer")
        utensil.pos = [sx + float(rng.uniform(-0.08, 0.08)), float(rng.uniform(0.25 * dd, 0.7 * dd)),
                       spec.drawer_bottom + 0.005 + utensil.half_height + 0.002]
        scene.add(utensil, footprint=False)  # inside the drawer, under the worktop
        scene.keep_out(lateral - ARM_KEEP_OUT, lateral + ARM_KEEP_OUT)
        scene.add_distractors()
        layout = scene.layout({"drawer_side": side, "drawer_width": width, "drawer_depth": spec.drawer_depth,
                               "drawer_top": drawer_top, "drawer_x": sx, "drawer_handle": handle,
                               "fixture_refs": {"drawer": "drawer"}})
        layout.meta.setdefault("variation", {}).update({"fixture_variant": width_class(width), "handle_type": handle})
        return layout

    def init_articulation(self, rng: np.random.Generator) -> None:
        self.set_joint_qpos(self.drawer.joint_name, 0.0)

    def open_fraction(self) -> float:
        return drawer_open_fraction(self.joint_qpos(self.drawer.joint_name), self.drawer.drawer_depth)

    def check_success(self) -> bool:
        return self.open_fraction() >= OPEN_SUCCESS

    def instruction(self) -> str:
        return f"Open the {self.layout.meta['drawer_side']} drawer."

    def task_state(self) -> dict:
        return {"open_fraction": self.open_fraction(), "handle_pos": self.site_pos(self.drawer.handle_site).tolist()}
