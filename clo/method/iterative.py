"""The paper's method: generate, evaluate on Train and Validation, improve from the best
eligible candidate; select by Validation (ties: Train, then the earlier generation); freeze;
evaluate on Test; export the first executable and the selected implementation to the archive.

A generation whose policy is still clo's scaffold, byte for byte (``clo.protocols.SCAFFOLD``: the
agent wrote no policy), is not run: its Train episodes fail with ``error_kind: no_policy_written``,
so it is never executable, never selected and never exported.

A run in which no generation became executable within its budget is a result, not a failure:
run.json ``outcome: no_executable_policy`` and every Test case recorded as a failed episode
(``error_kind: no_executable_policy``), so the tables count it as 0/N. Where the cause lies outside
the agent (the policy process could not start at all, or every agent session ended on a provider
error) the run raises and is marked ``failed`` instead.
"""
from __future__ import annotations

import json
import logging
import shutil
from dataclasses import asdict
from pathlib import Path

from clo import archive
from clo.agents import build_agent
from clo.method import feedback
from clo.method.candidates import Candidate, best_candidate, improvement_parent
from clo.job.records import NO_EXECUTABLE, POLICY_SELECTED
from clo.llm.cache import restore_occurrences, snapshot_occurrences
from clo.method.setup import RunContext
from clo.protocols import SCAFFOLD, AgentTurn, CodingAgent, Usage, Workspace
from clo.runtime.episode import EpisodeResult
from clo.runtime.keyframes import train_frame_cameras

log = logging.getLogger(__name__)
MEMORY = "workspace_memory"  # per generation: the agent's own workspace files when it completed
LLM_OCCURRENCES = "llm_occurrences.json"  # per generation: the run's llm/occurrences.json when it completed
NO_EXECUTABLE_GENERATION = 0                 # the generation column of its Test rows (no generation)
SANDBOX_START_FAILED = "could not start the policy process"  # clo.runtime.policy_process
LLM_INFRASTRUCTURE_STOPS = {"provider_error"}  # agent sessions ended by the provider, not the model
NO_POLICY_WRITTEN = "no_policy_written"      # the error_kind of a scaffold's Train episodes


def completed_generations(run_dir: Path, K: int) -> list[Candidate]:
    """Candidates of the generations an earlier, interrupted attempt finished (contiguous from 1)."""
    out = []
    for g in range(1, K + 1):
        p = run_dir / "generations" / f"g{g:02d}" / "candidate.json"
        if not p.exists():
            break
        out.append(Candidate(**json.loads(p.read_text())))
    return out


def write_transcript(path: Path, turn: AgentTurn) -> None:
    """Append the turn's transcript entries to ``path``; its artifacts go beside it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        for entry in turn.transcript:
            f.write(json.dumps(entry, default=str) + "\n")
    for name, text in turn.artifacts.items():
        (path.parent / name).write_text(text)


def write_history(ws: Workspace, candidates: list[Candidate]) -> None:
    ws.write_history([{**asdict(c), "train_rate": c.train_rate, "val_rate": c.val_rate} for c in candidates])


def generation_dir(run_dir: Path, g: int) -> Path:
    return run_dir / "generations" / f"g{g:02d}"


def generations_to_test(candidates: list[Candidate], selected: Candidate, first: Candidate,
                        every_executable: bool) -> list[Candidate]:
    """The candidates Test evaluates, in generation order: the first executable and the selected
    one (Table I's two rows), or with ``every_executable`` every executable generation."""
    chosen = [c for c in candidates if c.executable] if every_executable else [first, selected]
    return sorted({c.generation: c for c in chosen}.values(), key=lambda c: c.generation)


def run_iterative(ctx: RunContext) -> dict:
    """The method's entry point (``method=iterative``): K generations, selection, Test, export."""
    cfg, rec = ctx.cfg, ctx.recorder
    agent = build_agent(cfg.agent, model=cfg.model, seed=cfg.seed + cfg.replicate, budget=cfg.budget,
                        sandbox=cfg.runtime.sandbox)
    candidates = resume_generations(ctx)
    for g in range(len(candidates) + 1, cfg.budget.generations + 1):
        candidates.append(run_generation(ctx, agent, g, candidates))
        write_history(ctx.workspace, candidates)
    selected = best_candidate(candidates, use_val=bool(ctx.cases["val"]))
    if selected is None:
        return no_executable_result(ctx, candidates)
    first = next(c for c in candidates if c.executable)
    freeze(ctx.run_dir, selected, use_val=bool(ctx.cases["val"]))
    # Test: never written into the workspace, never read by the agent.
    for c in generations_to_test(candidates, selected, first, cfg.method.evaluate_all_generations_on_test):
        if not rec.has(c.generation, "test"):  # else already evaluated before an interruption
            run_test(ctx, c)
    rec.flush(selected=selected.generation, first_executable=first.generation)
    exported = export_to_archive(ctx, first, selected)
    sel_test = [r for r in rec.rows if r["split"] == "test" and r["generation"] == selected.generation]
    return {"outcome": POLICY_SELECTED,
            "selected_generation": selected.generation, "first_executable_generation": first.generation,
            "test_successes": sum(r["success"] for r in sel_test), "test_episodes": len(sel_test),
            "archive_exports": exported}


def resume_generations(ctx: RunContext) -> list[Candidate]:
    """The generations an interrupted attempt completed (none without ``resume``); the agent's
    memory goes back to what it was when the last of them completed."""
    candidates = completed_generations(ctx.run_dir, ctx.cfg.budget.generations) if ctx.cfg.resume else []
    ctx.recorder.keep_generations({c.generation for c in candidates})
    if candidates:
        log.info("resuming after generation %d", candidates[-1].generation)
    last = generation_dir(ctx.run_dir, candidates[-1].generation) if candidates else None
    ctx.workspace.restore_memory(last / MEMORY if last else None)  # forget what an interrupted attempt wrote
    # and what it asked: a redone generation's requests get the answers they got the first time
    restore_occurrences(ctx.run_dir / "llm", last / LLM_OCCURRENCES if last else None)
    write_history(ctx.workspace, candidates)
    return candidates


def run_generation(ctx: RunContext, agent: CodingAgent, g: int, candidates: list[Candidate]) -> Candidate:
    """Generation ``g``: the agent writes (or revises the best candidate), Train until the code
    executes, then Validation; its rows, feedback and ``candidate.json`` (marks it complete)."""
    ws, rec, gen_dir = ctx.workspace, ctx.recorder, generation_dir(ctx.run_dir, g)
    parent = improvement_parent(candidates) if g > 1 else None
    if parent is None:  # the first generation, or nothing ever executed: start from the scaffold's inputs
        turn = agent.initial(ws)
    else:
        ws.load_policy(generation_dir(ctx.run_dir, parent.generation) / "policy")
        ws.set_current(generation=g, revise_from=parent.generation)
        turn = agent.improve(ws)
    write_transcript(gen_dir / "transcript.jsonl", turn)
    if turn.references_used:  # which archived implementations this generation drew on
        refs = {**(rec.info.get("references_used") or {}), str(g): list(turn.references_used)}
        rec.write_run_json(references_used=refs)
    train, usage, attempts = train_until_executable(ctx, agent, g, turn.usage)
    executable = any(r.executed for r in train)
    snapshot = gen_dir / "policy"
    val = ctx.evaluate(snapshot, "val", f"g{g} val", gen_dir / "videos") if executable else []
    feedback.write_episodes(gen_dir / "train_episodes.json", train)
    feedback.write_episodes(gen_dir / "val_episodes.json", val)
    val_summary = feedback.write_val(ws, g, val)
    (gen_dir / "validation_summary.json").write_text(json.dumps(val_summary, indent=1))
    rec.add(g, "train", train, usage, attempt=attempts, executable=executable)
    rec.add(g, "val", val, usage, attempt=attempts, executable=executable)
    cand = Candidate(g, executable, sum(r.success for r in train), len(train),
                     val_summary["successes"], val_summary["episodes"], attempts)
    ws.save_memory(gen_dir / MEMORY)
    snapshot_occurrences(ctx.run_dir / "llm", gen_dir / LLM_OCCURRENCES)
    (gen_dir / "candidate.json").write_text(json.dumps(asdict(cand), indent=1))  # marks g complete
    log.info("generation %d: train %d/%d, val %d/%d", g, cand.train_successes, cand.train_episodes,
             cand.val_successes, cand.val_episodes)
    return cand


def train_until_executable(ctx: RunContext, agent: CodingAgent, g: int, usage: Usage):
    """Snapshot the workspace's policy and run it on Train; a candidate that does not execute is
    tried again (``max_attempts_per_generation``), one that executes but raised is repaired
    (``error_repairs``). Returns the last Train results, the generation's usage and its attempts."""
    budget, ws, gen_dir = ctx.cfg.budget, ctx.workspace, generation_dir(ctx.run_dir, g)
    frames = train_frame_cameras(ctx.cfg)  # key frames for the agent (Train only; agent.train_images)
    attempts, repairs = 1, 0
    while True:
        snapshot = gen_dir / "policy"
        shutil.rmtree(snapshot, ignore_errors=True)
        shutil.copytree(ws.policy_dir, snapshot, ignore=shutil.ignore_patterns("__pycache__"))
        train = unwritten_episodes(ctx) if no_policy_written(snapshot) else \
            ctx.evaluate(snapshot, "train", f"g{g} train", gen_dir / "videos", frame_cameras=frames)
        executable = any(r.executed for r in train)
        raised = any(r.error_kind == "exception" for r in train)
        feedback.write_train(ws, g, train)
        retry = (not executable and attempts < budget.max_attempts_per_generation) or \
                (executable and raised and repairs < budget.error_repairs)
        if not retry:
            return train, usage, attempts
        log.info("generation %d: %s; asking the agent to repair", g,
                 "not executable" if not executable else "Train execution raised")
        ws.set_current(generation=g, revise_from=g, reason="repair")
        repairs += int(executable)
        attempts += 1
        turn = agent.repair(ws)
        write_transcript(gen_dir / "transcript.jsonl", turn)
        usage = usage + turn.usage


def no_policy_written(policy_dir: Path) -> bool:
    """The package's policy.py is still the scaffold clo put into the workspace, byte for byte."""
    p = policy_dir / "policy.py"
    return p.is_file() and p.read_bytes() == SCAFFOLD.encode()


def unwritten_episodes(ctx: RunContext) -> list[EpisodeResult]:
    """Train episodes of a generation that wrote no policy: failed before a step (not executable)."""
    why = (f"[{NO_POLICY_WRITTEN}] no policy written: policy/policy.py is still clo's scaffold, unchanged; "
           "write your policy into policy/policy.py")
    return [EpisodeResult(case=case, success=False, steps=0, horizon=int(ctx.cfg.task.horizon), error=why,
                          error_kind=NO_POLICY_WRITTEN) for case in ctx.cases["train"]]


def freeze(run_dir: Path, selected: Candidate, use_val: bool) -> None:
    """Copy the selected generation's package to ``selected/`` with its selection record."""
    sel_dir = run_dir / "selected"
    shutil.rmtree(sel_dir, ignore_errors=True)
    shutil.copytree(generation_dir(run_dir, selected.generation) / "policy", sel_dir / "policy")
    (sel_dir / "selection.json").write_text(json.dumps({
        "generation": selected.generation, "val_successes": selected.val_successes,
        "val_episodes": selected.val_episodes, "train_successes": selected.train_successes,
        "train_episodes": selected.train_episodes,
        "rule": "max Validation success, then Train success, then the earlier generation"
                if use_val else "no Validation cases: the latest executable generation"}, indent=1))


def run_test(ctx: RunContext, c: Candidate) -> None:
    policy = generation_dir(ctx.run_dir, c.generation) / "policy"
    test = ctx.evaluate(policy, "test", f"g{c.generation} test", ctx.run_dir / "test" / "videos")
    feedback.write_episodes(ctx.run_dir / "test" / f"g{c.generation:02d}_episodes.json", test)
    ctx.recorder.add(c.generation, "test", test, None, attempt=c.attempts, executable=True)


def infrastructure_failure(run_dir: Path, candidates: list[Candidate]) -> str | None:
    """Why a run without an executable generation failed outside the agent, or None when it is
    the agent's result: the policy process never started (sandbox/launcher broken), or every agent
    session ended on a provider error (the LLM server was down) rather than with the model's answer."""
    starts, stops = [], []
    for c in candidates:
        gen_dir = generation_dir(run_dir, c.generation)
        try:
            episodes = json.loads((gen_dir / "train_episodes.json").read_text())
        except (OSError, ValueError):
            episodes = []
        starts += [str(e.get("error") or "") for e in episodes if not e.get("steps")]
        try:
            lines = (gen_dir / "transcript.jsonl").read_text().splitlines()
        except OSError:
            lines = []
        for line in lines:
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if entry.get("event") == "session_end":
                stops.append(entry.get("stopped"))
    if starts and all(SANDBOX_START_FAILED in e for e in starts):
        return f"the policy process never started: {starts[-1]}"
    if stops and all(s in LLM_INFRASTRUCTURE_STOPS for s in stops):
        return f"every agent session ({len(stops)}) ended on an LLM provider error; see llm/calls.jsonl"
    return None


def no_executable_result(ctx: RunContext, candidates: list[Candidate]) -> dict:
    """No generation executed within the budget: every Test case is recorded as a failure, so the
    run counts as 0/N in the tables (a weak model is not averaged only over the runs it managed)."""
    cfg, run_dir, rec = ctx.cfg, ctx.run_dir, ctx.recorder
    infra = infrastructure_failure(run_dir, candidates)
    if infra:
        rec.flush()
        raise RuntimeError(f"no generation produced an executable policy, and not because of the agent: {infra}")
    attempts = sum(c.attempts for c in candidates)
    reason = (f"no generation produced an executable policy ({len(candidates)} generation(s), {attempts} "
              f"attempt(s)); see generations/*/train_episodes.json")
    log.warning("%s: every Test case counts as a failure", reason)
    test = [EpisodeResult(case=case, success=False, steps=0, horizon=int(cfg.task.horizon),
                          error=f"[{NO_EXECUTABLE}] {reason}", error_kind=NO_EXECUTABLE)
            for case in ctx.cases["test"]]
    rec.rows = [r for r in rec.rows if not (r["split"] == "test" and r["generation"] == NO_EXECUTABLE_GENERATION)]
    feedback.write_episodes(run_dir / "test" / f"{NO_EXECUTABLE}_episodes.json", test)
    rec.add(NO_EXECUTABLE_GENERATION, "test", test, None, attempt=0, executable=False)
    rec.flush()  # no generation is selected or first executable
    sel_dir = run_dir / "selected"
    shutil.rmtree(sel_dir, ignore_errors=True)
    sel_dir.mkdir(parents=True)
    (sel_dir / "selection.json").write_text(json.dumps({
        "generation": None, "outcome": NO_EXECUTABLE, "reason": reason,
        "rule": "no executable generation: nothing frozen; every Test case counts as a failure"}, indent=1))
    return {"outcome": NO_EXECUTABLE, "outcome_reason": reason, "selected_generation": None,
            "first_executable_generation": None, "test_successes": 0, "test_episodes": len(test),
            "archive_exports": {}}


def export_to_archive(ctx: RunContext, first: Candidate, selected: Candidate) -> dict:
    """Source runs under the paper's reference conditions (Full, no reference) feed initial4/best4."""
    cfg = ctx.cfg
    if not (cfg.export_archive and cfg.agent.archives_its_policies and cfg.task.role == "source"
            and cfg.obs.option == "full" and not cfg.ref.reads_archive):
        return {}
    out = {}
    for kind, cand in (("initial4", first), ("best4", selected)):
        record = {"run_id": ctx.run_id, "run_dir": str(ctx.run_dir), "generation": cand.generation,
                  "val_successes": cand.val_successes, "val_episodes": cand.val_episodes,
                  "train_successes": cand.train_successes, "train_episodes": cand.train_episodes,
                  "model": cfg.model.name, "model_string": cfg.model.model, "agent": cfg.agent.option}
        manifest = archive.export(ctx.archive_dir / kind, cfg.task.name,
                                  generation_dir(ctx.run_dir, cand.generation) / "policy", record)
        out[kind] = {"path": str(ctx.archive_dir / kind), "version": manifest["version"]}
    return out
