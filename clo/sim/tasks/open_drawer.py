"""OpenDrawer (RoboCasa source task), rebuilt from MJCF primitives.

Deviations from RoboCasa, by necessity: the cabinet is a procedural box cabinet (no meshes); the
counter layout is one straight run; objects are primitives with RoboCasa category names.
"""
from __future__ import annotations

import numpy as np

from clo.sim import fixtures as fx
from clo.sim.kitchen_env import KitchenEnv, Layout, ObjectSpec

OPEN_SUCCESS = 0.95
ROBOT_DEPTH_OFFSET = 0.10   # RoboCasa: robot at (+-(width/2 + 0.20), -0.10) from the drawer
BASE_CLEARANCE = 0.20       # base front 0.20 m out from the fixture front face
BASE_FRONT_EXTENT = 0.15    # the Omron footprint reaches 0.15 m in front of its origin

UTENSILS = [("spoon", [0.07, 0.012, 0.008]), ("fork", [0.065, 0.014, 0.008]),
            ("spatula", [0.08, 0.02, 0.01]), ("knife", [0.075, 0.01, 0.008])]
DISTRACTORS = [("apple", "ball", [0.035]), ("can", "cylinder", [0.032, 0.06]),
               ("cup", "cylinder", [0.04, 0.05]), ("box", "box", [0.04, 0.03, 0.05]),
               ("orange", "ball", [0.037]), ("bottle", "cylinder", [0.03, 0.09])]
COLOURS = [[0.8, 0.2, 0.2, 1], [0.2, 0.6, 0.2, 1], [0.2, 0.3, 0.8, 1], [0.9, 0.7, 0.1, 1],
           [0.6, 0.3, 0.7, 1], [0.9, 0.5, 0.2, 1]]


def drawer_open_fraction(q: float, depth: float) -> float:
    """RoboCasa's normalisation: open fraction = normalize(-q, 0, 0.55 * depth), clipped to [0, 1]."""
    return float(np.clip(-q / (0.55 * depth), 0.0, 1.0))


class OpenDrawer(KitchenEnv):
    task_name = "OpenDrawer"
    horizon_steps = 750

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        width = float(rng.uniform(0.45, 0.60))
        depth = float(rng.uniform(0.55, 0.62))
        drawer_top = float(rng.uniform(0.80, 0.86))
        drawer_h = float(rng.uniform(0.12, 0.15))
        side = str(rng.choice(["left", "right"]))
        sx = float(rng.uniform(-0.6, 0.6))  # where along the kitchen run the drawer cabinet stands
        rgba = " ".join(f"{c:.3f}" for c in (*rng.uniform(0.55, 0.95, 3), 1.0))
        spec = fx.DrawerCabinetSpec("drawer", sx, width=width, depth=depth, drawer_top=drawer_top,
                                    drawer_height=drawer_h, rgba=rgba)
        self.drawer = spec
        run = 1.6
        fixtures = [
            fx.drawer_cabinet(spec),
            fx.counter_block("counter_left", sx - run, sx - width / 2, depth=depth),
            fx.counter_block("counter_right", sx + width / 2, sx + run, depth=depth),
            fx.counter_top("countertop", sx - run, sx + run, depth=depth + 0.02),
        ]
        # The robot stands beside the drawer, on the side the instruction names, facing the counter.
        # "left drawer": the drawer is on the robot's left, so the robot stands to its right (+x).
        sign = 1.0 if side == "left" else -1.0
        lateral = sx + sign * (width / 2 + 0.20) + rng.uniform(-0.15, 0.15)
        y = -(BASE_CLEARANCE + BASE_FRONT_EXTENT + ROBOT_DEPTH_OFFSET) + rng.uniform(-0.05, 0.05)
        objects = []
        name, size = UTENSILS[rng.integers(len(UTENSILS))]
        dd = spec.drawer_depth
        objects.append(ObjectSpec(
            name=f"obj_{name}", category=name, shape="box", size=size,
            rgba=COLOURS[rng.integers(len(COLOURS))],
            pos=[sx + float(rng.uniform(-0.08, 0.08)), float(rng.uniform(0.25 * dd, 0.7 * dd)),
                 spec.drawer_bottom + 0.005 + size[2] + 0.002],
            yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)), density=800.0))
        top = 0.93
        for i in range(int(rng.integers(1, 4))):
            cat, shape, dsize = DISTRACTORS[rng.integers(len(DISTRACTORS))]
            obj = ObjectSpec(name=f"distr_counter_{i}", category=cat, shape=shape, size=dsize,
                             rgba=COLOURS[rng.integers(len(COLOURS))], pos=[0, 0, 0],
                             yaw=float(rng.uniform(-np.pi / 4, np.pi / 4)))
            x = sx + float(rng.uniform(-run + 0.2, run - 0.2))
            x = x if abs(x - lateral) > 0.25 else x + 0.5 * np.sign(x - lateral + 1e-9)
            obj.pos = [x, float(rng.uniform(0.15, depth - 0.15)) + 0.05 * i, top + obj.half_height + 0.003]
            objects.append(obj)
        classes = {"drawer": "drawer", "counter_left": "counter", "counter_right": "counter",
                   "countertop": "counter"}
        return Layout(fixtures=fixtures, fixture_classes=classes, robot_pos=[lateral, y],
                      robot_yaw=float(np.pi / 2), objects=objects,
                      meta={"drawer_side": side, "drawer_width": width, "drawer_depth": spec.drawer_depth,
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
