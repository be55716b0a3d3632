"""Microwave tasks (RoboCasa TurnOnMicrowave, TurnOffMicrowave, OpenMicrowave), rebuilt from
MJCF primitives.

The "on" state is a latch (RoboCasa's ``Microwave._turned_on``), updated after every control
step by :func:`next_latch`: with the door open (``is_open(0.90)``) the microwave is off;
otherwise the gripper touching ``{name}_start_button`` turns it on and touching
``{name}_stop_button`` turns it off. It is not part of the MuJoCo state; ``latch_state()``
returns ``{"turned_on": bool}`` so demos and episodes store it and replays restore it.

Variants per case (``layout.meta["variation"]``): ``fixture_variant`` ``counter`` (our
countertop sizes, set back 0.08-0.14 m), ``stack_drawers`` or ``stack_oven`` (built into a
cabinet stack as in RoboCasa's wall stacks, :mod:`clo.sim.microwave_housing`, the microwave at
0.95-1.00 m or 1.20-1.27 m, flush with the counter front); ``hinge_side`` left or right;
``handle_type`` bar, recess or knob (:mod:`clo.sim.microwave`).

Deviations from RoboCasa, by necessity: the microwave is a procedural box (no meshes) with a
side control panel carrying two box buttons (start above stop) and handles shaped so a Panda
gripper can hook or pinch them; RoboCasa's microwaves are all left-hinged, ours are mirrored
half the time for variety; the container (a plate) and the object on it come from the
primitive library :mod:`clo.sim.objects` (RoboCasa category names). The latch follows RoboCasa
v1.0's ``update_state`` (door ``is_open(0.90)`` turns it off; older RoboCasa used
``door > 0.005``).
"""
from __future__ import annotations

import numpy as np

from clo.sim import microwave as mw
from clo.sim import microwave_housing as mwh
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.objects import sample_object
from clo.sim.scene import COUNTER_DEPTH, COUNTER_TOP, KitchenScene
from clo.sim.spec import Layout
from clo.sim.tasks.predicates import BUTTON_FAR_TH, all_far, distance, joint_norm

OPEN_TH = 0.90             # is_open threshold (door open fraction)
GRIPPER_PREFIX = "gripper0_"
DOOR_KEEP_OUT = 0.08       # distractor footprints stay this far beside the microwave (door swing)
PLATE_FIT = dict(fit_max=(0.08, 0.08, 0.008))  # a plate that fits on the turntable
BODY_COLOURS = [mw.BODY_WHITE, mw.BODY_BLACK, mw.BODY_STEEL]
FIXTURE_VARIANTS = ("counter", "stack_drawers", "stack_oven")
HINGE_SIDES = ("left", "right")
#: microwave bottom (the housing shelf's top) per stack: above a drawer stack (RoboCasa: about
#: 0.90 m; ours clears the 0.93 m worktop, whose front lip the door's bottom edge would otherwise
#: strike as it swings past the counter beside the stack), above an oven
STACK_SHELF_Z = {"stack_drawers": (0.95, 1.00), "stack_oven": (1.20, 1.27)}
#: a stack's front is the counter's front, a countertop microwave's stands 0.08-0.14 m behind
#: it: the robot stands this much further back before a stack, so that its hand does not start
#: between a high stack's door handle and the door
STACK_ROBOT_BACK = 0.10


def sample_microwave(rng: np.random.Generator, variant: str, x: float, hinge: str, handle: str):
    """(MicrowaveSpec, HousingSpec or None): a countertop microwave (sizes of our counter models),
    or a built-in one of RoboCasa's stack size (0.70-0.76 m wide) in a housing flush with the
    counter front."""
    rgba = BODY_COLOURS[rng.integers(len(BODY_COLOURS))]
    if variant == "counter":
        width, depth = float(rng.uniform(0.50, 0.58)), float(rng.uniform(0.36, 0.40))
        height, panel = float(rng.uniform(0.28, 0.32)), float(rng.uniform(0.12, 0.14))
        setback = float(rng.uniform(0.08, 0.14))   # front face behind the counter front
        spec = mw.MicrowaveSpec("microwave", x=x, y=setback, z=COUNTER_TOP, width=width, depth=depth,
                                height=height, panel_width=panel, hinge=hinge, handle=handle, rgba=rgba)
        return spec, None
    width, depth = float(rng.uniform(0.70, 0.76)), float(rng.uniform(0.42, 0.50))
    height, panel = float(rng.uniform(0.36, 0.42)), float(rng.uniform(0.14, 0.17))
    shelf_z = float(rng.uniform(*STACK_SHELF_Z[variant]))
    # RoboCasa's housings are 0.60-0.80 m deep; ours keeps to the counter depth so that nothing
    # behind the run (a wall, an island's back counter) runs into it
    stack = mwh.HousingSpec(x=x, depth=COUNTER_DEPTH, shelf_z=shelf_z, inner_width=width + 0.01,
                            below="oven" if variant == "stack_oven" else "drawers")
    spec = mw.MicrowaveSpec("microwave", x=x, y=0.0, z=shelf_z, width=width, depth=depth, height=height,
                            panel_width=panel, hinge=hinge, handle=handle, rgba=rgba)
    return spec, stack


# ---------------------------------------------------------------- pure predicates
def door_open_fraction(q: float, qmin: float = -np.pi / 2, qmax: float = 0.0) -> float:
    """RoboCasa's normalisation: (q - qmin)/(qmax - qmin), and 1 - that where qmin < 0."""
    return joint_norm(q, qmin, qmax)


def is_open(q: float, th: float = OPEN_TH) -> bool:
    return door_open_fraction(q) >= th


def next_latch(turned_on: bool, start_pressed: bool, stop_pressed: bool, door_fraction: float,
               open_th: float = OPEN_TH) -> bool:
    """RoboCasa's ``Microwave.update_state``: open door -> off; else stop turns off, start on."""
    if door_fraction >= open_th:
        return False
    if turned_on and stop_pressed:
        return False
    if not turned_on and start_pressed:
        return True
    return bool(turned_on)


def turn_on_success(turned_on: bool, eef_to_start: float, th: float = BUTTON_FAR_TH) -> bool:
    return bool(turned_on) and all_far(eef_to_start, th)


def turn_off_success(turned_on: bool, eef_to_stop: float, th: float = BUTTON_FAR_TH) -> bool:
    return (not turned_on) and all_far(eef_to_stop, th)


def open_success(door_fraction: float, th: float = OPEN_TH) -> bool:
    return door_fraction >= th


# ---------------------------------------------------------------- shared base
class MicrowaveTask(KitchenEnv):
    """A microwave on the counter, door closed, a container with an object inside."""

    task_name = "Microwave"
    initial_latch = False

    def __init__(self, case=None):
        self._turned_on = self.initial_latch
        self._ids_for = None
        super().__init__(case)

    # ------------------------------------------------------------ layout
    def sample_layout(self, rng: np.random.Generator) -> Layout:
        variant = FIXTURE_VARIANTS[rng.integers(len(FIXTURE_VARIANTS))]
        hinge = HINGE_SIDES[rng.integers(len(HINGE_SIDES))]
        handle = mw.HANDLE_TYPES[rng.integers(len(mw.HANDLE_TYPES))]
        sx = float(rng.uniform(-0.6, 0.6))        # where along the counter run the microwave stands
        spec, stack = sample_microwave(rng, variant, sx, hinge=hinge, handle=handle)
        self.microwave = spec
        scene = KitchenScene(rng, sx)
        scene.add_fixture(mw.microwave(spec), "microwave")
        if stack is None:
            scene.counter_run()
        else:
            scene.add_fixture(mwh.housing(stack), "cabinet")
            scene.counter_run(gap=(sx - stack.width / 2, sx + stack.width / 2), built_in=True)
        # Robot: 0.20 m out from the counter front (STACK_ROBOT_BACK more before a stack), lined up
        # with the microwave, facing it.
        scene.place_robot(depth_offset=0.0 if stack is None else STACK_ROBOT_BACK)
        plate, obj = self._food_on_plate(rng, scene, spec)
        # 1-3 distractors on the counter, clear of the microwave (its stack) and of the door's swing.
        scene.keep_out_fixture(sx, (spec.width if stack is None else stack.width) / 2, DOOR_KEEP_OUT)
        scene.add_distractors()
        layout = scene.layout({
            "microwave_x": sx, "microwave_front_y": spec.y, "microwave_z": spec.z,
            "microwave_width": spec.width, "microwave_depth": spec.depth, "microwave_height": spec.height,
            "microwave_panel_width": spec.panel_width, "microwave_hinge": spec.hinge,
            "microwave_handle": spec.handle, "door_width": spec.door_width,
            "microwave_joint": spec.joint_name, "obj": obj.name, "container": plate.name,
            "fixture_refs": {"microwave": "microwave"}})
        layout.meta.setdefault("variation", {}).update(
            {"fixture_variant": variant, "hinge_side": hinge, "handle_type": handle})
        return layout

    @staticmethod
    def _food_on_plate(rng: np.random.Generator, scene: KitchenScene, spec: mw.MicrowaveSpec):
        """A container (plate) on the turntable, the object on it."""
        c, _ = spec.cavity
        floor_top = spec.z + spec.wall + 0.008
        plate = sample_object(rng, "plate", name="container_plate", yaw=0.0, **PLATE_FIT)
        cx = spec.x + c[0] + float(rng.uniform(-0.03, 0.03))
        cy = spec.y + c[1] + float(rng.uniform(-0.03, 0.03))
        plate.pos = [cx, cy, floor_top + plate.half_height + 0.002]
        obj = sample_object(rng, "microwavable")
        obj.pos = [cx + float(rng.uniform(-0.015, 0.015)), cy + float(rng.uniform(-0.015, 0.015)),
                   floor_top + 2 * plate.half_height + obj.half_height + 0.004]
        scene.add(plate, footprint=False)
        scene.add(obj, footprint=False)
        return plate, obj

    def init_articulation(self, rng: np.random.Generator) -> None:
        self.set_joint_qpos(self.microwave.joint_name, 0.0)
        self._turned_on = self.initial_latch

    # ------------------------------------------------------------ latch
    def _contact_ids(self):
        if self._ids_for is not self.sim:
            m = self.sim.model
            self._gripper_ids = {i for i in range(m.ngeom)
                                 if (m.geom_id2name(i) or "").startswith(GRIPPER_PREFIX)}
            self._start_id = m.geom_name2id(self.microwave.start_button)
            self._stop_id = m.geom_name2id(self.microwave.stop_button)
            self._ids_for = self.sim
        return self._gripper_ids, self._start_id, self._stop_id

    def button_contacts(self) -> tuple[bool, bool]:
        """(gripper touches start button, gripper touches stop button) in the current contacts."""
        grip, start, stop = self._contact_ids()
        d = self.sim.data
        on = off = False
        for k in range(d.ncon):
            g1, g2 = int(d.contact[k].geom1), int(d.contact[k].geom2)
            if g1 in grip or g2 in grip:
                other = g2 if g1 in grip else g1
                on |= other == start
                off |= other == stop
        return on, off

    def update_latches(self) -> None:
        on, off = self.button_contacts()
        self._turned_on = next_latch(self._turned_on, on, off, self.door_fraction())

    def latch_state(self) -> dict:
        return {"turned_on": bool(self._turned_on)}

    def set_latch_state(self, state: dict) -> None:
        self._turned_on = bool(state.get("turned_on", self.initial_latch))

    @property
    def turned_on(self) -> bool:
        return bool(self._turned_on)

    # ------------------------------------------------------------ quantities
    def door_q(self) -> float:
        return self.joint_qpos(self.microwave.joint_name)

    def door_fraction(self) -> float:
        return door_open_fraction(self.door_q())

    def is_open(self, th: float = OPEN_TH) -> bool:
        return self.door_fraction() >= th

    def button_pos(self, which: str) -> np.ndarray:
        return self.geom_pos(self.microwave.start_button if which == "start" else self.microwave.stop_button)

    def eef_button_dist(self, which: str) -> float:
        return distance(self.eef_pos(), self.button_pos(which))

    def task_state(self) -> dict:
        return {"turned_on": self.turned_on, "door_fraction": self.door_fraction(), "door_q": self.door_q(),
                "start_button_pos": self.button_pos("start").tolist(),
                "stop_button_pos": self.button_pos("stop").tolist(),
                "handle_pos": self.site_pos(self.microwave.handle_site).tolist(),
                "hinge_pos": self.site_pos(self.microwave.hinge_site).tolist(),
                "eef_to_start": self.eef_button_dist("start"), "eef_to_stop": self.eef_button_dist("stop")}


class TurnOnMicrowave(MicrowaveTask):
    """RoboCasa TurnOnMicrowave (source): door closed, object on a plate inside, latch off.

    Success: turned_on and the end effector > 0.15 m from the start button.
    """

    task_name = "TurnOnMicrowave"
    initial_latch = False

    def check_success(self) -> bool:
        return turn_on_success(self._turned_on, self.eef_button_dist("start"))

    def instruction(self) -> str:
        return "Press the start button on the microwave."


class TurnOffMicrowave(MicrowaveTask):
    """RoboCasa TurnOffMicrowave: as TurnOnMicrowave but the latch starts on.

    Success: not turned_on and the end effector > 0.15 m from the stop button.
    """

    task_name = "TurnOffMicrowave"
    initial_latch = True

    def check_success(self) -> bool:
        return turn_off_success(self._turned_on, self.eef_button_dist("stop"))

    def instruction(self) -> str:
        return "Press the stop button on the microwave."


class OpenMicrowave(MicrowaveTask):
    """RoboCasa OpenMicrowave (OpenSingleDoor on the microwave): door closed, object inside.

    Success: is_open(0.90), the normalised door joint >= 0.90.
    """

    task_name = "OpenMicrowave"
    initial_latch = False

    def check_success(self) -> bool:
        return open_success(self.door_fraction())

    def instruction(self) -> str:
        return "Open the microwave door."
