"""OpenDrawer (RoboCasa source task), rebuilt from MJCF primitives.

Deviations from RoboCasa, by necessity: the cabinet is a procedural box cabinet (no meshes); the
counter layout is one straight run (:class:`clo.sim.scene.KitchenScene`); objects come from the
primitive library :mod:`clo.sim.objects` with RoboCasa category names.
"""
from __future__ import annotations

import numpy as np

from clo.sim import fixtures as fx
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.objects import sample_object
from clo.sim.scene import KitchenScene, fixture_rgba
from clo.sim.spec import Layout

OPEN_SUCCESS = 0.95
ROBOT_DEPTH_OFFSET = 0.10   # RoboCasa: robot at (+-(width/2 + 0.20), -0.10) from the drawer
ARM_KEEP_OUT = 0.20         # no distractor within this of the robot's x (the arm works there)


def drawer_open_fraction(q: float, depth: float) -> float:
    """RoboCasa's normalisation: open fraction = normalize(-q, 0, 0.55 * depth), clipped to [0, 1]."""
    return float(np.clip(-q / (0.55 * depth), 0.0, 1.0))


class OpenDrawer(KitchenEnv):
    task_name = "OpenDrawer"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        width = float(rng.uniform(0.45, 0.60))
        depth = float(rng.uniform(0.55, 0.62))
        drawer_top = float(rng.uniform(0.80, 0.86))
        drawer_h = float(rng.uniform(0.12, 0.15))
        side = str(rng.choice(["left", "right"]))
        sx = float(rng.uniform(-0.6, 0.6))  # where along the kitchen run the drawer cabinet stands
        spec = fx.DrawerCabinetSpec("drawer", sx, width=width, depth=depth, drawer_top=drawer_top,
                                    drawer_height=drawer_h, rgba=fixture_rgba(rng))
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
        return scene.layout({"drawer_side": side, "drawer_width": width, "drawer_depth": spec.drawer_depth,
                             "drawer_top": drawer_top, "drawer_x": sx, "fixture_refs": {"drawer": "drawer"}})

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
