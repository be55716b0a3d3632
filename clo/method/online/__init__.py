"""method=online: the coding model acts during the episode (the paper's "online" baseline row).

Every Test episode is one agent session (one :class:`~clo.llm.client.LLMClient`, with
``method.calls_per_episode`` calls, ``budget.wall_clock_s`` and ``budget.cost_usd`` as its
limits). At step 0, and each time the action sequence of the previous answer has been executed,
the model receives the current observation as text -- robot state, contacts and, where the obs
option has them, the labelled parts the cameras see with their positions (GT-Geom + metric 3D)
-- plus the three camera images when ``method.images=true``. It answers with a JSON list of at
most ``method.max_actions_per_call`` actions, which run open-loop until the next call. The
system prompt holds the instruction, the interface and the same demonstrations the iterative
method gets. Calls, tokens and cost are recorded per episode (results.parquet ``llm_calls``);
every call is appended to ``llm/calls.jsonl`` and responses are cached, so ``model.replay=true``
reruns the episodes with zero requests. No model output is ever executed as code: answers are
parsed as numbers only. Finished episodes are kept on resume.

Parts: ``controller`` (the model as a controller of :func:`clo.runtime.episode.run_episode`),
``answers`` (parsing), ``prompt`` (the messages); the observation as text and images comes from
:mod:`clo.obs.text`.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from clo.llm import LLMClient
from clo.llm.cache import restore_occurrences, snapshot_occurrences
from clo.method.online.controller import OnlineController
from clo.method.online.prompt import system_prompt
from clo.method.setup import RunContext
from clo.protocols import Usage
from clo.runtime.episode import EpisodeResult, run_episode

log = logging.getLogger(__name__)
SPLIT = "test"          # the paper reports the online baseline on Test
GENERATION = 1          # one "generation": the online controller itself


def episode_budget(cfg) -> SimpleNamespace:
    """Limits of one online episode's session."""
    return SimpleNamespace(api_calls=int(cfg.method.calls_per_episode), wall_clock_s=float(cfg.budget.wall_clock_s),
                           cost_usd=float(cfg.budget.cost_usd), sweep_cost_usd=cfg.budget.sweep_cost_usd,
                           sweep_ledger=cfg.budget.sweep_ledger)  # each episode is a new session of the sweep


def episode_record(r: EpisodeResult, usage: Usage, instruction: str) -> dict:
    return dict(r.summary(), instruction=instruction, latches=r.latches, render_passes=dict(r.render_passes),
                llm_calls=usage.llm_calls, prompt_tokens=usage.prompt_tokens,
                completion_tokens=usage.completion_tokens, cost_usd=usage.cost_usd)


def run_online(ctx: RunContext) -> dict:
    """method=online: one model session per Test case (finished ones are kept on resume)."""
    cfg = ctx.cfg
    cases = ctx.cases[SPLIT]
    done = {r["case_id"] for r in ctx.recorder.rows if r["split"] == SPLIT}
    ctx.recorder.keep_generations({GENERATION})
    records_path = ctx.run_dir / SPLIT / "episodes.jsonl"
    records_path.parent.mkdir(parents=True, exist_ok=True)
    base_system = system_prompt(ctx.workspace, cfg.task, cfg.obs, cfg.method.max_actions_per_call)
    llm_dir = ctx.run_dir / "llm"
    cache_dir = Path(cfg.model.cache_dir) if cfg.model.cache_dir else llm_dir / "cache"
    counter = ctx.run_dir / SPLIT / "llm_occurrences.json"  # the run's request counter after the last finished episode
    restore_occurrences(llm_dir, counter if done else None)  # an interrupted episode asks again as it did
    for case in cases:
        if case.case_id in done:
            continue
        env = ctx.evaluator.env(case)
        client = LLMClient(cfg.model, episode_budget(cfg), transcript_path=llm_dir / "calls.jsonl",
                           cache_dir=cache_dir, replay=cfg.model.replay, seed=cfg.seed,
                           session=f"{SPLIT}/{case.case_id}")
        controller = OnlineController(client, base_system, cfg.method, cfg.task.horizon, case.case_id)
        result = run_episode(env, controller, case, int(cfg.task.horizon), ctx.evaluator.obs)
        t = client.totals()
        usage = Usage(t["calls"], t["prompt_tokens"], t["completion_tokens"], float(t["cost_usd"]))
        client.log_event({"event": "session_end", "case_id": case.case_id, "success": result.success,
                          "steps": result.steps, "totals": t})
        with records_path.open("a") as f:
            f.write(json.dumps(episode_record(result, usage, env.instruction()), default=str) + "\n")
        ctx.recorder.add(GENERATION, SPLIT, [result], usage, attempt=1, executable=result.executed)
        snapshot_occurrences(llm_dir, counter)
        log.info("online %s: %s in %d steps, %d calls", case.case_id, "success" if result.success else "failure",
                 result.steps, usage.llm_calls)
    ctx.recorder.flush(selected=GENERATION, first_executable=GENERATION)
    rows = [r for r in ctx.recorder.rows if r["split"] == SPLIT]
    calls = [r["llm_calls"] for r in rows]
    # an episode in which the model never gave a usable action is a failed episode, still a result
    return {"outcome": "online_episodes",
            "test_successes": int(sum(bool(r["success"]) for r in rows)), "test_episodes": len(rows),
            "selected_generation": GENERATION, "first_executable_generation": GENERATION,
            "llm_calls_per_episode": round(float(np.mean(calls)), 2) if calls else 0.0,
            "cost_usd": round(float(sum(r["cost_usd"] for r in rows)), 6)}
