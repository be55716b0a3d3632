"""``+tracking=wandb``: each finished job becomes a W&B run, offline by default (``wandb sync`` uploads it).

Logged: the composed config; per generation (the step) Train and Validation success and the
agent session's LLM usage; in the summary, Test success, usage totals and run.json's outcome; the
selected policy package and the rollout videos as artifacts. Files go to ``<dir>/wandb/``
(default dir: the sweep directory, or the run directory of a single run).
"""
from __future__ import annotations

import logging
import re
from pathlib import Path

from clo.tracking.callback import TrackingCallback
from clo.tracking.record import TrackedRun

log = logging.getLogger("clo")


def artifact_name(kind: str, run: TrackedRun) -> str:
    return re.sub(r"[^\w.-]", "_", f"{kind}-{run.name}")


class WandbCallback(TrackingCallback):
    library, option = "wandb", "wandb"

    def __init__(self, project: str = "clo", mode: str = "offline", entity: str | None = None,
                 dir: str | None = None) -> None:
        super().__init__()
        self.project, self.mode, self.entity, self.dir = project, mode, entity, dir

    def log_run(self, run: TrackedRun, config: dict, root: Path) -> None:
        import wandb

        out = Path(self.dir) if self.dir else root
        if any((out / "wandb").glob(f"*run-*-{run.key}")):
            log.info("tracking: %s is already in %s (W&B run %s)", run.run_dir, out / "wandb", run.key)
            return
        settings = wandb.Settings(console="off", x_disable_stats=True, save_code=False, disable_git=True, silent=True)
        wb = wandb.init(project=self.project, entity=self.entity, mode=self.mode, dir=str(out), id=run.key,
                        name=run.name, group=run.tags.get("experiment"), job_type=run.tags.get("method"),
                        tags=[f"{k}={v}" for k, v in run.tags.items()][:64], config=config,
                        reinit="create_new", settings=settings)
        try:
            for generation, metrics in run.generations:
                wb.log({**metrics, "generation": generation}, step=generation)
            wb.summary.update({**run.summary, "run_dir": str(run.run_dir)})
            if run.selected_policy is not None:
                policy = wandb.Artifact(artifact_name("policy", run), type="policy", metadata=run.tags)
                policy.add_dir(str(run.selected_policy))
                wb.log_artifact(policy)
            if run.videos:
                videos = wandb.Artifact(artifact_name("videos", run), type="videos", metadata=run.tags)
                for path in run.videos:
                    videos.add_file(str(path), name=str(path.relative_to(run.run_dir)))
                wb.log_artifact(videos)
        finally:
            wb.finish(exit_code=0 if run.summary.get("status") == "done" else 1)
        log.info("tracking: logged %s to W&B (%s, %s)", run.run_dir, self.mode, out / "wandb")
