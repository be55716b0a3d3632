"""Per-case appearance (clo.sim.appearance, styling, lighting, textures): draws, MJCF, restore."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import Counter

import mujoco
import numpy as np
import pytest

import clo.sim.kitchen_env as kitchen_env
from clo.sim import textures
from clo.sim.appearance import FAMILIES, STYLES, draw_style
from clo.sim.cases import make_case, make_cases
from clo.sim.lighting import LIGHT_SETUPS, MAX_LIGHTS
from clo.sim.registry import make_env
from clo.sim.spec import neutral_action
from clo.sim.styling import PREFIX, part_role

TASK = "TurnOnSinkFaucet"   # a sink scene: counter, cabinet panels, basin, faucet, handle


def test_draw_style_is_deterministic_and_varies():
    cases = make_cases("OpenDrawer", "train", 6)
    assert [draw_style(c) for c in cases] == [draw_style(c) for c in cases]
    assert len({repr(draw_style(c)) for c in cases}) == len(cases)
    other_task = make_case("CloseDrawer", "train", 0)
    assert repr(draw_style(other_task)) != repr(draw_style(cases[0]))


def test_every_style_family_and_light_setup_over_200_cases():
    styles = [draw_style(c) for c in make_cases("OpenDrawer", "train", 200)]
    counts = {k: Counter(s.variation()[k] for s in styles) for k in ("style", "texture_family", "light_setup")}
    assert set(counts["style"]) == set(STYLES)
    assert set(counts["texture_family"]) == set(FAMILIES)
    assert set(counts["light_setup"]) == set(LIGHT_SETUPS)
    flat_share = np.mean([s.family == "flat" for st in styles for s in st.surfaces.values()])
    assert flat_share < 0.35, "flat colour is a minority option"
    for st in styles:
        assert 1 <= len(st.lighting.lights) <= MAX_LIGHTS
        assert sum(light.castshadow for light in st.lighting.lights) <= 1
        assert not all(s.family == "flat" for s in st.surfaces.values())


@pytest.mark.parametrize("part,cls,role", [
    ("handle_bar", "drawer", "metal"), ("door_handle", "microwave", "metal"), ("start_button", "microwave", "metal"),
    ("handle_knob", "sink", "metal"), ("knob_front_left_cap", "stove", "metal"), ("knob_rear_fin", "stove", "dark"),
    ("slab", "counter", "counter"), ("top_front", "sink", "counter"), ("body", "counter", "panel"),
    ("drawer_front", "drawer", "panel"), ("basin_bottom", "sink", "metal"), ("door_window", "microwave", "dark"),
    ("bottom", "microwave", "appliance"), ("tower", "coffee_machine", "appliance"), ("drawer_left", "drawer", "interior"),
    ("body", "wall", "wall"), ("mystery", "unknown_class", "neutral"),
])
def test_part_roles(part, cls, role):
    assert part_role(part, cls) == role


def test_matching_handles_take_the_panel_material_on_cabinets_only():
    assert part_role("handle_bar", "drawer", matching_handles=True) == "panel"
    assert part_role("door_handle", "microwave", matching_handles=True) == "metal"
    assert part_role("basin_bottom", "sink", matching_handles=True) == "metal"


def test_bank_is_deterministic_and_tiles(tmp_path, monkeypatch):
    monkeypatch.setenv("CLO_CACHE_DIR", str(tmp_path))
    for family in textures.IMAGE_FAMILIES:
        img = textures.bank_image(family, 1)
        assert np.array_equal(img, textures.bank_image(family, 1))
        assert 0.55 <= img.min() and img.max() <= 1.0 and img.std() > 0.02
        # seamless: the wrap-around step is no larger than a typical step between neighbours
        for axis in (0, 1):
            inner = np.abs(np.diff(img, axis=axis)).mean()
            wrap = np.abs(np.take(img, 0, axis) - np.take(img, -1, axis)).mean()
            assert wrap < 4 * inner + 0.02
    path = textures.texture_path("wood", 2)
    assert path.is_file() and path.parent == (tmp_path / "textures").resolve()


def test_localize_points_at_this_machines_bank(tmp_path, monkeypatch):
    monkeypatch.setenv("CLO_CACHE_DIR", str(tmp_path))
    xml = '<texture name="t" type="cube" file="/elsewhere/clo_marble3_v%d.png"/>' % textures.BANK_VERSION
    out = textures.localize(xml)
    assert str(textures.texture_path("marble", 3)) in out and (tmp_path / "textures").is_dir()


@pytest.fixture(scope="module")
def styled():
    case = make_case(TASK, "train", 0)
    env = make_env(TASK, case)
    env.reset_to_case(case)
    yield case, env
    env.close()


def _fixture_geoms(env):
    """(geom id, name, instance) of every geom under a fixture body."""
    m = env.sim.model._model
    classes = env.layout.fixture_classes
    out = []
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        while b > 0:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            if name in classes:
                out.append((g, mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "", name))
                break
            b = int(m.body_parentid[b])
    return out


def test_styled_scene_gives_every_visible_fixture_geom_a_material(styled):
    case, env = styled
    m = env.sim.model._model
    geoms = _fixture_geoms(env)
    assert geoms
    mat_name = {}
    for g, name, _ in geoms:
        if m.geom_rgba[g][3] == 0 or m.geom_group[g] >= 3:
            continue
        assert m.geom_matid[g] >= 0, f"{name} has no material"
        mat_name[name] = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MATERIAL, int(m.geom_matid[g]))
        assert mat_name[name].startswith(PREFIX)
    # hardware shares its material with parts that are not hardware (no unique colour for targets)
    hardware = {mat for name, mat in mat_name.items() if "handle" in name}
    others = {mat for name, mat in mat_name.items() if "handle" not in name}
    assert hardware and hardware <= others
    assert m.nlight == len(draw_style(case).lighting.lights)
    assert env.layout.meta["variation"]["style"] == draw_style(case).name


def test_restore_regenerates_a_deleted_texture_bank(styled, tmp_path, monkeypatch):
    case, env = styled
    xml = env.model_xml()
    state = env.sim.get_state().flatten()
    root = ET.fromstring(xml)
    files = [t.get("file") for t in root.iter("texture") if t.get("file")]
    assert files and all(textures.cache_dir().name in f for f in files if "clo_" in f)
    monkeypatch.setenv("CLO_CACHE_DIR", str(tmp_path / "fresh"))   # nothing generated there yet
    again = make_env(TASK, case)
    again.restore(xml, state, case)
    assert np.array_equal(again.sim.get_state().flatten(), state)
    assert any((tmp_path / "fresh" / "textures").glob("clo_*.png"))
    again.close()


def test_styling_leaves_the_physics_unchanged(styled, monkeypatch):
    case, env = styled
    rng = np.random.default_rng(0)
    actions = [np.r_[rng.uniform(-0.5, 0.5, 6), neutral_action()[6:]] for _ in range(15)]

    def final_state(e):
        e.reset_to_case(case)
        for a in actions:
            e.step_action(a)
        return e.sim.get_state().flatten()

    styled_state = final_state(env)
    monkeypatch.setattr(kitchen_env, "apply_style", lambda *a, **k: {})
    plain = make_env(TASK, case)
    try:
        assert PREFIX not in plain.model_xml()
        assert np.array_equal(final_state(plain), styled_state)
    finally:
        plain.close()


def test_policy_cameras_are_neither_black_nor_blown_out(styled):
    _, env = styled
    m, d = env.sim.model._model, env.sim.data._data
    option = mujoco.MjvOption()
    option.geomgroup[0] = 0
    with mujoco.Renderer(m, 64, 64) as r:
        for cam in ("robot0_agentview_left", "robot0_agentview_right"):
            r.update_scene(d, camera=cam, scene_option=option)
            img = r.render().astype(float)
            assert 30 < img.mean() < 220 and (img.max(-1) >= 250).mean() < 0.05
