"""CloseDrawer, OpenCabinet, PickPlaceCounterToCabinet: fixture, success predicates on both sides
of their thresholds, seeding, experts on fresh cases, demos and replay."""
import json
import xml.etree.ElementTree as ET

import h5py
import mujoco
import numpy as np
import pytest

import clo.demos.experts as experts
from clo.demos.experts_cabinet import CABINET_EXPERTS
from clo.demos.hdf5 import record_demos, replay_demo
from clo.sim import cabinet as cb
from clo.sim.cases import make_case, make_cases
from clo.sim.registry import get_task
from clo.sim.tasks.cabinet_tasks import (CLOSE_ROBOT_BACK, CLOSE_SUCCESS, INSIDE_FULL_TH, OPEN_TH, CloseDrawer,
                                         OpenCabinet, PickPlaceCounterToCabinet, bbox_corners,
                                         counter_to_cabinet_success, doors_open, drawer_close_success, half_extents,
                                         obj_inside_region, robot_back_room)
from clo.sim.tasks.open_drawer import OpenDrawer, drawer_open_fraction
from clo.sim.tasks.predicates import GRIPPER_FAR, gripper_obj_far, joint_norm

TASKS = {"CloseDrawer": CloseDrawer, "OpenCabinet": OpenCabinet,
         "PickPlaceCounterToCabinet": PickPlaceCounterToCabinet}
HORIZONS = {"CloseDrawer": 450, "OpenCabinet": 1050, "PickPlaceCounterToCabinet": 750}


@pytest.fixture(scope="module")
def envs():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = TASKS[name](make_case(name, "train", 0))
        return cache[name]
    return get


@pytest.fixture
def with_experts(monkeypatch):
    monkeypatch.setattr(experts, "EXPERTS", {**experts.EXPERTS, **CABINET_EXPERTS})


def layout_of(name, split, index):
    """Sample only the layout of a case (cheap: no simulator)."""
    env = TASKS[name].__new__(TASKS[name])
    env._sample_case(make_case(name, split, index))
    return env


def find_case(name, pred, split="val", limit=40):
    for i in range(limit):
        if pred(layout_of(name, split, i)):
            return make_case(name, split, i)
    raise AssertionError(f"no {name} case in {split}[0:{limit}] satisfies the condition")


# ---------------------------------------------------------------- pure predicates
def test_drawer_close_threshold():
    assert CLOSE_SUCCESS == 0.05
    assert drawer_close_success(0.04) and drawer_close_success(0.0) and drawer_close_success(0.05)
    assert not drawer_close_success(0.06) and not drawer_close_success(1.0)


def test_joint_norm_and_is_open():
    r = cb.HINGE_RANGE
    assert joint_norm(0.0, -r, 0.0) == pytest.approx(0.0) and joint_norm(-r, -r, 0.0) == pytest.approx(1.0)
    assert joint_norm(0.0, 0.0, r) == pytest.approx(0.0) and joint_norm(r, 0.0, r) == pytest.approx(1.0)
    assert joint_norm(-0.3 * r, -r, 0.0) == pytest.approx(0.3)  # qmin < 0: 1 - (q - qmin)/(qmax - qmin)
    assert OPEN_TH == 0.90
    for lo, hi, sign in ((-r, 0.0, -1), (0.0, r, 1)):
        assert not doors_open([sign * 0.89 * r], [(lo, hi)]) and doors_open([sign * 0.91 * r], [(lo, hi)])
    both = [(-r, 0.0), (0.0, r)]
    assert doors_open([-0.91 * r, 0.95 * r], both)
    assert not doors_open([-0.95 * r, 0.89 * r], both) and not doors_open([-0.89 * r, 0.95 * r], both)


def test_bbox_corners_and_full_inside_check():
    lo, hi = [0.0, 0.0, 1.0], [0.4, 0.3, 1.4]
    half = half_extents("cylinder", [0.03, 0.05])
    assert half.tolist() == [0.03, 0.03, 0.05]
    assert half_extents("box", [0.01, 0.02, 0.03]).tolist() == [0.01, 0.02, 0.03]
    assert half_extents("ball", [0.04]).tolist() == [0.04] * 3
    c = bbox_corners([0.2, 0.15, 1.06], np.eye(3), half)
    assert c.shape == (8, 3) and np.allclose(c.min(0), [0.17, 0.12, 1.01]) and np.allclose(c.max(0), [0.23, 0.18, 1.11])
    assert obj_inside_region(c, lo, hi)
    # the region grows by 0.05: a corner 0.04 past the wall is in, one 0.06 past it is out
    assert INSIDE_FULL_TH == 0.05
    assert obj_inside_region(bbox_corners([0.4 + 0.04 - 0.03, 0.15, 1.06], np.eye(3), half), lo, hi)
    assert not obj_inside_region(bbox_corners([0.4 + 0.06 - 0.03, 0.15, 1.06], np.eye(3), half), lo, hi)
    # rotation: a box turned 90 degrees about z swaps its x and y extents
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    c = bbox_corners([0, 0, 0], rz, [0.1, 0.02, 0.01])
    assert np.allclose(c.max(0), [0.02, 0.1, 0.01])


def test_gripper_far_and_combined_success():
    assert GRIPPER_FAR == 0.25
    assert not gripper_obj_far([0, 0, 0], [0.24, 0, 0]) and gripper_obj_far([0, 0, 0], [0.26, 0, 0])
    lo, hi = [0.0, 0.0, 1.0], [0.4, 0.3, 1.4]
    c = bbox_corners([0.2, 0.15, 1.06], np.eye(3), [0.03, 0.03, 0.05])
    assert counter_to_cabinet_success(c, lo, hi, [0.2, -0.2, 1.06], [0.2, 0.15, 1.06])
    assert not counter_to_cabinet_success(c, lo, hi, [0.2, -0.05, 1.06], [0.2, 0.15, 1.06])


# ---------------------------------------------------------------- the fixture alone
def compile_alone(spec) -> mujoco.MjModel:
    root = ET.Element("mujoco")
    ET.SubElement(root, "compiler", angle="radian")  # as robosuite compiles
    ET.SubElement(root, "worldbody").append(cb.wall_cabinet(spec))
    return mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))


HANDLE_GEOMS = {"bar": ("handle",), "recessed": ("handle_lip", "handle_back", "handle_floor"),
                "knob": ("handle_neck", "handle_knob")}


@pytest.mark.parametrize("handle", sorted(HANDLE_GEOMS))
@pytest.mark.parametrize("doors,hinge", [("single", "left"), ("single", "right"), ("double", "left")])
def test_wall_cabinet_joints_compile(doors, hinge, handle):
    spec = cb.WallCabinetSpec("cab", x=0.1, y=0.3, z=1.05, width=0.5 if doors == "single" else 0.7,
                              doors=doors, hinge=hinge, handle=handle)
    m = compile_alone(spec)
    want = {"single": {"left": {"cab_doorhinge": (-1.57, 0.0)}, "right": {"cab_doorhinge": (0.0, 1.57)}},
            "double": {"left": {"cab_leftdoorhinge": (-1.57, 0.0), "cab_rightdoorhinge": (0.0, 1.57)}}}[doors][hinge]
    assert {m.joint(i).name for i in range(m.njnt)} == set(want)
    for name, rng in want.items():
        j = m.joint(name)
        assert tuple(np.round(j.range, 4)) == rng and np.allclose(j.axis, [0, 0, 1])
        assert m.dof_damping[j.dofadr[0]] == pytest.approx(2.0)
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    for d in spec.door_infos:
        for part in ("panel", *HANDLE_GEOMS[handle]):
            m.geom(f"cab_{d.key}_{part}")
        # the grasp site stands in front of the door, on the handle's side of the door's middle
        site = data.site(spec.handle_site(d.key)).xpos
        assert spec.y - 0.09 < site[1] < spec.y - 0.03
        assert d.sign * (site[0] - (spec.x + d.hinge_x)) > d.width / 2
    lo, hi = spec.shelf_region()
    assert cb.SHELF_Z_RANGE[0] <= lo[2] <= cb.SHELF_Z_RANGE[1] and hi[2] == pytest.approx(spec.z + spec.height - spec.thickness)
    assert lo[1] == pytest.approx(spec.y) and hi[1] == pytest.approx(spec.y + spec.depth - spec.thickness)


def test_opening_a_door_swings_its_handle_towards_the_robot():
    for hinge in ("left", "right"):
        spec = cb.WallCabinetSpec("cab", doors="single", hinge=hinge, width=0.5)
        m = compile_alone(spec)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        closed = d.site(spec.handle_site("door")).xpos.copy()
        d.qpos[0] = spec.door("door").open_q
        mujoco.mj_forward(m, d)
        opened = d.site(spec.handle_site("door")).xpos.copy()
        assert opened[1] < closed[1] - 0.3  # out towards -y
        assert abs(opened[0] - spec.door("door").hinge_x) < 0.1  # next to its hinge


# ---------------------------------------------------------------- tasks in the simulator
def test_close_drawer_initial_state_and_threshold(envs):
    env = envs("CloseDrawer")
    env.reset_to_case(make_case("CloseDrawer", "val", 0))
    meta = env.layout.meta
    assert 0.27 <= meta["drawer_init_fraction"] <= 1.0
    assert env.open_fraction() == pytest.approx(meta["drawer_init_fraction"], abs=0.02)
    assert not env.check_success()
    assert env.instruction() == f"Close the {meta['drawer_side']} drawer." and get_task(env.task_name).horizon == 450
    # the utensil came out with the drawer: it lies over the drawer bottom
    obj = next(o for o in env.objects if o.name.startswith("obj_"))
    y = env.body_pos(obj.root_body)[1]
    q = env.joint_qpos(env.drawer.joint_name)
    assert q < y < q + env.drawer.drawer_depth
    depth = env.drawer.drawer_depth
    for fraction, expected in ((0.06, False), (0.04, True), (0.0, True), (0.5, False)):
        env.set_joint_qpos(env.drawer.joint_name, -fraction * 0.55 * depth)
        assert env.open_fraction() == pytest.approx(fraction)
        assert env.check_success() is expected
    assert drawer_open_fraction(meta["drawer_init_q"], depth) == pytest.approx(meta["drawer_init_fraction"])


@pytest.mark.parametrize("doors", ["single", "double"])
def test_open_cabinet_threshold_per_door(envs, doors):
    env = envs("OpenCabinet")
    env.reset_to_case(find_case("OpenCabinet", lambda e: e.cabinet.doors == doors))
    keys = [d.key for d in env.cabinet.door_infos]
    assert len(keys) == (1 if doors == "single" else 2)
    assert all(n == pytest.approx(0.0, abs=0.01) for n in env.door_norms().values()) and not env.check_success()
    assert env.instruction() == ("Open the cabinet door." if doors == "single" else "Open the cabinet doors.")
    for key in keys:
        env.set_door_norm(key, 0.91)
    assert env.check_success()
    for key in keys:
        env.set_door_norm(key, 0.89)
        assert env.door_norm(key) == pytest.approx(0.89)
        assert not env.check_success()
        env.set_door_norm(key, 0.91)
        assert env.check_success()
    assert get_task(env.task_name).horizon == 1050


def test_pick_place_cabinet_inside_check(envs):
    env = envs("PickPlaceCounterToCabinet")
    env.reset_to_case(make_case("PickPlaceCounterToCabinet", "val", 0))
    meta = env.layout.meta
    assert all(0.88 <= n <= 1.0 for n in env.door_norms().values())
    assert not env.check_success() and not env.obj_inside()
    assert env.obj_pos("obj")[2] < env.cabinet.z  # starts on the counter, under the cabinet's height
    assert env.instruction() == f"Pick the {meta['obj_category']} from the counter and place it in the cabinet."
    lo, hi = (np.array(v) for v in (meta["shelf_region"]["lo"], meta["shelf_region"]["hi"]))
    spec = env.layout.objects[0]
    half = half_extents(spec.shape, spec.size)
    z = lo[2] + half[2] + 0.002
    centre = np.array([(lo[0] + hi[0]) / 2, lo[1] + 0.10, z])
    env.set_obj_pose("obj", centre)
    assert env.obj_inside()
    assert gripper_obj_far(env.eef_pos(), centre) and env.check_success()
    # one side out: the +x corners 0.04 past the wall are inside (th 0.05), 0.06 past are not
    for past, inside in ((0.04, True), (0.06, False)):
        env.set_obj_pose("obj", [hi[0] + past - half[0], centre[1], z])
        assert env.obj_inside() is inside and env.check_success() is inside
    # ... and likewise at the back, through the back wall region (y)
    for past, inside in ((0.04, True), (0.06, False)):
        env.set_obj_pose("obj", [centre[0], hi[1] + past - half[1], z])
        assert env.obj_inside() is inside


@pytest.mark.parametrize("name", sorted(TASKS))
def test_same_seed_same_initial_state(envs, name):
    env = envs(name)
    case = make_case(name, "train", 3)
    env.reset_to_case(case)
    s0, meta0 = env.sim.get_state().flatten().copy(), env.ep_meta
    env.reset_to_case(make_case(name, "train", 4))
    s1 = env.sim.get_state().flatten().copy()
    env.reset_to_case(case)
    s2 = env.sim.get_state().flatten().copy()
    assert np.array_equal(s0, s2) and json.dumps(meta0, default=float) == json.dumps(env.ep_meta, default=float)
    assert s1.shape != s0.shape or not np.allclose(s0, s1)
    assert get_task(env.task_name).horizon == HORIZONS[name]


def test_different_seeds_randomise_the_layout():
    def facts(name, i):
        e = layout_of(name, "train", i)
        m = e.layout.meta
        return e, m, tuple(np.round(e.layout.robot_task_pos(), 4))

    cab = [facts("OpenCabinet", i) for i in range(12)]
    assert len({m["cabinet_x"] for _, m, _ in cab}) == 12 and len({r for _, _, r in cab}) == 12
    assert {m["cabinet_doors"] for _, m, _ in cab} == {"single", "double"}
    assert len({m["cabinet_width"] for _, m, _ in cab}) == 12
    for e, m, r in cab:  # robot 0.20 m out from the counter front, lined up with the cabinet
        assert abs(r[0] - m["cabinet_x"]) <= 0.15 and -0.40 <= r[1] <= -0.30
        lo = m["shelf_region"]["lo"]
        assert cb.SHELF_Z_RANGE[0] <= lo[2] <= cb.SHELF_Z_RANGE[1]  # the shelf surface: RoboCasa's band
        assert 1.10 <= m["cabinet_bottom_z"] <= 1.40
        assert 2 <= len(e.layout.objects) <= 4  # one object inside, 1-3 distractors
    pp = [facts("PickPlaceCounterToCabinet", i) for i in range(12)]
    assert {m["cabinet_handle"] for _, m, _ in cab + pp} == {"bar", "recessed", "knob"}
    assert len({tuple(e.layout.objects[0].pos) for e, _, _ in pp}) == 12
    assert len({m["obj_category"] for _, m, _ in pp}) >= 3
    for e, m, _ in pp:
        obj = e.layout.objects[0]
        reg = m["obj_region"]
        assert reg["x0"] <= obj.pos[0] <= reg["x1"] and reg["y0"] <= obj.pos[1] <= reg["y1"]
        assert reg["x1"] - reg["x0"] <= 0.60 + 1e-9
        assert all(0.90 <= n <= 1.0 for n in m["door_init_norms"].values())
        assert any(o.name == "distr_cab" for o in e.layout.objects)
    cd = [facts("CloseDrawer", i) for i in range(12)]
    assert len({m["drawer_init_q"] for _, m, _ in cd}) == 12
    assert {m["drawer_side"] for _, m, _ in cd} == {"left", "right"}


def test_close_drawer_varies_what_an_open_loop_push_depends_on():
    """A replayed push closes the drawer only where its handle and face stand where the demo's
    did: 30 dev cases open the drawer from RoboCasa's ~0.3 to fully open, and stand the base at
    distances to the counter front that differ by well over the 1.5 cm a short push may miss by;
    the base keeps DRIVE_ROOM from an island or a run across the aisle."""
    fractions, ys = [], []
    for i in range(30):
        e = layout_of("CloseDrawer", "train", i)
        m, lay = e.layout.meta, e.layout
        fractions.append(m["drawer_init_fraction"])
        ys.append(lay.robot_task_pos()[1])
        # OpenDrawer's layout from the same random stream: the base before it steps back
        opened = OpenDrawer.__new__(OpenDrawer).sample_layout(
            CloseDrawer._case_rngs(make_case("CloseDrawer", "train", i))[0])
        assert 0.0 <= m["robot_back"] <= robot_back_room(opened) <= CLOSE_ROBOT_BACK
        assert lay.robot_task_pos()[1] == pytest.approx(opened.robot_task_pos()[1] - m["robot_back"])
    assert min(fractions) < 0.40 and max(fractions) > 0.90
    assert max(ys) - min(ys) > 0.15


def test_variation_records_every_cabinet_and_drawer_variant():
    """meta["variation"] names the fixture variant, hinge side and handle type; 30 dev cases of
    each task draw every value."""
    want = {"OpenCabinet": {"fixture_variant": {"single_door", "double_door"},
                            "hinge_side": {"left", "right", "both"}, "handle_type": {"bar", "recessed", "knob"}},
            "CloseDrawer": {"fixture_variant": {"narrow_drawer", "medium_drawer", "wide_drawer"},
                            "handle_type": {"bar", "recessed", "knob"}}}
    want["PickPlaceCounterToCabinet"] = want["OpenCabinet"]
    for name, dims in want.items():
        seen = {k: set() for k in dims}
        for i in range(30):
            e = layout_of(name, "train", i)
            var, m = e.layout.meta["variation"], e.layout.meta
            for k in dims:
                seen[k].add(var[k])
            if name != "CloseDrawer":
                assert var["fixture_variant"] == f"{m['cabinet_doors']}_door" and var["handle_type"] == m["cabinet_handle"]
                assert var["hinge_side"] == (m["cabinet_hinge"] if m["cabinet_doors"] == "single" else "both")
            else:
                assert 0.76 <= m["drawer_top"] <= 0.88 and m["drawer_top"] - e.drawer.drawer_height / 2 >= 0.70
        assert seen == dims, name


# ---------------------------------------------------------------- slow: experts and demos
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_expert_succeeds_on_fresh_cases(envs, name):
    env, wins = envs(name), 0
    for i in range(20, 40):  # fresh dev Train cases (demos use the first ones)
        env.reset_to_case(make_case(name, "train", i))
        expert = CABINET_EXPERTS[name](env)
        wins += any(env.step_action(expert.act()) for _ in range(get_task(env.task_name).horizon))
    assert wins >= 18, f"{name}: expert succeeded on {wins}/20"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_demo_records_and_replays_to_success(envs, name, tmp_path, with_experts):
    env = envs(name)
    path = tmp_path / "demos.hdf5"
    cases = make_cases(name, "train", 1)
    record_demos(env, cases, path)
    with h5py.File(path, "r") as f:
        g = f["data/demo_0"]
        assert len(g["states"]) == len(g["actions"]) == g.attrs["num_samples"] and g["actions"].shape[1] == 12
        meta = json.loads(g.attrs["ep_meta"])
        assert meta["task"] == name and meta["case"]["case_id"] == cases[0].case_id
        assert replay_demo(env, g)
