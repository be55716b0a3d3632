"""Evaluate a policy package on a list of cases, with a progress bar; one simulator reused."""
from __future__ import annotations

import logging
from pathlib import Path

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from clo.runtime.episode import EpisodeResult, run_episode
from clo.runtime.sandbox import SandboxConfig
from clo.sim.cases import Case
from clo.sim.registry import make_env

log = logging.getLogger(__name__)


def sandbox_config(runtime_cfg) -> SandboxConfig:
    return SandboxConfig(memory_mb=runtime_cfg.memory_mb, step_timeout_s=runtime_cfg.step_timeout_s,
                         init_timeout_s=runtime_cfg.init_timeout_s,
                         episode_timeout_s=runtime_cfg.episode_timeout_s, backend=runtime_cfg.sandbox)


class Evaluator:
    def __init__(self, task: str, horizon: int, obs_cfg, runtime_cfg, scratch_root: Path):
        self.task, self.horizon, self.obs_cfg = task, horizon, obs_cfg
        self.sandbox = sandbox_config(runtime_cfg)
        self.progress = runtime_cfg.progress
        self.scratch_root = Path(scratch_root)
        self._env = None

    def env(self, case: Case):
        if self._env is None:
            self._env = make_env(self.task, case)
        return self._env

    def run(self, policy_dir: Path, interface: dict, cases: list[Case], label: str) -> list[EpisodeResult]:
        results: list[EpisodeResult] = []
        columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("ok {task.fields[ok]}"), TimeElapsedColumn()]
        with Progress(*columns, disable=not self.progress, transient=False) as bar:
            tid = bar.add_task(label, total=len(cases), ok=0)
            for case in cases:
                r = run_episode(self.env(case), case, Path(policy_dir), interface, self.obs_cfg, self.sandbox,
                                self.scratch_root / f"{case.split}_{case.case_id}", self.horizon)
                results.append(r)
                if r.error:
                    log.info("%s case %s: %s", label, case.case_id, r.error)
                bar.update(tid, advance=1, ok=sum(x.success for x in results))
        return results
