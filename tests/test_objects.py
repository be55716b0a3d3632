"""The object library (clo.sim.objects) and the kitchen scene builder (clo.sim.scene)."""
import mujoco
import numpy as np
import pytest

from clo.sim import objects as ob
from clo.sim import scene as sc
from clo.sim.spec import ObjectSpec

REQUIRED_KINDS = {"mug", "cup", "bowl", "fruit", "can", "box", "container", "cookware"}


def specs_of_every_category(seed=0):
    rng = np.random.default_rng(seed)
    return [ob.sample_object(rng, c) for c in sorted(ob.CATEGORIES)]


def model_of(specs) -> mujoco.MjModel:
    """A world with a floor and the specs' objects (their robosuite MJCF), compiled by MuJoCo."""
    from robosuite.models.arenas import EmptyArena
    from robosuite.models.tasks import ManipulationTask  # noqa: F401  (robosuite import order)
    from robosuite.models.world import MujocoWorldBase

    world = MujocoWorldBase()
    world.merge(EmptyArena())
    roots = {}
    for i, s in enumerate(specs):
        obj = ob.build_object(s)
        body = obj.get_obj()
        body.set("pos", f"{0.3 * i} 0 {s.half_height + 0.01}")
        world.merge_assets(obj)
        world.worldbody.append(body)
        roots[s.name] = obj.root_body
    return world.get_model(mode="mujoco"), roots


def test_required_kinds_and_groups_exist():
    kinds = set(ob.KINDS) | set(ob.GROUPS)
    assert REQUIRED_KINDS <= kinds
    assert {"apple", "orange", "lemon"} <= set(ob.resolve("fruit"))
    assert {"plate", "bowl"} <= set(ob.resolve("container"))
    assert {"pot", "pan"} <= set(ob.resolve("cookware"))
    for g in ("graspable", "washable", "sink_food", "microwavable", "shelf", "shelf_back", "drawer", "distractor"):
        assert ob.resolve(g), g
    with pytest.raises(KeyError, match="unknown object"):
        ob.resolve("unicorn")


def test_every_category_builds_and_loads_in_mujoco():
    specs = specs_of_every_category()
    m, roots = model_of(specs)
    d = mujoco.MjData(m)
    for _ in range(50):
        mujoco.mj_step(m, d)
    assert np.all(np.isfinite(d.qpos))
    names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)}
    assert set(roots.values()) <= names
    geoms = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)}
    assert {"obj_mug_body", "obj_mug_handle"} <= geoms and "obj_apple_g0" in geoms
    # the simulated mass of each body is density x volume (a mug: plus its handle)
    for s in specs:
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, roots[s.name])
        sim_mass = float(m.body_subtreemass[bid])
        assert sim_mass == pytest.approx(ob.mass(s), rel=0.02), s.category


def test_masses_frictions_and_graspable_sizes_are_sane():
    for seed in range(5):
        for s in specs_of_every_category(seed):
            cat = ob.CATEGORIES[s.category]
            m = ob.mass(s)
            limit = 3.0 if cat.kind == "cookware" else 1.0
            assert 0.005 < m < limit, (s.category, m)
            assert 0.5 <= s.friction[0] <= 1.5 and 0 < s.friction[1] < 0.05 and 0 < s.friction[2] < 0.01
            assert all(0 <= c <= 1 for c in s.rgba) and len(s.rgba) == 4 and s.rgba[3] == 1
            assert 100 <= s.density <= 2000
    # what the Panda (8 cm opening) top-grasps fits between its fingers with >= 6 mm a side
    for key in ("graspable", "washable", "sink_food"):
        fit = {"sink_food": dict(fit_max=(0.030, 0.030, 1.0), fit_min=(0, 0, 0.025))}.get(key, {})
        rng = np.random.default_rng(1)
        for _ in range(200):
            s = ob.sample_object(rng, key, **fit)
            assert ob.graspable_width(s) <= ob.GRIPPER_OPENING - 0.012, (key, s.category, s.size)
            assert 0.03 <= ob.mass(s) <= 0.25, (key, s.category, ob.mass(s))


def test_at_least_40_categories_with_yaw_dependent_and_composite_shapes():
    assert len(ob.CATEGORIES) >= 40
    recipes = {c.recipe for c in ob.CATEGORIES.values()} - {None}
    assert {"bottle", "bottle_lying", "carton", "kettle", "coffee_cup", "spray"} <= recipes
    picks = set(ob.resolve("graspable")) | set(ob.resolve("washable"))
    lying = {c for c in picks if ob.CATEGORIES[c].recipe == "bottle_lying"}
    boxes = {c for c in picks if ob.CATEGORIES[c].shape == "box" and ob.CATEGORIES[c].recipe != "bottle_lying"}
    assert len(lying) >= 2 and len(boxes) >= 3 and "mug" in picks


def test_mug_handles_point_anywhere():
    rng = np.random.default_rng(0)
    angles = np.array([ob.sample_object(rng, "mug").handle for _ in range(400)])
    assert angles.min() >= -np.pi and angles.max() < np.pi
    counts = np.histogram(angles, bins=8, range=(-np.pi, np.pi))[0]
    assert counts.min() > 25, counts


def test_colours_are_shared_across_categories_of_different_kinds():
    kinds = {}
    for c in ob.CATEGORIES.values():
        for colour in c.palette:
            kinds.setdefault(colour, set()).add(c.kind)
    assert set(kinds) == set(ob.COLOURS)
    assert all(len(k) >= 2 for k in kinds.values()), {c: k for c, k in kinds.items() if len(k) < 2}


def _settle(specs, yaws, kick: float = 0.0, seconds: float = 1.0):
    """Drop the specs (turned by yaws) on a floor, optionally pushed sideways at ``kick`` m/s
    along their own y (across a lying bottle's axis); their final speed, tilt and drift."""
    m, roots = model_of(specs)
    d = mujoco.MjData(m)
    bids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, roots[s.name]) for s in specs]
    for b, yaw in zip(bids, yaws):
        qa, qv = m.jnt_qposadr[m.body_jntadr[b]], m.jnt_dofadr[m.body_jntadr[b]]
        d.qpos[qa + 3:qa + 7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        d.qvel[qv:qv + 2] = kick * np.array([-np.sin(yaw), np.cos(yaw)])
    mujoco.mj_forward(m, d)
    start = d.xpos[bids].copy()
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    out = []
    for i, b in enumerate(bids):
        qv = m.jnt_dofadr[m.body_jntadr[b]]
        out.append((float(np.linalg.norm(d.qvel[qv:qv + 6])), float(d.xmat[b].reshape(3, 3)[2, 2]),
                    float(np.linalg.norm(d.xpos[b, :2] - start[i, :2]))))
    return out


def test_every_category_rests_stably_where_placed():
    specs = specs_of_every_category(2)
    yaws = np.linspace(0, np.pi, len(specs))
    for s, (speed, up, drift) in zip(specs, _settle(specs, yaws)):
        assert speed < 0.01 and up > 0.999 and drift < 0.005, (s.category, speed, up, drift)


def test_flat_based_objects_stop_when_pushed():
    """A sideways push (0.15 m/s) slides anything without a round base to a stop, upright; a lying
    bottle is pushed across its axis and must not roll away."""
    specs = [s for s in specs_of_every_category(3) if s.shape != "ball" and s.recipe != "pear"]
    yaws = np.linspace(-np.pi / 4, np.pi / 4, len(specs))
    for s, (speed, up, drift) in zip(specs, _settle(specs, yaws, kick=0.15, seconds=1.5)):
        assert speed < 0.01 and up > 0.99 and drift < 0.05, (s.category, speed, up, drift)


def test_sampling_is_deterministic_per_seed_and_varies_across_seeds():
    def draw(seed):
        rng = np.random.default_rng(seed)
        return [vars(ob.sample_object(rng, k, name=f"o{i}"))
                for i, k in enumerate(["distractor", "graspable", "fruit", "container", "cookware", "mug"])]

    assert draw(3) == draw(3)
    assert draw(3) != draw(4)
    rng = np.random.default_rng(0)
    cats = {ob.sample_object(rng, "distractor").category for _ in range(400)}
    assert cats == set(ob.resolve("distractor"))
    sizes = {tuple(ob.sample_object(rng, "apple").size) for _ in range(10)}
    assert len(sizes) == 10


def test_sample_object_respects_names_yaw_and_fit():
    rng = np.random.default_rng(0)
    s = ob.sample_object(rng, "cup")
    assert s.name == "obj_cup" and s.category == "cup" and s.shape == "cylinder"
    assert -np.pi / 4 <= s.yaw <= np.pi / 4
    s = ob.sample_object(rng, "mug", name="m", yaw_range=(1.0, 1.2), handle_angle=-2.0)
    assert s.name == "m" and 1.0 <= s.yaw <= 1.2 and s.handle == -2.0
    for _ in range(50):
        p = ob.sample_object(rng, "plate", fit_max=(0.08, 0.08, 0.008))
        assert p.size[0] <= 0.08 and p.size[1] <= 0.008
        c = ob.sample_object(rng, "container", fit_min=(0.08, 0.08, 0.0))
        assert c.size[0] >= 0.08
    with pytest.raises(ValueError, match="fits"):
        ob.sample_object(rng, "pot", fit_max=(0.05, 0.05, 0.05))


def test_footprint_covers_the_handle():
    rng = np.random.default_rng(0)
    mug = ob.sample_object(rng, "mug")
    assert ob.footprint_radius(mug) > mug.size[0] + 0.02
    box = ObjectSpec("b", "box", "box", [0.03, 0.04, 0.05], [1, 0, 0, 1], [0, 0, 0])
    assert ob.footprint_radius(box) == pytest.approx(0.05)


# ------------------------------------------------------------------ scene builder
def test_box_distance_and_clearance():
    assert sc.box_distance((0.5, 0.5), (0, 1, 0, 1)) == 0
    assert sc.box_distance((1.3, 0.5), (0, 1, 0, 1)) == pytest.approx(0.3)
    assert sc.box_distance((1.3, 1.4), (0, 1, 0, 1)) == pytest.approx(0.5)
    assert sc.footprints_clear((2.0, 0.3), 0.05, [((2.2, 0.3), 0.05)], [(0, 1, 0, 1)], gap=0.04)
    assert not sc.footprints_clear((2.0, 0.3), 0.05, [((2.12, 0.3), 0.05)], [], gap=0.04)
    assert not sc.footprints_clear((1.04, 0.3), 0.05, [], [(0, 1, 0, 1)])


@pytest.mark.parametrize("seed", range(200))
def test_distractors_never_overlap_each_other_or_keep_out(seed):
    rng = np.random.default_rng(seed)
    ref = float(rng.uniform(-0.6, 0.6))
    scene = sc.KitchenScene(rng, ref)
    scene.counter_run()
    scene.place_robot()
    hw = float(rng.uniform(0.1, 0.45))
    scene.keep_out_fixture(ref, hw, 0.08)
    side = float(rng.choice([-1, 1]))
    scene.keep_out(ref + side * (hw + 0.1), ref + side * (hw + 0.5), -1.0, 0.4)
    task_obj = ob.sample_object(rng, "graspable", name="obj")
    scene.add(scene.on_counter(task_obj, ref - side * (hw + 0.3), 0.2))
    distr = scene.add_distractors(n_range=(3, 7))
    assert 3 <= len(distr) <= 6
    placed = [task_obj] + distr
    for i, a in enumerate(placed):
        ra = ob.footprint_radius(a)
        assert a.pos[2] == pytest.approx(sc.COUNTER_TOP + a.half_height + sc.DROP)
        assert scene.x0 + sc.END_MARGIN - 1e-9 <= a.pos[0] - ra and a.pos[0] + ra <= scene.x1 - sc.END_MARGIN + 1e-9
        assert a.pos[1] - ra >= sc.FRONT_MARGIN - 1e-9 and a.pos[1] + ra <= sc.COUNTER_DEPTH - sc.BACK_MARGIN + 1e-9
        for b in placed[i + 1:]:
            d = np.hypot(a.pos[0] - b.pos[0], a.pos[1] - b.pos[1])
            assert d >= ra + ob.footprint_radius(b) + sc.MIN_GAP - 1e-9
        if a in distr:
            assert all(sc.box_distance(a.pos, k) >= ra - 1e-9 for k in scene.keep_outs)
    assert [o.name for o in distr] == [f"distr_counter_{i}" for i in range(len(distr))]


def test_scene_is_deterministic_and_names_fixtures():
    def build(seed):
        rng = np.random.default_rng(seed)
        s = sc.KitchenScene(rng, 0.1)
        s.counter_run(gap=(-0.2, 0.4), built_in=True)
        s.place_robot()
        s.add_distractors()
        return s.layout({"k": 1})

    a, b, c = build(5), build(5), build(6)
    assert [vars(o) for o in a.objects] == [vars(o) for o in b.objects] and a.robot_pos == b.robot_pos
    assert a.robot_pos != c.robot_pos
    assert {"counter_left", "counter_right", "countertop_left", "countertop_right"} <= set(a.fixture_classes)
    assert a.robot_yaw == pytest.approx(np.pi / 2 + a.frame[3])   # the kitchen's world yaw (clo.sim.layouts)
    assert a.meta["k"] == 1 and a.meta["counter_keep_out"] == []
    lat, y = a.robot_task_pos()
    assert abs(lat - 0.1) <= sc.ROBOT_LATERAL_JITTER
    assert abs(y + sc.BASE_CLEARANCE + sc.BASE_FRONT_EXTENT) <= sc.ROBOT_DEPTH_JITTER
    rng = np.random.default_rng(0)
    s = sc.KitchenScene(rng, 0.0)
    s.counter_run(gap=(-0.3, 0.3))
    with pytest.raises(RuntimeError, match="place_robot"):
        s.layout({})
    s.place_robot()
    assert {"counter_left", "counter_right", "countertop"} <= set(s.layout({}).fixture_classes)


def test_no_free_spot_is_an_error():
    rng = np.random.default_rng(0)
    s = sc.KitchenScene(rng, 0.0)
    s.keep_out(s.x0 - 0.1, s.x1 + 0.1)  # the whole run, once its ends are drawn
    with pytest.raises(RuntimeError, match="no free worktop spot"):
        s.free_spot(0.04)


@pytest.mark.parametrize("task", ["OpenDrawer", "TurnOffSinkFaucet", "PickPlaceCounterToSink",
                                  "PickPlaceSinkToCounter", "TurnOnMicrowave", "OpenCabinet",
                                  "PickPlaceCounterToCabinet", "TurnOnStove", "CoffeeSetupMug",
                                  "StartCoffeeMachine"])
def test_task_layouts_keep_counter_objects_apart(task):
    """Over many case seeds: counter distractors (1-3) stay clear of each other, of the task's
    keep-out boxes and of every other counter object."""
    from clo.sim.cases import make_case
    from clo.sim.registry import get_task

    cls = get_task(task).env_class()
    env = cls.__new__(cls)  # layout sampling only, no MuJoCo model
    for i in range(40):
        case = make_case(task, "test", 5000 + i)
        lay = env.sample_layout(np.random.default_rng(np.random.SeedSequence(case.seed).spawn(2)[0]))
        distr = [o for o in lay.objects if o.name.startswith("distr_counter_")]
        assert 1 <= len(distr) <= 3
        on_counter = [o for o in lay.objects if abs(o.pos[2] - (sc.COUNTER_TOP + o.half_height)) < 0.01]
        assert set(o.name for o in distr) <= set(o.name for o in on_counter)
        keep_out = lay.meta["counter_keep_out"]
        assert keep_out, task
        for a in distr:
            assert all(sc.box_distance(a.pos, k) >= ob.footprint_radius(a) - 1e-9 for k in keep_out), (task, i)
            for b in on_counter:
                if b is a:
                    continue
                d = np.hypot(a.pos[0] - b.pos[0], a.pos[1] - b.pos[1])
                assert d >= ob.footprint_radius(a) + ob.footprint_radius(b) + sc.MIN_GAP - 1e-9, (task, i)


def test_geom_table_labels_mug_parts_with_the_object_and_its_category():
    from clo.obs.builder import geom_table
    from clo.sim.cases import make_case
    from clo.sim.registry import make_env

    case = make_case("CoffeeSetupMug", "train", 0)
    env = make_env("CoffeeSetupMug", case)
    env.reset_to_case(case)
    rows = {r["geom"]: r for r in geom_table(env)}
    for part in ("body", "handle"):
        r = rows[f"obj_mug_{part}"]
        assert (r["instance"], r["class"], r["part"]) == ("obj_mug", "mug", part)
    d = next(o for o in env.layout.objects if o.name == "distr_counter_0")
    r = next(r for r in rows.values() if r["instance"] == "distr_counter_0")
    assert r["class"] == d.category


@pytest.mark.parametrize("task,target", [("PickPlaceCounterToSink", "obj"), ("PickPlaceSinkToCounter", "obj"),
                                         ("PickPlaceCounterToCabinet", "obj"), ("CoffeeSetupMug", "obj_mug")])
def test_no_pick_target_has_a_colour_of_its_own(task, target):
    """Over dev cases, each target's colour is also in the palette of another object category."""
    from clo.sim.cases import make_case
    from clo.sim.registry import get_task

    by_colour = {}
    for c in ob.CATEGORIES.values():
        for colour in c.palette:
            by_colour.setdefault((*ob.COLOURS[colour], 1.0), set()).add(c.name)
    cls = get_task(task).env_class()
    for i in range(30):
        lay = cls.layout_for(make_case(task, "train", i))
        spec = next(o for o in lay.objects if o.name == target)
        assert by_colour[tuple(spec.rgba)] - {spec.category}, (task, i, spec.category, spec.rgba)
