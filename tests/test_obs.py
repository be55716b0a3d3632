"""Observation builder + runtime on a real OpenDrawer env: ablations, laziness, geometry, videos,
interface text, and the worker pool. About a minute (software rendering)."""
from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from clo.obs.builder import ObservationBuilder
from clo.obs.schema import ABLATIONS, FIELDS, interface_dict, interface_markdown, present_fields
from clo.runtime.package import run_package_episode
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import SandboxConfig
from clo.runtime.evaluator import Evaluator
from clo.sim.cases import make_cases
from clo.sim.spec import POLICY_CAMERAS
from clo.sim.registry import make_env

TASK = "OpenDrawer"
CAMS = POLICY_CAMERAS
STATE = {"robot0_joint_pos", "robot0_joint_vel", "robot0_eef_pos", "robot0_eef_quat",
         "robot0_gripper_qpos", "robot0_gripper_qvel", "robot0_base_pos", "robot0_base_quat",
         "robot0_base_to_eef_pos", "robot0_base_to_eef_quat", "robot0_torso_qpos",
         "robot0_mobile_base_qpos"}
ALWAYS = {"instruction", "step", "action_history", "camera_names", "camera_intrinsics",
          "camera_extrinsics"}
CONTACT = {"contact_robot", "contact_gripper", "contact_left_finger", "contact_right_finger"}
RGB = {f"{c}_image" for c in CAMS}
DEPTH = {f"{c}_{k}" for c in CAMS for k in ("depth", "points")}
GEOM = {f"{c}_segmentation" for c in CAMS} | {"geom_table"}
ALL = ALWAYS | STATE | CONTACT | RGB | DEPTH | GEOM
# What each option removes, written out by hand (the paper's Table II), not derived from the
# schema under test.
REMOVED = {"full": set(), "no_3d": DEPTH, "no_geom": GEOM, "no_contact": CONTACT,
           "rgb_only": DEPTH | GEOM | CONTACT}


def obs_cfg(option="full", h=128, w=128):
    return SimpleNamespace(option=option, height=h, width=w, shadows=False, reflections=False)


def sandbox():
    return SandboxConfig(step_timeout_s=20.0, init_timeout_s=30.0)


def write_policy(root: Path, source: str) -> Path:
    pdir = root / "policy"
    pdir.mkdir(parents=True, exist_ok=True)
    (pdir / "policy.py").write_text(textwrap.dedent(source))
    return pdir


@pytest.fixture(scope="module")
def case():
    return make_cases(TASK, "train", 1)[0]


@pytest.fixture(scope="module")
def env(case):
    e = make_env(TASK, case)
    e.reset_to_case(case)
    return e


def interface(option, env, h=128, w=128):
    return dict(interface_dict(option, TASK, env.instruction(), 20, h, w),
                all_fields=sorted(ALL))


# ---------------------------------------------------------------------------------------------
# ablations


def test_schema_matches_the_paper_groups():
    assert {f.name for f in FIELDS} == ALL
    assert set(ABLATIONS) == set(REMOVED)
    for option, removed in REMOVED.items():
        assert {f.name for f in present_fields(option)} == ALL - removed, option


@pytest.mark.parametrize("option", sorted(REMOVED))
def test_builder_fields_per_ablation(env, option):
    b = ObservationBuilder(env, option)
    try:
        b.begin_step()
        eager = b.eager()
        present = ALL - REMOVED[option]
        assert set(eager) | set(b.lazy) == present
        assert not set(eager) & set(b.lazy)
        assert set(b.lazy) == present & (RGB | DEPTH | GEOM - {"geom_table"})
        assert set(b.absent) == REMOVED[option]
        for name, msg in b.absent.items():
            assert repr(name) in msg and f"obs={option}" in msg
        for name in REMOVED[option] & (RGB | DEPTH | GEOM):
            with pytest.raises(KeyError):
                b.fetch(name)
        assert sum(b.render_passes.values()) == 0  # building the eager part renders nothing
    finally:
        b.close()


READ_ALL = """
    import json, os
    import numpy as np

    class Policy:
        def __init__(self, interface):
            self.interface = interface
        def reset(self, obs):
            pass
        def act(self, obs):
            out = {"keys": sorted(obs.keys()), "removed": {}, "missing": []}
            for name in self.interface["all_fields"]:
                if name in obs:
                    continue
                try:
                    obs[name]
                    out["missing"].append(name)
                except KeyError as exc:
                    out["removed"][name] = [type(exc).__name__, str(exc),
                                            isinstance(exc, obs.FieldRemoved)]
            with open(os.path.join(os.environ["HOME"], "out.json"), "w") as f:
                json.dump(out, f)
            return np.zeros(12)
"""


@pytest.mark.parametrize("option", sorted(REMOVED))
def test_removed_fields_raise_in_the_sandbox(env, option, tmp_path):
    pdir = write_policy(tmp_path, READ_ALL)
    b = ObservationBuilder(env, option)
    try:
        with PolicyProcess(pdir, interface(option, env), tmp_path / "scratch", sandbox()) as pp:
            b.begin_step()
            pp.act(b.eager(), b.lazy, b.absent, b.fetch)
        out = json.loads((tmp_path / "scratch" / "out.json").read_text())
    finally:
        b.close()
    assert set(out["keys"]) == ALL - REMOVED[option]
    assert set(out["removed"]) == REMOVED[option] and not out["missing"]
    for name, (etype, msg, is_removed) in out["removed"].items():
        assert etype == "ObservationFieldRemoved" and is_removed
        assert repr(name) in msg and f"obs={option}" in msg
    assert sum(b.render_passes.values()) == 0  # `in` and removed reads render nothing


def test_interface_md_lists_exactly_the_present_fields(env):
    for option, removed in REMOVED.items():
        md = interface_markdown(option, TASK, env.instruction(), 20, 128, 128)
        table = set(re.findall(r"^\| `([^`]+)` \|", md, flags=re.M))
        assert table == ALL - removed, option
        iface = interface_dict(option, TASK, env.instruction(), 20, 128, 128)
        assert set(iface["fields"]) == ALL - removed
        assert set(iface["removed_fields"]) == removed


# ---------------------------------------------------------------------------------------------
# lazy rendering through the real episode runner

STATE_ONLY = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): self.t = 0
        def act(self, obs):
            self.t += 1
            a = np.zeros(12); a[6] = -1; a[11] = -1
            a[2] = 0.3 * np.sin(self.t / 5) + 0.1 * obs["robot0_eef_pos"][2]
            return a
"""

ONE_CAMERA = """
    import numpy as np
    class Policy:
        def __init__(self, interface): pass
        def reset(self, obs): pass
        def act(self, obs):
            img = obs["robot0_agentview_left_image"]
            again = obs["robot0_agentview_left_image"]   # cached: no second render
            assert img is again and img.shape == (128, 128, 3) and img.dtype == np.uint8
            a = np.zeros(12); a[6] = -1; a[11] = -1
            a[0] = 0.2 * (img.mean() / 255.0 - 0.5)
            return a
"""


def test_state_only_policy_renders_nothing(env, case, tmp_path):
    pdir = write_policy(tmp_path, STATE_ONLY)
    r = run_package_episode(env, case, pdir, interface("full", env), obs_cfg("full"), sandbox(),
                            tmp_path / "scratch", horizon=20)
    assert r.error == "" and r.steps == 20
    assert sum(r.render_passes.values()) == 0 and r.fetch_counts == {}


def test_one_camera_per_step_renders_one_pass_per_step(env, case, tmp_path):
    pdir = write_policy(tmp_path, ONE_CAMERA)
    r = run_package_episode(env, case, pdir, interface("full", env), obs_cfg("full"), sandbox(),
                            tmp_path / "scratch", horizon=20)
    assert r.error == "" and r.steps == 20
    assert r.render_passes == {"rgb": 20}
    assert r.fetch_counts == {"robot0_agentview_left_image": 20}


def test_video_shares_the_policy_render_and_is_a_valid_mp4(env, case, tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    pdir = write_policy(tmp_path, ONE_CAMERA)
    video = tmp_path / "videos" / "train_0.mp4"
    r = run_package_episode(env, case, pdir, interface("rgb_only", env), obs_cfg("rgb_only"), sandbox(),
                            tmp_path / "scratch", horizon=5, video_path=video)
    assert r.error == "" and r.video == str(video)
    # the policy reads the left camera at each of 5 steps (5 passes); a video frame every
    # FRAME_STRIDE=2 steps (t = 0, 2, 4) adds the two other policy cameras and the front view but
    # shares the left one the policy read (3 x 3), and the final state renders all four (4)
    assert r.render_passes == {"rgb": 5 + 3 * 3 + 4}
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    assert tuple(meta["size"]) == (3 * 128, 3 * 128)  # three camera tiles over a front view two tiles high
    assert sum(1 for _ in reader) == 4


# ---------------------------------------------------------------------------------------------
# geometry: metric depth / points, upright images


def _handle_ids(builder):
    return [r["id"] for r in builder.table if r["instance"] == "drawer" and "handle" in r["part"]]


def test_points_are_metric_and_images_upright(env):
    b = ObservationBuilder(env, "full")
    try:
        b.begin_step()
        site = np.array(env.sim.data.get_site_xpos(env.drawer.handle_site))  # world: points are world-frame
        ids = _handle_ids(b)
        assert ids
        best = None
        for i, cam in enumerate(CAMS):
            seg = b.fetch(f"{cam}_segmentation")
            pts, depth = b.fetch(f"{cam}_points"), b.fetch(f"{cam}_depth")
            assert pts.shape == (128, 128, 3) and pts.dtype == np.float32
            assert depth.shape == (128, 128) and depth.dtype == np.float32
            mask = np.isin(seg, ids)
            if mask.sum() < 10:
                continue
            d = np.linalg.norm(pts[mask] - site, axis=1)
            if best is None or d.min() < best[0]:
                vs, us = np.nonzero(mask)
                best = (d.min(), i, vs[d.argmin()], us[d.argmin()])
        assert best is not None, "no camera sees the drawer handle"
        dist, i, v, u = best
        assert dist < 0.02  # a handle pixel's world point lies at the handle site (bar radius 9 mm)
        # the same site projected with the published intrinsics/extrinsics lands on that pixel:
        # row 0 is the top of the image (OpenCV convention), so the image is upright
        K, T = b.intrinsics[i], b.extrinsics()[i]
        pc = T[:3, :3].T @ (site - T[:3, 3])
        assert pc[2] > 0
        pu, pv = (K @ pc)[:2] / pc[2] - 0.5
        assert abs(pu - u) <= 2.5 and abs(pv - v) <= 2.5
        depth = b.fetch(f"{CAMS[i]}_depth")
        assert abs(depth[v, u] - pc[2]) < 0.02  # metric depth along the optical axis
        # upright: in the agentview cameras the top rows see higher world points than the bottom
        for cam in CAMS[:2]:
            z = b.fetch(f"{cam}_points")[..., 2]
            assert z[:32].mean() > z[-32:].mean() + 0.3, cam
        # each (camera, pass) rendered once: 3 segmentations + 3 depths (points reuse depth)
        assert b.render_passes == {"segmentation": 3, "depth": 3}
    finally:
        b.close()


def test_robot_state_and_contacts_match_reference_accessors(env):
    b = ObservationBuilder(env, "full")
    try:
        fast, ref = b.robot_state(), b.robot_state_reference()
        assert fast.keys() == ref.keys()
        for k in fast:
            np.testing.assert_array_equal(fast[k], ref[k], err_msg=k)
        assert b.contacts() == b.contacts_reference()
        # robosuite's own observables (never seen by policies) are not computed meanwhile
        assert not any(o.is_enabled() for o in env._observables.values())
    finally:
        b.close()
    assert env._observables["robot0_eef_pos"].is_enabled()


def test_base_pose_is_the_controller_frame_and_moves_with_the_base(env, case):
    """robot0_base_pos/quat are the frame of the arm's position actions; driving the base sideways
    moves it (and the end effector) by the base joint's travel, not the arm-base-relative pose."""
    env.reset_to_case(case)
    b = ObservationBuilder(env, "full")
    try:
        before = b.robot_state()
        a = np.zeros(12)
        a[6], a[8], a[11] = -1.0, 0.6, -1.0  # base side velocity, arm mode
        for _ in range(20):
            env.step(a)
        after = b.robot_state()
    finally:
        b.close()
    travel = after["robot0_mobile_base_qpos"][1] - before["robot0_mobile_base_qpos"][1]
    assert travel > 0.05
    moved = after["robot0_base_pos"] - before["robot0_base_pos"]
    assert np.linalg.norm(moved) == pytest.approx(abs(travel), abs=0.01)
    np.testing.assert_allclose(after["robot0_eef_pos"] - before["robot0_eef_pos"], moved, atol=0.02)
    np.testing.assert_allclose(after["robot0_base_to_eef_pos"], before["robot0_base_to_eef_pos"], atol=0.02)
    # an arm action +x in the controller frame moves the end effector along that frame's x axis
    R = np.array(env.sim.data.site_xmat[env.sim.model.site_name2id("robot0_right_center")]).reshape(3, 3)
    from clo.obs.geometry import mat_to_quat_xyzw
    np.testing.assert_allclose(after["robot0_base_quat"], mat_to_quat_xyzw(R))


# ---------------------------------------------------------------------------------------------
# worker pool


def test_pool_results_equal_serial(env, tmp_path):
    pdir = write_policy(tmp_path, STATE_ONLY)
    cases = make_cases(TASK, "val", 3)
    runtime = SimpleNamespace(workers=1, sandbox="auto", memory_mb=4096, step_timeout_s=20.0,
                              init_timeout_s=30.0, episode_timeout_s=300.0, progress=False)
    iface = dict(interface_dict("full", TASK, "", 15, 128, 128))
    serial_ev = Evaluator(TASK, 15, obs_cfg("full"), runtime, tmp_path / "s1")
    serial_ev._env = env  # an env that has run other episodes already: reuse must not matter
    serial = serial_ev.run(pdir, iface, cases, "serial")
    with Evaluator(TASK, 15, obs_cfg("full"), SimpleNamespace(**{**vars(runtime), "workers": 2}),
                   tmp_path / "s2") as ev:
        pooled = ev.run(pdir, iface, cases, "pool")
    assert [r.case for r in pooled] == cases
    for a, b in zip(serial, pooled):
        assert (a.success, a.steps, a.error) == (b.success, b.steps, b.error)
        assert a.steps == 15 and not a.error
        np.testing.assert_array_equal(a.trace["actions"], b.trace["actions"])
        np.testing.assert_array_equal(a.trace["eef_pos"], b.trace["eef_pos"])
    # different cases give different episodes (the comparison is not vacuous)
    assert not np.array_equal(serial[0].trace["eef_pos"], serial[1].trace["eef_pos"])


POOL_OWNER = """
import os, sys
from pathlib import Path
from types import SimpleNamespace
sys.path.insert(0, {tests!r})
from test_obs import TASK, obs_cfg
from clo.obs.schema import interface_dict
from clo.runtime.evaluator import Evaluator
from clo.sim.cases import make_cases
runtime = SimpleNamespace(workers=2, sandbox="auto", memory_mb=4096, step_timeout_s=20.0, init_timeout_s=30.0,
                          episode_timeout_s=300.0, progress=False)
ev = Evaluator(TASK, 5, obs_cfg("full"), runtime, Path({scratch!r}))
ev.run(Path({policy!r}), dict(interface_dict("full", TASK, "", 5, 64, 64)), make_cases(TASK, "val", 2), "pool")
print(" ".join(str(p) for p in ev._pool._processes), flush=True)
import time; time.sleep(600)
"""


def test_pool_workers_die_with_a_killed_run(tmp_path):
    """SIGKILL of a run must not leave its evaluation workers (and their simulators) behind."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    pdir = write_policy(tmp_path, STATE_ONLY)
    code = POOL_OWNER.format(tests=str(Path(__file__).parent), scratch=str(tmp_path / "s"), policy=str(pdir))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert len(pids) == 2 and all(os.path.exists(f"/proc/{p}") for p in pids)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(os.path.exists(f"/proc/{p}") for p in pids):
        time.sleep(0.1)
    assert not any(os.path.exists(f"/proc/{p}") for p in pids)
