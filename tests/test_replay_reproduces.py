"""model.replay=true reproduces a recorded run anywhere: prompts name no host path (the repair
prompt's traceback names ``policy/policy.py``), and a request that recurs gets its recorded
answers in order across the run's sessions, not the first answer each time. Recorded against the
local OpenAI-compatible server (tests/llm_server.py) through the real litellm; replayed in another
directory with no server answering."""
from __future__ import annotations

import json
import os

import pandas as pd
import pytest

from clo.job.runner import run_job
from clo.llm import LLMClient
from llm_helpers import budget, model_cfg
from llm_server import KEY_ENV, SECRET, FakeLLMServer, reply

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
pytest.importorskip("litellm")

RAISES_AT_STEP_3 = '''import numpy as np


class Policy:
    def __init__(self, interface):
        self.t = 0

    def reset(self, obs):
        self.t = 0

    def act(self, obs):
        self.t += 1
        if self.t > 2:
            raise RuntimeError("lost track of the handle")
        a = np.zeros(12)
        a[6], a[11] = -1.0, -1.0
        return a
'''
WORKS = RAISES_AT_STEP_3.replace('raise RuntimeError("lost track of the handle")', "self.t = 0")
TIMINGS = ["sim_s", "policy_s"]


def code(src: str) -> dict:
    return reply(f"Here it is.\n```python\n{src}```")


def overrides(server, root, *extra) -> list[str]:
    """Two generations, one turn a session, no retry of a generation that wrote nothing."""
    return ["task=open_drawer", "method=iterative", "model=openai_compatible", f"model.api_base={server.base_url}",
            "model.model=openai/clo-fake-model", f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0",
            "model.params.max_tokens=256", "agent.tool_calling=false", "agent.max_turns=1",
            "split.train=1", "split.val=1", "split.test=1", "budget.generations=2", "budget.error_repairs=1",
            "budget.max_attempts_per_generation=1", "task.horizon=20", "runtime.progress=false",
            f"archive_root={root / 'archives'}", *extra]


def rows(run) -> pd.DataFrame:
    return pd.read_parquet(run / "results.parquet").drop(columns=["run_id", *TIMINGS])


@pytest.fixture(scope="module")
def recorded(compose, tmp_path_factory):
    """g1: a sentence (no policy); g2 asks the same again and gets a policy that raises at step 3;
    its repair session (with the traceback) gets one that works."""
    root = tmp_path_factory.mktemp("recorded")
    with pytest.MonkeyPatch.context() as mp, FakeLLMServer() as server:
        mp.setenv(KEY_ENV, SECRET)
        server.add(reply("I would pull the handle."), code(RAISES_AT_STEP_3), code(WORKS))
        summary = run_job(compose(overrides(server, root)), root / "sweep" / "job", root)
        requests = list(server.chat_requests)
    return root, summary, requests


def test_the_recorded_run_asks_the_same_twice_and_repairs_a_traceback(recorded):
    root, summary, requests = recorded
    assert len(requests) == 3 and summary["outcome"] == "policy_selected" and summary["selected_generation"] == 2
    assert requests[0]["body"]["messages"] == requests[1]["body"]["messages"]   # g2 asks what g1 asked
    repair = json.dumps(requests[2]["body"]["messages"])
    assert "lost track of the handle" in repair and 'File \\"policy/policy.py\\"' in repair
    for r in requests:                                     # no prompt names a host directory
        assert str(root) not in r["raw"] and os.path.realpath(root) not in r["raw"]


def test_replay_elsewhere_makes_no_request_and_gives_the_same_rows(recorded, compose, tmp_path, monkeypatch):
    root, summary, _ = recorded
    monkeypatch.setenv(KEY_ENV, SECRET)
    recorded_run, run = root / "sweep" / "job", tmp_path / "elsewhere" / "replayed"
    with FakeLLMServer() as stopped:                       # answers nothing: any request would fail
        cfg = compose(overrides(stopped, tmp_path, "model.replay=true",
                                f"model.cache_dir={recorded_run / 'llm' / 'cache'}"))
        again = run_job(cfg, run, tmp_path)
        assert stopped.requests == []
        assert {k: again[k] for k in ("outcome", "selected_generation", "test_successes")} == \
            {k: summary[k] for k in ("outcome", "selected_generation", "test_successes")}
        pd.testing.assert_frame_equal(rows(run), rows(recorded_run))

        # interrupted during generation 2, then resumed: the run's counter goes back to generation 1's,
        # so the redone generation's first request gets its 2nd recorded answer again, not a 3rd
        assert sorted(json.loads((run / "generations" / "g01" / "llm_occurrences.json").read_text()).values()) == [1]
        assert sorted(json.loads((run / "llm" / "occurrences.json").read_text()).values()) == [1, 2]
        (run / "generations" / "g02" / "candidate.json").unlink()
        info = json.loads((run / "run.json").read_text())
        (run / "run.json").write_text(json.dumps({**info, "status": "failed"}))
        resumed = run_job(cfg, run, tmp_path)
        assert stopped.requests == [] and resumed["selected_generation"] == 2
    order = ["generation", "split", "case_id"]
    pd.testing.assert_frame_equal(rows(run).sort_values(order, ignore_index=True),
                                  rows(recorded_run).sort_values(order, ignore_index=True))


def test_a_recurring_request_gets_its_answers_in_order_across_sessions_and_restarts(tmp_path, server, key):
    """Each session is its own client; the run's counter (llm/occurrences.json) spans them, also
    for a client made after the others are gone (a resumed process)."""
    ask = [{"role": "user", "content": "the same question"}]
    server.add(reply("first"), reply("second"))
    rec = tmp_path / "rec"
    for _ in range(2):
        LLMClient(model_cfg(server), budget(), transcript_path=rec / "llm" / "calls.jsonl",
                  cache_dir=rec / "llm" / "cache").complete(ask)
    cfg = model_cfg(None, replay=True, cache_dir=str(rec / "llm" / "cache"))
    answers = [LLMClient(cfg, budget(), transcript_path=tmp_path / "re" / "llm" / "calls.jsonl").complete(ask).content
               for _ in range(2)]
    assert answers == ["first", "second"] and len(server.chat_requests) == 2
