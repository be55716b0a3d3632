"""Train key frames (clo.runtime.keyframes): which options get them, what an episode keeps and
renders (the same pixels the policy saw), where the method writes them (Train only), and the tool
loop showing them to a vision model as image content."""
from __future__ import annotations

import base64
import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from clo.config import job_config
from clo.method import feedback
from clo.obs import schema
from clo.protocols import AgentTurn, Workspace
from clo.runtime.episode import EpisodeResult
from clo.runtime.keyframes import (FRAME_CAMERAS, KeyFrame, KeyframeRecorder, decode_png, encode_png,
                                   frame_cameras, train_frame_cameras)
from clo.sim.cases import make_cases

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.backend does: never fetch it
TASK = "OpenDrawer"


def tiny_png(value: int) -> bytes:
    return encode_png(np.full((8, 16, 3), value, np.uint8))


def result(case, success=False, frames=()) -> EpisodeResult:
    return EpisodeResult(case=case, success=success, steps=3, horizon=50, trace={"phase": ["a", "b", "b"]},
                         frames=list(frames))


def frames_for(case_index: int) -> list[KeyFrame]:
    cams = FRAME_CAMERAS
    return [KeyFrame("first", 0, cams, tiny_png(10 + case_index)), KeyFrame("phase", 1, cams, tiny_png(20)),
            KeyFrame("last", 3, cams, tiny_png(30))]


# ---------------------------------------------------------------------------------------------
# options


def test_frames_need_an_rgb_obs_option_and_the_agent_option(compose, monkeypatch):
    for option in schema.ABLATIONS:  # every Table II condition keeps the RGB group
        assert frame_cameras(option) == FRAME_CAMERAS
    monkeypatch.setitem(schema.ABLATIONS, "no_rgb", ("rgb", "metric_3d"))
    assert frame_cameras("no_rgb") == ()

    llm = job_config(compose(["model=openai_compatible"]))
    assert llm.agent.train_images is True and train_frame_cameras(llm) == FRAME_CAMERAS
    text_only = job_config(compose(["model=openai_compatible", "agent.train_images=false"]))
    assert train_frame_cameras(text_only) == ()
    assert train_frame_cameras(SimpleNamespace(agent=llm.agent, obs=SimpleNamespace(option="no_rgb"))) == ()


# ---------------------------------------------------------------------------------------------
# which states an episode keeps


class FakeEnv:
    """Only what the recorder copies: ``sim.data._data`` (here a counter standing for the state)."""

    def __init__(self):
        self.sim = SimpleNamespace(data=SimpleNamespace(_data=[0]))


def test_recorder_keeps_first_contact_and_latest_phase_change():
    env = FakeEnv()
    rec = KeyframeRecorder(env, FRAME_CAMERAS)
    phases = ["reach", "reach", "grasp", "grasp", "lift", "pull", "pull"]
    contact = [False, False, False, True, True, False, True]
    for t, (p, c) in enumerate(zip(phases, contact)):
        env.sim.data._data = [t]
        rec.observe(t, p, c)
    events = rec.events(last_step=7)
    assert [(k, s, d[0]) for k, s, d in events] == [("contact", 3, 3), ("phase", 5, 5)]
    # without contact fields (obs option without the contact group): the two latest phase changes
    rec = KeyframeRecorder(env, FRAME_CAMERAS)
    for t, p in enumerate(phases):
        rec.observe(t, p, None)
    assert [(k, s) for k, s, _ in rec.events(last_step=7)] == [("phase", 4), ("phase", 5)]
    # an event at the last step is the last frame, not an event
    assert [(k, s) for k, s, _ in rec.events(last_step=5)] == [("phase", 4)]


# ---------------------------------------------------------------------------------------------
# a real episode: the rendered key frames are what the policy saw live


class LookingController:
    """In-process controller: reads both frame cameras every step (the live renders) and
    changes its phase label at steps 3 and 6."""

    phase, policy_s, fetch_counts = "", 0.0, {}

    def __init__(self):
        self.live = {}

    def start(self, instruction):
        pass

    def reset(self, obs):
        pass

    def act(self, obs):
        t = obs.eager["step"]
        self.live[t] = np.concatenate([obs.fetch(f"{c}_image").copy() for c in FRAME_CAMERAS], axis=1)
        self.phase = "reach" if t < 3 else "descend" if t < 6 else "grasp"
        a = np.zeros(12)
        a[0], a[2], a[6], a[11] = 0.8, -0.6, -1.0, -1.0
        return a

    def close(self):
        pass


@pytest.fixture(scope="module")
def env():
    from clo.sim.registry import make_env

    case = make_cases(TASK, "train", 1)[0]
    return make_env(TASK, case), case


def test_key_frames_render_what_the_policy_saw(env):
    from clo.runtime.episode import run_episode

    env, case = env
    obs = SimpleNamespace(option="no_contact", height=64, width=64, shadows=False, reflections=False)
    ctl = LookingController()
    r = run_episode(env, ctl, case, 8, obs, frame_cameras=FRAME_CAMERAS)
    assert r.error == "" and r.steps == 8
    assert [(f.kind, f.step) for f in r.frames] == [("first", 0), ("phase", 3), ("phase", 6), ("last", 8)]
    for f in r.frames[:3]:  # kept MjData copies, rendered after the episode
        img = decode_png(f.png)
        assert img.shape == (64, 128, 3) and f.camera == "+".join(FRAME_CAMERAS)
        np.testing.assert_array_equal(img, ctl.live[f.step])
    assert not np.array_equal(decode_png(r.frames[0].png), decode_png(r.frames[-1].png))  # the arm moved
    # 8 steps x 2 policy reads, then 3 kept states x 2 cameras and the final state's 2
    assert r.render_passes == {"rgb": 16 + 6 + 2}
    plain = run_episode(env, LookingController(), case, 8, obs)
    assert plain.frames == [] and plain.render_passes == {"rgb": 16}


# ---------------------------------------------------------------------------------------------
# the method: Train only, written under feedback/gNN/frames


class FrameEvaluator:
    """Simulates nothing; an episode carries key frames exactly when the evaluation asks for them."""

    def __init__(self):
        self.calls = []

    def run(self, policy_dir, interface, cases, label, video_dir=None, frame_cameras=()):
        self.calls.append((label, tuple(frame_cameras)))
        return [result(c, success=c.index == 1, frames=frames_for(c.index) if frame_cameras else ())
                for c in cases]


class OneShotAgent:
    def initial(self, ws):
        ws.policy_dir.mkdir(parents=True, exist_ok=True)
        (ws.policy_dir / "policy.py").write_text("class Policy:\n    pass\n")
        return AgentTurn()


def run_one_generation(compose, tmp_path: Path, overrides: list[str], option: str | None = None):
    from clo.job.records import RunRecorder
    from clo.method.iterative import Candidate, run_generation, run_test
    from clo.method.setup import RunContext

    cfg = job_config(compose(["model=openai_compatible", "runtime.progress=false", *overrides]))
    if option is not None:
        cfg.obs.option = option
    cases = {s: make_cases(TASK, s, 2) for s in ("train", "val", "test")}
    ws = Workspace(tmp_path / "workspace")
    ws.root.mkdir(parents=True)
    evaluator = FrameEvaluator()
    ctx = RunContext(cfg, tmp_path, "r", tmp_path, RunRecorder(tmp_path, {"run_id": "r"}, {}), ws, evaluator,
                     {}, cases)
    run_generation(ctx, OneShotAgent(), 1, [])
    run_test(ctx, Candidate(1, True, 0, 2, 0, 2, 1))
    return ws, evaluator.calls


def test_train_feedback_gets_frames_and_validation_and_test_never(compose, tmp_path):
    ws, calls = run_one_generation(compose, tmp_path, [])
    assert calls == [("g1 train", FRAME_CAMERAS), ("g1 val", ()), ("g1 test", ())]
    fb = ws.feedback(1)
    episodes = json.loads((fb / "train_episodes.json").read_text())
    assert [e["frames"] for e in episodes][0] == [
        {"file": "frames/case_0_first_s0.png", "step": 0, "kind": "first", "camera": "+".join(FRAME_CAMERAS)},
        {"file": "frames/case_0_phase_s1.png", "step": 1, "kind": "phase", "camera": "+".join(FRAME_CAMERAS)},
        {"file": "frames/case_0_last_s3.png", "step": 3, "kind": "last", "camera": "+".join(FRAME_CAMERAS)}]
    assert sorted(p.name for p in (fb / "frames").iterdir()) == sorted(
        f"case_{i}_{k}" for i in (0, 1) for k in ("first_s0.png", "phase_s1.png", "last_s3.png"))
    assert (fb / "frames" / "case_1_first_s0.png").read_bytes() == tiny_png(11)
    assert "frames" not in (fb / "val_summary.json").read_text()
    assert not list(tmp_path.rglob("test/**/*.png")) and not list((tmp_path / "generations").rglob("*.png"))


@pytest.mark.parametrize("overrides, option", [(["agent.train_images=false"], None), ([], "no_rgb")])
def test_no_frames_for_a_text_only_agent_or_without_rgb(compose, tmp_path, monkeypatch, overrides, option):
    monkeypatch.setitem(schema.ABLATIONS, "no_rgb", ("rgb", "metric_3d"))
    ws, calls = run_one_generation(compose, tmp_path, overrides, option)
    assert calls[0] == ("g1 train", ())
    episodes = json.loads((ws.feedback(1) / "train_episodes.json").read_text())
    assert all("frames" not in e for e in episodes) and not (ws.feedback(1) / "frames").exists()


def test_a_repaired_candidates_feedback_replaces_the_frames(tmp_path):
    ws = Workspace(tmp_path / "ws")
    case = make_cases(TASK, "train", 1)[0]
    feedback.write_train(ws, 1, [result(case, frames=frames_for(0))])
    assert (ws.feedback(1) / "frames" / "case_0_phase_s1.png").exists()
    feedback.write_train(ws, 1, [result(case)])
    assert not (ws.feedback(1) / "frames").exists()


# ---------------------------------------------------------------------------------------------
# the tool loop shows them


def feedback_workspace(root: Path) -> Workspace:
    from clo.obs.schema import interface_dict, interface_markdown

    ws = Workspace(root)
    args = ("full", TASK, "Open the left drawer.", 50, 64, 64)
    ws.init(interface_dict(*args), interface_markdown(*args))
    ws.policy_dir.mkdir(parents=True, exist_ok=True)
    (ws.policy_dir / "policy.py").write_text("class Policy:\n    pass\n")
    cases = make_cases(TASK, "train", 2)
    feedback.write_train(ws, 1, [result(cases[0], success=True, frames=frames_for(0)),
                                 result(cases[1], frames=frames_for(1))])
    feedback.write_val(ws, 1, [])
    ws.set_current(generation=2, revise_from=1)
    return ws


def test_train_frames_lists_failures_first_with_captions(tmp_path):
    from clo.agents.tools import context

    ws = feedback_workspace(tmp_path / "ws")
    frames = context.train_frames(ws, 1)
    assert [(f["case_id"], f["kind"], f["step"]) for f in frames] == [
        (1, "first", 0), (1, "phase", 1), (1, "last", 3), (0, "first", 0), (0, "phase", 1), (0, "last", 3)]
    assert frames[0]["path"].read_bytes() == tiny_png(11) and frames[0]["file"] == "feedback/g01/frames/case_1_first_s0.png"
    assert "case 1 (failure), first frame, step 0" in frames[0]["caption"]
    assert len(context.train_frames(ws, 1, limit=2)) == 2 and context.train_frames(ws, 2) == []


@pytest.mark.parametrize("images", [True, False])
def test_improve_prompt_carries_the_key_frames_as_image_content(tmp_path, server, key, images):
    pytest.importorskip("litellm")
    from llm_server import KEY_ENV, reply

    from clo.agents.tools.agent import ToolLoopAgent
    from clo.config import BudgetConfig, ClientConfig, ModelConfig

    ws = feedback_workspace(tmp_path / "ws")
    server.add(reply("```python\nclass Policy:\n    def __init__(self, interface): pass\n"
                     "    def reset(self, obs): pass\n    def act(self, obs): return [0.0] * 12\n```"))
    model = ModelConfig(name="fake", backend="litellm", model="openai/clo-fake-model", api_key_env=KEY_ENV,
                        api_base=server.base_url, params={"max_tokens": 256},
                        client=ClientConfig(timeout_s=10, max_retries=0))
    budget = BudgetConfig(name="test", generations=1, wall_clock_s=120.0, api_calls=5, cost_usd=5.0)
    turn = ToolLoopAgent(model, budget=budget, train_images=images).improve(ws)
    content = server.chat_requests[0]["body"]["messages"][1]["content"]
    if not images:
        assert isinstance(content, str) and "Key frames: 6 PNGs in feedback/g01/frames/" in content
        return
    assert content[0]["type"] == "text" and "Key frames: 6 PNGs" in content[0]["text"]
    captions = [p["text"] for p in content[1::2]]
    urls = [p["image_url"]["url"] for p in content[2::2]]
    assert len(captions) == len(urls) == 6 and "case 1 (failure), first frame, step 0" in captions[0]
    assert base64.b64decode(urls[0].split(",", 1)[1]) == tiny_png(11)
    start = turn.transcript[0]
    assert start["images"][0] == "feedback/g01/frames/case_1_first_s0.png"
    calls = (ws.root.parent / "llm" / "calls.jsonl").read_text()
    assert urls[0].split(",", 1)[1] not in calls and "data:image/png;base64,[" in calls  # logged without the bytes


# ---------------------------------------------------------------------------------------------
# end to end: a real run with the tool loop against the local server

PHASED_POLICY = '''import numpy as np


class Policy:
    def __init__(self, interface):
        pass

    def reset(self, obs):
        self.t = 0
        self.phase = "reach"

    def act(self, obs):
        self.t += 1
        self.phase = "reach" if self.t < 8 else "lower"
        a = np.zeros(12)
        a[0], a[2], a[6], a[11] = (0.5, 0.0, -1.0, -1.0) if self.t < 8 else (0.0, -0.5, -1.0, -1.0)
        return a
'''


@pytest.mark.slow
def test_a_run_shows_its_train_key_frames_to_the_next_generation(compose, tmp_path, server, key):
    pytest.importorskip("litellm")
    from llm_server import KEY_ENV, reply

    from clo.job.runner import run_job

    server.add(*[lambda body: reply(f"```python\n{PHASED_POLICY}```")] * 4)
    cfg = compose(["task=open_drawer", "model=openai_compatible", f"model.api_base={server.base_url}",
                   "model.model=openai/clo-fake-model", f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0",
                   "model.params.max_tokens=256", "agent.tool_calling=false", "agent.max_turns=1",
                   "split.train=1", "split.val=1", "split.test=1", "budget.generations=2", "task.horizon=15",
                   "runtime.progress=false", f"archive_root={tmp_path / 'archives'}", "obs.height=64", "obs.width=64"])
    run_job(cfg, tmp_path / "run", tmp_path)
    fb = tmp_path / "run" / "workspace" / "feedback" / "g01"
    (episode,) = json.loads((fb / "train_episodes.json").read_text())
    assert [(f["kind"], f["step"]) for f in episode["frames"]] == [("first", 0), ("phase", 7), ("last", 15)]
    assert decode_png((fb / episode["frames"][0]["file"]).read_bytes()).shape == (64, 128, 3)
    pngs = sorted(p.relative_to(tmp_path / "run") for p in (tmp_path / "run").rglob("*.png"))
    assert pngs and all(p.parts[:3] == ("workspace", "feedback", p.parts[2]) and p.parts[3] == "frames" for p in pngs)
    initial, improve = (r["body"]["messages"][1]["content"] for r in server.chat_requests[:2])
    assert isinstance(initial, str)
    kinds = [p["type"] for p in improve]
    assert kinds == ["text"] + ["text", "image_url"] * 3 and "Key frames: 3 PNGs" in improve[0]["text"]
