"""The plan of a run or sweep, printed before its first job starts: runs, agent sessions, and the
most API calls and USD that the budget caps allow (``budget`` and the model's prices in
``model.client``). ``dry_run=true`` prints it and exits; nothing runs and no folder is made.

An iterative run opens at most ``generations x (max_attempts_per_generation + error_repairs)``
agent sessions (a generation's session, its retries while the code does not execute, its repairs
after a crash), each of at most ``budget.api_calls`` calls and ``budget.cost_usd`` (less where the
prices bound a call: ``context_window x input price + max_tokens x output price``). An online run
opens one session per Test episode. A job that reads a missing archive first runs the source tasks.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, open_dict, read_write

#: job folders' names before they named the writer (model and agent); such runs are not resumed by name
LEGACY_SUBDIR = "{num}_{task}_{obs}_{ref}_r{replicate}"


@dataclass
class JobPlan:
    writer: str
    runs: int = 1          # the job itself and the archive-building source runs it needs first
    sessions: int = 0      # agent sessions that send LLM requests (0: no LLM)
    calls: int = 0
    usd: float = 0.0


def sessions_per_run(job) -> int:
    """The most agent sessions one run of ``job`` opens (0 when it sends no LLM request)."""
    from clo.job.runner import spends_on_llm

    if not spends_on_llm(job):
        return 0
    if job.method.name == "online":
        return int(job.split.test)
    b = job.budget
    return int(b.generations) * (int(b.max_attempts_per_generation) + int(b.error_repairs))


def calls_per_session(job) -> int:
    return int(job.method.calls_per_episode if job.method.name == "online" else job.budget.api_calls)


def session_usd(job) -> float:
    """The most one session may spend: ``budget.cost_usd``, or less where configured prices bound it."""
    cap, client = float(job.budget.cost_usd), job.model.client
    if client.input_cost_per_token is None and client.output_cost_per_token is None:
        return cap  # litellm's price map: the client enforces the cap on its estimates
    in_price, out_price = float(client.input_cost_per_token or 0.0), float(client.output_cost_per_token or 0.0)
    if in_price == 0.0 and out_price == 0.0:
        return 0.0
    max_out = job.model.params.get("max_tokens") or job.model.params.get("max_completion_tokens")
    if client.context_window and max_out:
        per_call = int(client.context_window) * in_price + int(max_out) * out_price
        return min(cap, per_call * calls_per_session(job))
    return cap


def job_plan(cfg: DictConfig, cwd: Path, built: set[Path]) -> JobPlan:
    """One job's share of the plan: it, and the source runs that build a missing archive version it
    reads, unless an earlier job of ``built`` (archive versions planned so far) builds them."""
    from clo.archive.build import missing_tasks, reads_archive
    from clo.config import archive_writer, job_config
    from clo.job import absolute

    job = job_config(cfg)
    root = absolute(job.archive_dir, cwd)
    builds = len(missing_tasks(root)) if reads_archive(job) and root not in built else 0
    if reads_archive(job):
        built.add(root)
    runs = 1 + builds  # a source run has this job's budget (clo.archive.build.source_config)
    sessions = sessions_per_run(job) * runs
    return JobPlan(archive_writer(job.model.name, job.model.model, job.agent._target_), runs, sessions,
                   sessions * calls_per_session(job), sessions * session_usd(job))


def sweep_overrides(config: DictConfig) -> list[list[str]]:
    """Each job's overrides, as Hydra's basic sweeper forms them (its params, then the command line)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    params = config.hydra.sweeper.get("params") or {}
    lines = [f"{k}={v}" for k, v in params.items()] + list(config.hydra.overrides.task)
    return BasicSweeper.split_arguments(OverridesParser.create().parse_overrides(lines), None)[0]


def summarise(plans: list[JobPlan], sweep_cap: Optional[float]) -> dict:
    """The plan as printed: totals and one entry per writer."""
    by_writer: dict[str, JobPlan] = {}
    for p in plans:
        w = by_writer.setdefault(p.writer, JobPlan(p.writer, runs=0))
        w.runs, w.sessions, w.calls, w.usd = w.runs + p.runs, w.sessions + p.sessions, w.calls + p.calls, w.usd + p.usd
    return {"jobs": len(plans), "runs": sum(p.runs for p in plans), "sessions": sum(p.sessions for p in plans),
            "calls": sum(p.calls for p in plans), "usd": sum(p.usd for p in plans), "sweep_cost_usd": sweep_cap,
            "writers": [vars(w) for w in by_writer.values()]}


def plan_lines(plan: dict) -> list[str]:
    cap = plan["sweep_cost_usd"]
    capped = "" if cap is None else (f"; budget.sweep_cost_usd stops new sessions at ${cap:.2f} (sessions already "
                                     "running finish under their own caps)")
    lines = [f"plan: {plan['jobs']} job(s), {plan['runs']} run(s) (archive builds included), at most "
             f"{plan['sessions']} agent session(s), {plan['calls']} API call(s), ${plan['usd']:.2f}{capped}"]
    for w in plan["writers"]:
        llm = (f"{w['sessions']} session(s), <= {w['calls']} call(s), <= ${w['usd']:.2f}" if w["sessions"]
               else "no LLM request")
        lines.append(f"  {w['writer']}: {w['runs']} run(s), {llm}")
    return lines


def legacy_folders(config: DictConfig, jobs: list[DictConfig]) -> list[str]:
    """Notices for runs of this sweep's jobs in folders named the old way (without the writer)."""
    import json

    from clo.config import job_config
    from clo.method.setup import identity

    sweep = Path(config.hydra.sweep.dir)
    notes = []
    for num, cfg in enumerate(jobs):
        old = sweep / LEGACY_SUBDIR.format(num=num, task=cfg.task.name, obs=cfg.obs.option, ref=cfg.ref.name,
                                           replicate=cfg.replicate)
        try:
            info = json.loads((old / "run.json").read_text())
        except (OSError, ValueError):
            continue
        mine = identity(job_config(cfg), "")
        if all(info.get(k) == mine[k] for k in ("model", "agent", "task", "obs", "ref", "replicate")):
            with read_write(cfg), open_dict(cfg):
                cfg.hydra.job.num = num
                new = sweep / str(cfg.hydra.sweep.subdir)
            if not new.exists():
                notes.append(f"{old} was named before job folders named the model and agent; this job now runs in "
                             f"{new}. To resume it there rather than start over: mv {old} {new}")
    return notes


def composed_jobs(config: DictConfig) -> list[DictConfig]:
    """Each job's config (with Hydra's node), composed as the sweep will compose it."""
    from hydra import compose

    return [compose(config_name="config", overrides=o, return_hydra_config=True) for o in sweep_overrides(config)]


def announce(config: DictConfig, jobs: list[DictConfig], sweep: bool) -> dict:
    """Print the plan of ``jobs`` (and, in a sweep, notices); exit when ``dry_run`` is set. Hydra's
    config is the app's while the jobs' paths resolve (``${hydra:sweep.dir}`` in presets)."""
    from hydra.core.hydra_config import HydraConfig

    cwd = Path(config.hydra.runtime.cwd)
    HydraConfig.instance().set_config(config)
    notes = legacy_folders(config, jobs) if sweep else []
    built: set[Path] = set()
    plan = summarise([job_plan(cfg, cwd, built) for cfg in jobs], config.budget.get("sweep_cost_usd"))
    print("\n".join(plan_lines(plan) + [f"notice: {n}" for n in notes]), flush=True)
    if config.dry_run:
        print("dry_run=true: nothing was run", flush=True)
        sys.exit(0)
    return plan


class PlanCallback(Callback):
    """Hydra callback: the plan before the first job (``-m`` sweeps) or before the run (single runs)."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        announce(config, composed_jobs(config), sweep=True)

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        announce(config, [config], sweep=False)
