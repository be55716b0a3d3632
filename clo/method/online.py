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
"""
from __future__ import annotations

import base64
import io
import json
import logging
import re
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from clo.agents.tools.agent import render
from clo.agents.tools.context import demo_summary
from clo.llm.client import LLMClient, SessionStopped
from clo.method.setup import RunContext
from clo.obs.builder import ObservationBuilder
from clo.obs.schema import interface_markdown
from clo.protocols import Usage
from clo.runtime.episode import EpisodeResult, Trace
from clo.sim.cases import Case
from clo.sim.kitchen_env import POLICY_CAMERAS

log = logging.getLogger(__name__)
SPLIT = "test"          # the paper reports the online baseline on Test
GENERATION = 1          # one "generation": the online controller itself
INSTRUCTION_SLOT = "{{episode_instruction}}"  # filled after each episode's reset


class AnswerError(ValueError):
    """The model's answer is not an executable action sequence (told to the model, not raised)."""


# ------------------------------------------------------------------------------- answers
_FENCE = re.compile(r"```(?:json)?\s*\n(.*?)```", re.S)


def parse_actions(text: str, max_actions: int) -> np.ndarray:
    """``{"actions": [[12 numbers], ...]}`` (or a bare list of rows) -> a (k, 12) array in [-1, 1]."""
    candidates = [m.group(1) for m in _FENCE.finditer(text or "")][::-1] + [text or ""]
    data, err = None, "no JSON found"
    for chunk in candidates:
        chunk = chunk.strip()
        start = min([i for i in (chunk.find("{"), chunk.find("[")) if i >= 0], default=-1)
        if start < 0:
            continue
        try:
            data, _ = json.JSONDecoder().raw_decode(chunk[start:])
            break
        except ValueError as exc:
            err = f"invalid JSON ({exc})"
    if data is None:
        raise AnswerError(f"{err}; answer with {{\"actions\": [[12 numbers], ...]}}")
    rows = data.get("actions") if isinstance(data, dict) else data
    if not isinstance(rows, list) or not rows:
        raise AnswerError('"actions" must be a non-empty list of 12-number lists')
    if rows and all(isinstance(x, (int, float)) for x in rows):
        rows = [rows]  # a single action given flat
    try:
        arr = np.asarray(rows, dtype=float)
    except (TypeError, ValueError):
        raise AnswerError("every action must be a list of 12 numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 12:
        raise AnswerError(f"actions must have shape (k, 12); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AnswerError("actions must be finite numbers")
    if len(arr) > max_actions:
        raise AnswerError(f"{len(arr)} actions; at most {max_actions} per answer")
    return np.clip(arr, -1.0, 1.0)


# ------------------------------------------------------------------------- observations
def _quat_xyzw_to_mat(q) -> np.ndarray:
    x, y, z, w = (float(v) for v in q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _v(a, nd: int = 3) -> str:
    return "[" + ", ".join(f"{float(x):.{nd}f}" for x in np.ravel(a)) + "]"


def visible_parts(builder: ObservationBuilder, eager: dict, max_parts: int) -> list[str]:
    """Labelled non-robot parts the cameras see: pixels, and (with metric 3D) their mean position
    in the world and the arm-base frame; without metric 3D, pixel centroids per camera."""
    table = eager.get("geom_table")
    if table is None:
        return []
    label = {r["id"]: (r["instance"], r["part"], r["class"]) for r in table}
    skip = {"robot", "floor", "world"}
    has_points = f"{POLICY_CAMERAS[0]}_points" in builder.present
    parts: dict[tuple, dict] = {}
    for cam in POLICY_CAMERAS:
        seg = builder.fetch(f"{cam}_segmentation")
        pts = builder.fetch(f"{cam}_points") if has_points else None
        for gid in np.unique(seg):
            if gid < 0 or label.get(int(gid), ("", "", "robot"))[2] in skip:
                continue
            key = label[int(gid)]
            mask = seg == gid
            p = parts.setdefault(key, {"pixels": 0, "sum": np.zeros(3), "cams": {}})
            n = int(mask.sum())
            p["pixels"] += n
            if pts is not None:
                p["sum"] += pts[mask].astype(float).sum(axis=0)
            else:
                v, u = np.nonzero(mask)
                p["cams"][cam] = (float(u.mean()), float(v.mean()))
    base_pos = eager.get("robot0_base_pos")
    base_rot = _quat_xyzw_to_mat(eager["robot0_base_quat"]) if "robot0_base_quat" in eager else None
    lines = []
    for (inst, part, cls), p in sorted(parts.items(), key=lambda kv: -kv[1]["pixels"])[:max_parts]:
        line = f"- {inst} / {part} ({cls}): {p['pixels']} px"
        if has_points:
            world = p["sum"] / p["pixels"]
            line += f", world {_v(world)}"
            if base_pos is not None and base_rot is not None:
                line += f", arm-base frame {_v(base_rot.T @ (world - np.asarray(base_pos)))}"
        else:
            line += ", pixel centroid (u, v) " + "; ".join(f"{c}: ({u:.0f}, {v:.0f})" for c, (u, v) in p["cams"].items())
        lines.append(line)
    if len(parts) > max_parts:
        lines.append(f"- ... {len(parts) - max_parts} smaller parts left out")
    return lines


STATE_FIELDS = ("robot0_eef_pos", "robot0_base_to_eef_pos", "robot0_base_to_eef_quat", "robot0_gripper_qpos",
                "robot0_base_pos", "robot0_torso_qpos", "robot0_mobile_base_qpos")
CONTACT_FIELDS = ("contact_robot", "contact_gripper", "contact_left_finger", "contact_right_finger")


def observation_text(builder: ObservationBuilder, eager: dict, max_parts: int) -> str:
    lines = ["Robot state:"] if "robot0_eef_pos" in eager else []
    lines += [f"- {k}: {_v(eager[k])}" for k in STATE_FIELDS if k in eager]
    if "contact_robot" in eager:
        lines.append("Contacts: " + ", ".join(f"{k[len('contact_'):]}={bool(eager[k])}" for k in CONTACT_FIELDS))
    parts = visible_parts(builder, eager, max_parts)
    if parts:
        lines += ["Visible parts (GT-Geom labels; positions are pixel means of the visible surface):", *parts]
    elif "geom_table" not in eager:
        lines.append("(No part labels under this observation option; use the images.)")
    return "\n".join(lines)


def image_parts(builder: ObservationBuilder) -> list[dict]:
    """The three policy camera images as OpenAI-style ``image_url`` content parts (PNG data URLs)."""
    from PIL import Image

    out = []
    for cam in POLICY_CAMERAS:
        buf = io.BytesIO()
        Image.fromarray(builder.fetch(f"{cam}_image")).save(buf, format="PNG")
        out.append({"type": "text", "text": f"{cam}:"})
        out.append({"type": "image_url", "image_url": {
            "url": "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()}})
    return out


# ------------------------------------------------------------------------------ episodes
def episode_budget(cfg) -> SimpleNamespace:
    """Limits of one online episode's session."""
    return SimpleNamespace(api_calls=int(cfg.method.calls_per_episode), wall_clock_s=float(cfg.budget.wall_clock_s),
                           cost_usd=float(cfg.budget.cost_usd))


def run_online_episode(env, case: Case, client: LLMClient, system_template: str, cfg) -> EpisodeResult:
    """One episode driven by the model; the client's usage is the episode's usage."""
    horizon, m = int(cfg.task.horizon), cfg.method
    t0 = time.perf_counter()
    env.reset_to_case(case)
    system = system_template.replace(INSTRUCTION_SLOT, env.instruction())
    client.log_event({"event": "session_start", "case_id": case.case_id, "instruction": env.instruction()})
    start_latches = env.latch_state()
    builder = ObservationBuilder(env, cfg.obs.option, height=cfg.obs.height, width=cfg.obs.width,
                                 shadows=cfg.obs.shadows, reflections=cfg.obs.reflections)
    result = EpisodeResult(case=case, success=False, steps=0, horizon=horizon)
    trace, history = Trace(), []      # history: (user text, assistant text) of earlier calls
    executed, bad_answers, llm_s = "Episode start: nothing executed yet.", 0, 0.0
    try:
        while result.steps < horizon:
            builder.begin_step()
            eager = builder.eager()
            text = render("online_step", step=result.steps, horizon=horizon, executed=executed,
                          observation=observation_text(builder, eager, int(m.max_parts)))
            content = [{"type": "text", "text": text}, *image_parts(builder)] if m.images else text
            messages = [{"role": "system", "content": system}]
            for u, a in history[-int(m.history_turns):] if int(m.history_turns) > 0 else []:
                messages += [{"role": "user", "content": u}, {"role": "assistant", "content": a}]
            messages.append({"role": "user", "content": content})
            comp = client.complete(messages)
            llm_s += comp.latency_s
            history.append((text, comp.content))
            try:
                actions = parse_actions(comp.content, int(m.max_actions_per_call))
            except AnswerError as err:
                bad_answers += 1
                executed = f"Your last answer was NOT executed: {err}."
                if bad_answers >= int(m.max_bad_answers):
                    result.error_kind = "online_answer"
                    result.error = f"[online_answer] {bad_answers} unusable answers in a row; last: {err}"
                    break
                continue
            bad_answers, first = 0, result.steps
            for action in actions:
                trace.add(eager, action, "online")
                builder.record_action(action)
                done = env.step_action(action)
                result.steps += 1
                if done:
                    result.success = True
                    break
                if result.steps >= horizon:
                    break
                builder.begin_step()
                eager = builder.eager()
            if result.success:
                break
            executed = f"Your last {len(actions)} actions were executed (steps {first}-{result.steps - 1})."
    except SessionStopped as stop:
        if stop.fatal:
            raise
        result.error_kind, result.error = "llm_stopped", f"[llm_stopped] {stop.reason}"
        result.error_step = result.steps
    finally:
        builder.close()
    result.sim_s = time.perf_counter() - t0 - llm_s
    result.policy_s = llm_s
    result.trace = trace.to_dict()
    result.latches = {"start": start_latches, "end": env.latch_state()}
    result.render_passes = dict(builder.render_passes)
    return result


def system_prompt(ctx: RunContext) -> str:
    cfg = ctx.cfg
    iface = interface_markdown(cfg.obs.option, cfg.task.name, "", cfg.task.horizon, cfg.obs.height, cfg.obs.width)
    return render("online_system", instruction=INSTRUCTION_SLOT,
                  interface_md=iface, demo_summary=demo_summary(ctx.workspace, tools=False),
                  max_actions=int(cfg.method.max_actions_per_call), horizon=int(cfg.task.horizon))


def episode_record(r: EpisodeResult, usage: Usage, instruction: str) -> dict:
    return dict(r.summary(), instruction=instruction, latches=r.latches, render_passes=dict(r.render_passes),
                llm_calls=usage.llm_calls, prompt_tokens=usage.prompt_tokens,
                completion_tokens=usage.completion_tokens, cost_usd=usage.cost_usd)


def run_online(ctx: RunContext) -> dict:
    cfg = ctx.cfg
    cases = ctx.cases[SPLIT]
    done = {r["case_id"] for r in ctx.recorder.rows if r["split"] == SPLIT}
    ctx.recorder.keep_generations({GENERATION})
    records_path = ctx.run_dir / SPLIT / "episodes.jsonl"
    records_path.parent.mkdir(parents=True, exist_ok=True)
    base_system = system_prompt(ctx)
    llm_dir = ctx.run_dir / "llm"
    cache_dir = Path(cfg.model.cache_dir) if cfg.model.cache_dir else llm_dir / "cache"
    for case in cases:
        if case.case_id in done:
            continue
        env = ctx.evaluator.env(case)
        client = LLMClient(cfg.model, episode_budget(cfg), transcript_path=llm_dir / "calls.jsonl",
                           cache_dir=cache_dir, replay=cfg.model.replay, seed=cfg.seed,
                           session=f"{SPLIT}/{case.case_id}")
        result = run_online_episode(env, case, client, base_system, cfg)
        t = client.totals()
        usage = Usage(t["calls"], t["prompt_tokens"], t["completion_tokens"], float(t["cost_usd"]))
        client.log_event({"event": "session_end", "case_id": case.case_id, "success": result.success,
                          "steps": result.steps, "totals": t})
        with records_path.open("a") as f:
            f.write(json.dumps(episode_record(result, usage, env.instruction()), default=str) + "\n")
        ctx.recorder.add(GENERATION, SPLIT, [result], usage, attempt=1, executable=result.executed)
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
