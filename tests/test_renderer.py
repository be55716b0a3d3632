"""SharedContextRenderer: the same pixels as mujoco.Renderer, episode after episode on one GL context."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import mujoco
import numpy as np
import pytest

from clo.obs.renderer import SharedContextRenderer
from clo.sim.cases import make_cases
from clo.sim.registry import make_env
from clo.sim.spec import POLICY_CAMERAS


@pytest.fixture(scope="module")
def env():
    cases = make_cases("OpenDrawer", "test", 2)
    env = make_env("OpenDrawer", cases[0])
    env.cases = cases
    yield env
    env.close()


def _images(renderer, data, camera: int) -> dict[str, np.ndarray]:
    option = mujoco.MjvOption()
    option.geomgroup[0] = 0
    out = {}
    for mode in ("rgb", "depth", "segmentation"):
        renderer.disable_depth_rendering()
        renderer.disable_segmentation_rendering()
        if mode == "depth":
            renderer.enable_depth_rendering()
        elif mode == "segmentation":
            renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera=camera, scene_option=option)
        out[mode] = renderer.render().copy()
    return out


def test_images_equal_mujoco_renderers_across_models(env):
    """Two kitchens (two models) in turn on the shared context, each closed before the next, give
    mujoco.Renderer's images exactly; the second model's images are not the first's."""
    seen = []
    for case in env.cases:
        env.reset_to_case(case)
        model, data = env.sim.model._model, env.sim.data._data
        camera = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, POLICY_CAMERAS[0])
        with mujoco.Renderer(model, 96, 128) as stock:
            expected = _images(stock, data, camera)
        shared = SharedContextRenderer(model, 96, 128)
        got = _images(shared, data, camera)
        shared.close()
        for mode in expected:
            np.testing.assert_array_equal(got[mode], expected[mode], err_msg=f"{case.case_id} {mode}")
        assert got["rgb"].std() > 0  # a scene, not a blank frame
        seen.append(got["rgb"])
    assert not np.array_equal(seen[0], seen[1])


def test_renderers_share_one_context_per_size(env):
    model = env.sim.model._model
    a, b, c = (SharedContextRenderer(model, 64, 64), SharedContextRenderer(model, 64, 64),
               SharedContextRenderer(model, 32, 64))
    assert a._gl_context is b._gl_context and a._gl_context is not c._gl_context
    for r in (a, b, c):
        r.close()
    with pytest.raises(RuntimeError, match="after close"):
        a.render()


def test_too_large_an_image_names_the_framebuffer_setting(env):
    model = env.sim.model._model
    with pytest.raises(ValueError, match="offwidth"):
        SharedContextRenderer(model, 64, model.vis.global_.offwidth + 1)


def test_process_exits_cleanly_with_renderers_open(tmp_path):
    """The shared contexts are freed before the GL backend shuts down: no 'Exception ignored'
    tracebacks at the exit of every clo process that rendered."""
    script = tmp_path / "render_and_exit.py"
    script.write_text(textwrap.dedent("""
        import mujoco
        from clo.obs.renderer import SharedContextRenderer
        model = mujoco.MjModel.from_xml_string(
            "<mujoco><worldbody><light pos='0 0 2'/><geom type='sphere' size='.1'/></worldbody></mujoco>")
        data = mujoco.MjData(model)
        closed = SharedContextRenderer(model, 32, 32)
        closed.update_scene(data)
        assert closed.render().shape == (32, 32, 3)
        closed.close()
        left_open = SharedContextRenderer(model, 32, 32)
        left_open.update_scene(data)
        left_open.render()
        print("rendered")
    """))
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0 and "rendered" in out.stdout, out.stderr
    assert "Exception ignored" not in out.stderr and "Traceback" not in out.stderr, out.stderr
