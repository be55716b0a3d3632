"""method=online (the paper's online baseline) against the real litellm and a local scripted server."""
from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest

from clo.job.records import read_results
from clo.job.runner import run_job
from clo.method.online.answers import AnswerError, parse_actions
from clo.config import ConfigError
from llm_server import KEY_ENV, SECRET, reply
from multirun_analysis import analyze

HORIZON = 60


def overrides(server, tmp_path, *extra):
    return ["task=open_drawer", "method=online", "model=openai_compatible", f"model.api_base={server.base_url}",
            "model.model=openai/clo-fake-model", f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0",
            "model.params.max_tokens=256", "split.train=1", "split.val=0", "split.test=2",
            f"task.horizon={HORIZON}", "method.max_actions_per_call=5", "runtime.progress=false",
            f"archive_root={tmp_path / 'archives'}", *extra]


VEC = r"\[(-?[\d.]+), (-?[\d.]+), (-?[\d.]+)\]"


def user_text(body: dict) -> str:
    content = body["messages"][-1]["content"]
    return content if isinstance(content, str) else next(p["text"] for p in content if p["type"] == "text")


def eef_and_handle(text: str):
    eef = np.array(re.search(r"robot0_base_to_eef_pos: " + VEC, text).groups(), float)
    m = re.search(r"handle_bar \([^)]*\): \d+ px, world " + VEC + r", arm-base frame " + VEC, text)
    return eef, (np.array(m.groups()[3:], float) if m else None)


def reaching_controller():
    """A scripted 'model' that reads the observation text and moves the gripper to the handle."""
    target = {}

    def answer(body: dict) -> dict:
        text = user_text(body)
        eef, handle = eef_and_handle(text)
        step = int(re.search(r"Step (\d+) of", text).group(1))
        if handle is not None and step == 0:
            target["handle"] = handle
        goal = target.get("handle", eef)
        d = np.clip((goal - eef) / 0.05 * 0.5, -1, 1)
        action = [*d, 0, 0, 0, -1, 0, 0, 0, 0, -1]
        return reply(f"Moving to the handle.\n```json\n{json.dumps({'actions': [action] * 5})}\n```")

    return answer


def test_parse_actions_accepts_the_documented_forms_and_clips():
    a = parse_actions('{"actions": [[2, 0, 0, 0, 0, 0, -1, 0, 0, 0, 0, -1]]}', 5)
    assert a.shape == (1, 12) and a[0, 0] == 1.0
    fenced = "Plan: push.\n```json\n{\"actions\": [" + ",".join(["[0.1,0,0,0,0,0,1,0,0,0,0,-1]"] * 3) + "]}\n```"
    assert parse_actions(fenced, 5).shape == (3, 12)
    assert parse_actions("[0,0,0,0,0,0,0,0,0,0,0,-1]", 5).shape == (1, 12)  # one flat action


@pytest.mark.parametrize("text, needle", [
    ("I will open the drawer.", "no JSON"),
    ('{"actions": [[1, 2, 3]]}', "shape"),
    ('{"actions": []}', "non-empty"),
    ('{"actions": [[NaN, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]]}', "finite"),
    ('{"actions": ' + json.dumps([[0] * 12] * 6) + "}", "at most 5"),
])
def test_parse_actions_rejects_what_cannot_run(text, needle):
    with pytest.raises(AnswerError, match=needle):
        parse_actions(text, 5)


def test_online_episodes_close_the_loop_count_calls_and_replay(compose, tmp_path, server, key):
    server.add(*[reaching_controller()] * 2 * (HORIZON // 5))
    cfg = compose(overrides(server, tmp_path))
    summary = run_job(cfg, tmp_path / "run", tmp_path)

    df = read_results(tmp_path / "run" / "results.parquet")
    assert sorted(df["split"]) == ["test", "test"] and df["method"].eq("online").all()
    assert df["llm_calls"].tolist() == [HORIZON // 5] * 2 == [len(server.chat_requests) // 2] * 2
    assert df["steps"].tolist() == [HORIZON] * 2 and df["selected"].all()
    assert df["prompt_tokens"].gt(0).all() and summary["llm_calls_per_episode"] == HORIZON // 5

    reqs = [r["body"] for r in server.chat_requests]
    system = reqs[0]["messages"][0]["content"]
    assert "drawer" in system and "demo_0" in system and "## Action (12-D)" in system and "run_python" not in system
    first = user_text(reqs[0])
    assert "Step 0 of 60" in first and "Contacts:" in first and "handle_bar" in first
    assert len(reqs[0]["messages"]) == 2 and len(reqs[3]["messages"]) == 2 + 2 * 2  # history_turns=2
    assert "Your last 5 actions were executed (steps 0-4)" in user_text(reqs[1])
    # closed loop: the gripper ends near the handle it was steered to from the observations
    eef0, handle = eef_and_handle(first)
    eef_last, _ = eef_and_handle(user_text(reqs[HORIZON // 5 - 1]))
    assert np.linalg.norm(handle - eef0) > 0.5 and np.linalg.norm(handle - eef_last) < 0.1
    lines = (tmp_path / "run" / "test" / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(x)["llm_calls"] for x in lines] == [HORIZON // 5] * 2
    assert SECRET not in (tmp_path / "run" / "llm" / "calls.jsonl").read_text()
    assert json.loads((tmp_path / "run" / "run.json").read_text())["status"] == "done"

    # Table I gets the online row with its calls per episode
    analyze([tmp_path / "run"], tmp_path / "analysis", warn=None)
    table = pd.read_csv(tmp_path / "analysis" / "table1_source.csv").set_index("method")
    assert table.loc["Online (openai_compatible)", "OpenDrawer_n"] == 2
    assert table.loc["Online (openai_compatible)", "llm_calls_per_episode"] == HORIZON // 5
    usage = pd.read_csv(tmp_path / "analysis" / "llm_usage.csv").iloc[0]
    assert usage["llm_calls"] == 2 * (HORIZON // 5) and usage["calls_per_episode"] == HORIZON // 5
    assert usage["prompt_tokens"] == df["prompt_tokens"].sum()

    # replay: the same episodes from the cache, zero requests
    n = len(server.requests)
    cfg = compose(overrides(server, tmp_path, "model.replay=true", f"model.cache_dir={tmp_path / 'run' / 'llm' / 'cache'}",
                            "resume=false"))
    run_job(cfg, tmp_path / "replay", tmp_path)
    again = read_results(tmp_path / "replay" / "results.parquet")
    assert len(server.requests) == n
    cols = ["case_id", "success", "steps", "llm_calls", "prompt_tokens", "completion_tokens"]
    assert again[cols].equals(df[cols])


def test_unusable_answers_are_told_to_the_model_and_limits_end_the_episode(compose, tmp_path, server, key):
    good = reply('{"actions": ' + json.dumps([[0] * 11 + [-1]] * 5) + "}")
    server.add(reply("Let me think about the drawer first."), good, good, good)
    cfg = compose(overrides(server, tmp_path, "split.test=1", "method.calls_per_episode=3"))
    run_job(cfg, tmp_path / "run", tmp_path)
    reqs = server.chat_requests
    assert len(reqs) == 3                                   # stopped at exactly the limit
    assert "NOT executed: no JSON found" in user_text(reqs[1]["body"])
    row = read_results(tmp_path / "run" / "results.parquet").iloc[0]
    assert row["llm_calls"] == 3 and row["steps"] == 10 and not row["success"]
    assert row["error_kind"] == "llm_stopped" and "API-call limit" in row["error"]


def test_images_are_sent_as_png_data_urls(compose, tmp_path, server, key):
    good = reply('{"actions": ' + json.dumps([[0] * 11 + [-1]] * 5) + "}")
    server.add(*[good] * 2)
    cfg = compose(overrides(server, tmp_path, "split.test=1", "task.horizon=10", "method.images=true"))
    run_job(cfg, tmp_path / "run", tmp_path)
    content = server.chat_requests[0]["body"]["messages"][-1]["content"]
    urls = [p["image_url"]["url"] for p in content if p["type"] == "image_url"]
    assert len(urls) == 3 and all(u.startswith("data:image/png;base64,") for u in urls)


def test_online_needs_an_llm_and_no_references(compose, tmp_path):
    with pytest.raises(ConfigError, match="model=synth writes policy code"):
        run_job(compose(["method=online"]), tmp_path / "a", tmp_path)
    with pytest.raises(ConfigError, match="ref=none"):
        run_job(compose(["method=online", "model=openai_compatible", "ref=best4"]), tmp_path / "b", tmp_path)


def test_a_failed_run_resumes_without_redoing_finished_episodes(compose, tmp_path, server, key):
    from llm_server import error
    from clo.llm import SessionStopped

    good = reply('{"actions": ' + json.dumps([[0] * 11 + [-1]] * 5) + "}")
    server.add(good, good, error(401, "Incorrect API key provided"))
    cfg = compose(overrides(server, tmp_path, "task.horizon=10"))
    with pytest.raises(SessionStopped, match="authentication"):
        run_job(cfg, tmp_path / "run", tmp_path)          # the 2nd episode's key is refused
    assert json.loads((tmp_path / "run" / "run.json").read_text())["status"] == "failed"
    assert len(read_results(tmp_path / "run" / "results.parquet")) == 1

    server.add(good, good)
    n = len(server.chat_requests)
    run_job(cfg, tmp_path / "run", tmp_path)                 # the same command again
    df = read_results(tmp_path / "run" / "results.parquet")
    assert len(server.chat_requests) == n + 2                # only the unfinished episode ran
    assert sorted(df["case_id"]) == sorted(set(df["case_id"])) and len(df) == 2
    assert df["llm_calls"].tolist() == [2, 2]
