"""Stove and coffee-machine tasks (RoboCasa TurnOnStove, CoffeeSetupMug, StartCoffeeMachine),
rebuilt from MJCF primitives.

The success predicates are small pure functions (:func:`stove_on_success`,
:func:`coffee_setup_mug_success`, :func:`start_coffee_success`, :func:`next_coffee_latch`) so tests
can call them with numbers.

Common deviations from RoboCasa, by necessity: the kitchen is one straight counter run; the
stove (:mod:`clo.sim.stove`) and the coffee machine (:mod:`clo.sim.coffee`) are procedural
fixtures; cookware, the mug and the distractors come from the primitive library
:mod:`clo.sim.objects` (RoboCasa category names), the scene from :class:`clo.sim.scene.KitchenScene`.
"""
from __future__ import annotations

import numpy as np

from clo.sim import coffee as cf
from clo.sim import stove as st
from clo.sim.kitchen_env import KitchenEnv
from clo.sim.objects import sample_object
from clo.sim.scene import COUNTER_DEPTH, COUNTER_TOP, KitchenScene, fixture_rgba
from clo.sim.spec import Layout, ObjectSpec
from clo.sim.tasks.predicates import BUTTON_FAR_TH, all_far, distance, gripper_obj_far

KNOB_ON_MIN = st.ON_MIN     # 0.35 rad
MUG_XY_TH = 0.04
MUG_Z_TH = 0.10
GRIPPER_PREFIX = "gripper0_"
STOVE_KEEP_OUT = 0.04       # distractor footprints stay this far beside the cooktop
MUG_REGION_KEEP_OUT = 0.10  # ... this far beside the mug's 0.30 x 0.40 box (where it is carried)
MACHINE_KEEP_OUT = 0.06     # ... this far beside the coffee machine (StartCoffeeMachine)


# ------------------------------------------------------------------ pure success predicates
def knob_on(q: float, th: float = KNOB_ON_MIN) -> bool:
    """RoboCasa: a knob is on when 0.35 <= abs(q mod 2pi) <= 2pi - 0.35."""
    return st.knob_on(q, th)


def stove_on_success(q: float) -> bool:
    """TurnOnStove: the target knob is on."""
    return knob_on(q)


def mug_under_dispenser(mug_pos, site_pos, xy_th: float = MUG_XY_TH, z_th: float = MUG_Z_TH) -> bool:
    """RoboCasa CoffeeSetupMug: xy distance mug-site < 0.04 and abs(z difference) < 0.10."""
    m, s = np.asarray(mug_pos, float), np.asarray(site_pos, float)
    return bool(np.linalg.norm(m[:2] - s[:2]) < xy_th and abs(m[2] - s[2]) < z_th)


def coffee_setup_mug_success(mug_pos, site_pos, eef) -> bool:
    """CoffeeSetupMug: the mug is under the dispenser and the gripper is > 0.25 m from it."""
    return mug_under_dispenser(mug_pos, site_pos) and gripper_obj_far(eef, mug_pos)


def next_coffee_latch(turned_on: bool, button_pressed: bool) -> bool:
    """RoboCasa CoffeeMachine.update_state: touching any start button turns it on; it stays on."""
    return bool(turned_on or button_pressed)


def start_coffee_success(turned_on: bool, eef_to_buttons, th: float = BUTTON_FAR_TH) -> bool:
    """StartCoffeeMachine: turned_on and the gripper > 0.15 m from every start button."""
    return bool(turned_on) and all_far(eef_to_buttons, th)


# ------------------------------------------------------------------ shared scene helpers
class _CounterScene(KitchenEnv):
    """A straight counter run around a reference fixture; the robot faces the fixture."""

    # contacts
    def _gripper_geom_ids(self) -> set[int]:
        m = self.sim.model
        return {i for i in range(m.ngeom) if (m.geom_id2name(i) or "").startswith(GRIPPER_PREFIX)}


# ------------------------------------------------------------------ stove
class TurnOnStove(_CounterScene):
    """RoboCasa TurnOnStove (target task).

    A cooktop with 4, 5 or 6 burners and its knobs on the front face or on top of the slab
    (``Layout.meta["variation"]["fixture_variant"]``, e.g. ``5_burner_top_knobs``) is built into
    the counter run, the robot in front of it. The target knob is sampled from the seed among the
    stove's burners (``Layout.meta["knob"]``) and set off (q = 0); the other knobs
    are off too. Cookware (a pan or a pot) stands on the target burner with p = 0.5, else on a
    random burner. Success: ``0.35 <= abs(q mod 2pi) <= 2pi - 0.35`` for the target knob; the
    flame sites' alpha follows the knobs after every control step.

    Deviations: procedural cooktop with lever-fin knobs (:mod:`clo.sim.stove`); the
    cookware is one flat cylinder; RoboCasa does not place distractors for this task but the
    project's common protocol adds 1-3 on the counter.
    """

    task_name = "TurnOnStove"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        spec = self._sample_stove(rng)
        self.stove = spec
        sx, hw = spec.x, spec.width / 2
        scene = KitchenScene(rng, sx)
        scene.add_fixture(st.stove(spec), "stove")
        scene.counter_run(gap=(sx - hw, sx + hw), built_in=True)
        scene.place_robot()
        locs = spec.burners
        knob = str(locs[rng.integers(len(locs))])
        on_target = bool(rng.random() < 0.5)
        pan_loc = knob if on_target else str(locs[rng.integers(len(locs))])
        pan = sample_object(rng, "cookware", name="obj_cookware")
        c = spec.burner_local(pan_loc)
        pan.pos = [sx + float(c[0]), float(c[1]), spec.top_z + pan.half_height + 0.002]
        scene.add(pan, footprint=False)  # on the cooktop
        scene.keep_out_fixture(sx, hw, STOVE_KEEP_OUT)
        scene.add_distractors()
        variant = f"{len(locs)}_burner_{spec.knob_panel}_knobs"
        return scene.layout({
            "stove_x": sx, "stove_width": spec.width, "knob": knob, "knob_joint": spec.joint_name(knob),
            "knob_order": list(spec.knob_order), "knob_panel": spec.knob_panel, "burners": list(locs),
            "cookware_loc": pan_loc, "cookware_category": pan.category, "cookware_on_target": pan_loc == knob,
            "fixture_refs": {"stove": "stove", "counter": "countertop_left"},
            "variation": {"fixture_variant": variant}})

    @staticmethod
    def _sample_stove(rng: np.random.Generator) -> st.StoveSpec:
        """4, 5 or 6 burners (4: a 0.60-0.76 m cooktop, else 0.76-0.90 m), knobs on the front
        face or on top (top: the burners move back to leave a knob strip at the front)."""
        n = int(rng.choice(sorted(st.BURNER_SETS)))
        panel = str(st.KNOB_PANELS[rng.integers(len(st.KNOB_PANELS))])
        sx = float(rng.uniform(-0.6, 0.6))
        width = float(rng.uniform(0.60, 0.76) if n == 4 else rng.uniform(0.76, 0.90))
        rows = ({"burner_front_y": float(rng.uniform(0.22, 0.24)), "burner_rear_y": float(rng.uniform(0.44, 0.46)),
                 "knob_top_y": float(rng.uniform(0.05, 0.06))} if panel == "top" else {})
        return st.StoveSpec("stove", x=sx, width=width, depth=COUNTER_DEPTH,
                            knob_z=float(rng.uniform(0.835, 0.855)),
                            knob_pitch=float(rng.uniform(0.09, 0.10)),
                            burner_x=float(width * rng.uniform(0.30, 0.33)),
                            burner_radius=float(rng.uniform(0.075, 0.09)), rgba=fixture_rgba(rng),
                            burners=st.BURNER_SETS[n], knob_panel=panel, **rows)

    @property
    def knob(self) -> str:
        return self.layout.meta["knob"]

    def knob_q(self, loc: str | None = None) -> float:
        return self.joint_qpos(self.stove.joint_name(loc or self.knob))

    def _update_flames(self) -> None:
        m = self.sim.model
        for loc in self.stove.burners:
            sid = m.site_name2id(self.stove.flame_site(loc))
            m.site_rgba[sid][3] = st.flame_alpha(self.knob_q(loc))

    def init_articulation(self, rng: np.random.Generator) -> None:
        for loc in self.stove.burners:
            self.sim.data.set_joint_qpos(self.stove.joint_name(loc), 0.0)
        self.sim.forward()
        self._update_flames()

    def update_latches(self) -> None:
        self._update_flames()

    def set_latch_state(self, state: dict) -> None:
        self._update_flames()  # flames are derived from the knobs, nothing latched

    def check_success(self) -> bool:
        return stove_on_success(self.knob_q())

    def instruction(self) -> str:
        return f"Turn on the {st.loc_words(self.knob)} burner of the stove."

    def task_state(self) -> dict:
        s = self.stove
        return {"knob": self.knob, "knob_q": self.knob_q(), "knob_on": knob_on(self.knob_q()),
                "knob_pos": self.site_pos(s.knob_site(self.knob)).tolist(),
                "fin_tip_pos": self.site_pos(f"{s.name}_knob_{self.knob}_fin_site").tolist()}


# ------------------------------------------------------------------ coffee machine
class _CoffeeTask(_CounterScene):
    """A coffee machine standing on the counter, the robot in front of it. The machine's model
    (:data:`clo.sim.coffee.COFFEE_MODELS`: compact, standard, tall) and its button placement are
    drawn per case (``Layout.meta["variation"]["fixture_variant"]``, e.g. ``tall_top_button``)."""

    def _machine(self, rng) -> tuple[cf.CoffeeMachineSpec, KitchenScene]:
        sx = float(rng.uniform(-0.6, 0.6))
        model = str(sorted(cf.COFFEE_MODELS)[rng.integers(len(cf.COFFEE_MODELS))])
        sizes = {k: float(rng.uniform(*r)) for k, r in cf.COFFEE_MODELS[model].items()}
        spec = cf.CoffeeMachineSpec(
            "coffee_machine", x=sx, y=float(rng.uniform(0.10, 0.14)), z=COUNTER_TOP, **sizes,
            rgba=cf.BODY_COLOURS[rng.integers(len(cf.BODY_COLOURS))],
            button_place=str(cf.BUTTON_PLACES[rng.integers(len(cf.BUTTON_PLACES))]),
            button_side=float(rng.choice([-1.0, 1.0])))
        self.coffee_machine = spec
        self.coffee_model = model
        scene = KitchenScene(rng, sx)
        scene.add_fixture(cf.coffee_machine(spec), "coffee_machine")
        scene.counter_run()
        scene.place_robot()
        return spec, scene

    def _meta(self) -> dict:
        s = self.coffee_machine
        return {"coffee_machine_x": s.x, "coffee_machine_front_y": s.y, "coffee_machine_width": s.width,
                "coffee_machine_height": s.height, "receptacle_site": s.receptacle_site,
                "start_buttons": [s.start_button], "button_place": s.button_place,
                "fixture_refs": {"coffee_machine": "coffee_machine", "counter": "countertop"},
                "variation": {"fixture_variant": f"{self.coffee_model}_{s.button_place}_button"}}

    def mug_pos(self) -> np.ndarray:
        return self.obj_pos("obj_mug")

    def receptacle_pos(self) -> np.ndarray:
        return self.site_pos(self.coffee_machine.receptacle_site)

    def _mug_spec(self, rng, pos, yaw_range) -> ObjectSpec:
        """The mug (library category ``mug``) standing at ``pos``; its handle at
        :data:`clo.sim.coffee.MUG_HANDLE_ANGLE` in the mug frame, so RoboCasa's yaw U(pi/4, pi/2)
        turns the handle towards the robot."""
        mug = sample_object(rng, "mug", name="obj_mug", yaw_range=yaw_range, handle_angle=cf.MUG_HANDLE_ANGLE)
        mug.pos = [float(pos[0]), float(pos[1]), COUNTER_TOP + mug.half_height + 0.002]
        return mug


class CoffeeSetupMug(_CoffeeTask):
    """RoboCasa CoffeeSetupMug (target task).

    A mug stands on the counter beside the coffee machine, inside a 0.30 x 0.40 box at the front
    of the counter next to the machine (left or right, ``Layout.meta["mug_side"]``), yaw
    U(pi/4, pi/2) relative to the fixture; 1-3 counter distractors. Success: xy distance between
    the mug body and ``coffee_machine_receptacle_place_site`` < 0.04, abs(z difference) < 0.10 and
    gripper_obj_far(mug, 0.25).

    Deviations: the mug is a solid cylinder with a box handle (RoboCasa samples mug meshes); its
    handle is modelled so that the sampled yaw turns it towards the robot (within +-22.5 deg),
    away from the fingers of a top grasp and from the machine's tower; the procedural machine
    (:mod:`clo.sim.coffee`) has a high dispenser head that covers only the back of the mug, so a
    forward-tilted top grasp can set the mug under it. The 0.30 x 0.40 box starts 0.05 m beside
    the machine (``mug_side``); RoboCasa's mug region is anchored on the machine the same way.
    """

    task_name = "CoffeeSetupMug"

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        spec, scene = self._machine(rng)
        side = float(rng.choice([-1.0, 1.0]))
        edge = spec.x + side * spec.width / 2
        r = 0.04
        xa, xb = edge + side * (r + 0.05), edge + side * (0.30 - r)
        x = float(rng.uniform(min(xa, xb), max(xa, xb)))
        y = float(rng.uniform(r + 0.06, 0.40 - r))
        mug = scene.add(self._mug_spec(rng, [x, y], (np.pi / 4, np.pi / 2)))
        scene.keep_out_fixture(spec.x, spec.width / 2, 0.05)
        scene.keep_out(min(xa, xb) - MUG_REGION_KEEP_OUT, max(xa, xb) + MUG_REGION_KEEP_OUT)
        scene.add_distractors()
        return scene.layout({**self._meta(), "mug_side": "left" if side < 0 else "right", "obj": "obj_mug",
                             "mug_radius": mug.size[0], "mug_half_height": mug.size[1]})

    def check_success(self) -> bool:
        return coffee_setup_mug_success(self.mug_pos(), self.receptacle_pos(), self.eef_pos())

    def instruction(self) -> str:
        return "Pick the mug from the counter and place it under the coffee machine dispenser."

    def task_state(self) -> dict:
        m, s = self.mug_pos(), self.receptacle_pos()
        return {"mug_pos": m.tolist(), "receptacle_pos": s.tolist(),
                "mug_under_dispenser": mug_under_dispenser(m, s),
                "gripper_obj_far": gripper_obj_far(self.eef_pos(), m)}


class StartCoffeeMachine(_CoffeeTask):
    """RoboCasa StartCoffeeMachine (excluded in the paper for an evaluation issue).

    The mug already stands under the dispenser (on the receptacle site, yaw U(pi/4, pi/2)); the
    ``turned_on`` latch starts False and flips to True (for good) in any control step in which a
    gripper geom touches a ``{name}_start_button`` geom (:func:`next_coffee_latch`). Success:
    turned_on and the gripper > 0.15 m from every start button. ``latch_state()`` returns
    ``{"turned_on": bool}``; demos store it and replays restore it.

    Deviations: one box start button, on the dispenser head's front face or on its top, left or
    right of the nozzle (``Layout.meta["button_place"]``).
    """

    task_name = "StartCoffeeMachine"

    def __init__(self, case=None):
        self._turned_on = False
        self._ids_for = None
        super().__init__(case)

    def sample_layout(self, rng: np.random.Generator) -> Layout:
        spec, scene = self._machine(rng)
        site = spec.world(spec.receptacle_local)
        mug = self._mug_spec(rng, [site[0], site[1]], (np.pi / 4, np.pi / 2))
        mug.pos[2] = site[2] + mug.half_height + 0.002
        scene.add(mug)
        scene.keep_out_fixture(spec.x, spec.width / 2, MACHINE_KEEP_OUT)
        scene.add_distractors()
        return scene.layout({**self._meta(), "obj": "obj_mug", "mug_radius": mug.size[0],
                             "mug_half_height": mug.size[1]})

    def init_articulation(self, rng: np.random.Generator) -> None:
        self._turned_on = False

    # latch
    def _contact_ids(self):
        if self._ids_for is not self.sim:
            m = self.sim.model
            self._grip_ids = self._gripper_geom_ids()
            self._button_ids = {m.geom_name2id(b) for b in self.layout.meta["start_buttons"]}
            self._ids_for = self.sim
        return self._grip_ids, self._button_ids

    def button_pressed(self) -> bool:
        grip, buttons = self._contact_ids()
        d = self.sim.data
        for k in range(d.ncon):
            g1, g2 = int(d.contact[k].geom1), int(d.contact[k].geom2)
            if (g1 in grip and g2 in buttons) or (g2 in grip and g1 in buttons):
                return True
        return False

    def update_latches(self) -> None:
        self._turned_on = next_coffee_latch(self._turned_on, self.button_pressed())

    def latch_state(self) -> dict:
        return {"turned_on": bool(self._turned_on)}

    def set_latch_state(self, state: dict) -> None:
        self._turned_on = bool(state.get("turned_on", False))

    @property
    def turned_on(self) -> bool:
        return bool(self._turned_on)

    def eef_button_dists(self) -> list[float]:
        eef = self.eef_pos()
        return [distance(eef, self.geom_pos(b)) for b in self.layout.meta["start_buttons"]]

    def check_success(self) -> bool:
        return start_coffee_success(self._turned_on, self.eef_button_dists())

    def instruction(self) -> str:
        return "Press the button on the coffee machine to serve coffee."

    def task_state(self) -> dict:
        return {"turned_on": self.turned_on, "eef_to_buttons": self.eef_button_dists(),
                "button_pos": self.geom_pos(self.coffee_machine.start_button).tolist(),
                "mug_pos": self.mug_pos().tolist(), "receptacle_pos": self.receptacle_pos().tolist()}
