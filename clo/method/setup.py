"""Everything a run needs before the loop starts: cases, demos, workspace, evaluator, records."""
from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from rich.progress import Progress

from clo import archive
from clo.config import CloConfig, ObsConfig, RefConfig, TaskConfig
from clo.demos.hdf5 import export_demos, record_demos, replaced_cases
from clo.job import absolute
from clo.protocols import Workspace
from clo.obs.schema import interface_dict, interface_markdown
from clo.job.records import RunRecorder
from clo.runtime.episode_cache import EpisodeCache
from clo.runtime.evaluator import Evaluator
from clo.runtime.backends import sandbox_for_run
from clo.sim.cases import SPLITS, Case, make_cases
from clo.sim.registry import get_task, source_tasks

log = logging.getLogger(__name__)


@dataclass
class RunContext:
    """What a method runs with: its run directory, records, workspace, evaluator and cases, and
    the job's typed config (``cfg``, a :class:`~clo.config.CloConfig`) it reads its options from."""
    cfg: CloConfig
    run_dir: Path
    run_id: str
    archive_dir: Path  # this replicate's archive version (clo.config.CloConfig.archive_dir)
    recorder: RunRecorder
    workspace: Workspace
    evaluator: Evaluator
    interface: dict
    cases: dict[str, list[Case]] = field(default_factory=dict)
    #: (policy digest, split) -> (label, results) of the evaluations done in this process
    evaluated: dict = field(default_factory=dict)

    #: episodes shared with the sweep's other runs (``runtime.episode_cache``), or None
    episode_cache: EpisodeCache | None = None
    #: this run's own episodes, kept as each one ends (``run_dir/episodes/``; None without ``resume``)
    episode_journal: EpisodeCache | None = None

    def evaluate(self, policy_dir: Path, split: str, label: str, video_dir: Path | None = None,
                 frame_cameras: tuple[str, ...] = ()):
        """Episodes of ``policy_dir`` on the split's cases. An episode is a function of the policy
        code and its case, so a package byte-identical to one already evaluated on this split
        (a generation the agent left unchanged) reuses those results instead of re-simulating
        them (``runtime.reuse_identical_evaluations``); the reuse is logged and kept in run.json.
        Episodes this run finished before an interruption come from its journal (run.json
        ``episodes_resumed``); with ``runtime.episode_cache``, episodes another run of the sweep
        simulated for the same package and case come from there (``episodes_from_cache``).
        ``frame_cameras``: key frames per episode (Train feedback; such an evaluation, and one that
        records videos, bypasses both stores)."""
        digest = policy_digest(policy_dir)
        key = (digest, split)
        if self.cfg.runtime.reuse_identical_evaluations and key in self.evaluated:
            earlier, results = self.evaluated[key]
            log.info("%s: the policy is byte-identical to %s's; reusing its %d episodes", label, earlier, len(results))
            reused = dict(self.recorder.info.get("reused_evaluations") or {}, **{label: earlier})
            self.recorder.write_run_json(reused_evaluations=reused)
            return list(results)
        video = video_dir if self.cfg.runtime.video else None
        # the journal serves this evaluation (its label) only: another generation's identical code is
        # the business of reuse_identical_evaluations
        stores = [] if video is not None or frame_cameras else \
            [(s, k, n) for s, k, n in ((self.episode_journal, f"{label}/{digest}", "episodes_resumed"),
                                       (self.episode_cache, digest, "episodes_from_cache")) if s is not None]
        cases, found = self.cases[split], {}
        for store, store_key, record in stores:
            hits = {i: r for i, c in enumerate(cases) if i not in found and (r := store.get(store_key, c)) is not None}
            found.update(hits)
            if hits:
                log.info("%s: %d of %d episodes taken from %s", label, len(hits), len(cases), store.root)
                self.recorder.write_run_json(**{record: dict(self.recorder.info.get(record) or {}, **{label: len(hits)})})
        todo = [c for i, c in enumerate(cases) if i not in found]

        def keep(result) -> None:  # as each episode ends, so an interruption loses only those in flight
            for store, store_key, _ in stores:
                store.put(store_key, result)

        keys = {"frame_cameras": tuple(frame_cameras)} if frame_cameras else {}
        if stores:
            keys["on_result"] = keep
        fresh = self.evaluator.run(policy_dir, self.interface, todo, label, video_dir=video, **keys) if todo else []
        simulated = iter(fresh)
        results = [found[i] if i in found else next(simulated) for i in range(len(cases))]
        self.evaluated[key] = (label, list(results))
        return results


def policy_digest(policy_dir: Path) -> str:
    """SHA-256 over the package's files (relative path and bytes), caches left out."""
    h = hashlib.sha256()
    for p in sorted(Path(policy_dir).rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(policy_dir)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def identity(job: CloConfig, run_id: str) -> dict:
    """The columns that name a run in every results row (and in run.json): ``model`` is the LLM backend
    option, ``agent`` the coding-agent scaffold option (``conf/agent/``: tools, mini_swe_agent, ...)."""
    return {"run_id": run_id, "experiment": job.experiment, "task": job.task.name, "obs": job.obs.option,
            "ref": job.ref.name, "model": job.method.row_model or job.model.name,
            "agent": "none" if job.method.row_model else job.agent.option, "method": job.method.name,
            "replicate": job.replicate}


def make_context(job: CloConfig, run_dir: Path, run_id: str, config_digest: str, original_cwd: Path) -> RunContext:
    """Build what the job's method runs with; each part gets its own piece of the typed config."""
    # before anything is simulated: refuses LLM-written code where nothing isolates the filesystem
    sandbox = sandbox_for_run(job.runtime.sandbox, trusted_code=job.method.runs_trusted_code_only(job.model.name))
    task = get_task(job.task.name)
    cases = {s: make_cases(task.name, s, getattr(job.split, s), seed_base=job.seed_base) for s in SPLITS}
    spent = job.method.uses_model  # a model-free method (bc, evaluate) has no generation budget to record
    info = {"task_role": job.task.role, "generations": job.budget.generations if spent else None,
            "config_digest": config_digest, "split": job.split.name, "budget": job.budget.name if spent else None,
            "cases": {s: len(c) for s, c in cases.items()},
            "case_family": job.split.family, "seed_base": job.seed_base, "sandbox": sandbox}
    recorder = RunRecorder(run_dir, identity(job, run_id), info, resume=job.resume)
    interface = interface_dict(*interface_args(job.task, job.obs))
    evaluator = Evaluator(task.name, job.task.horizon, job.obs, job.runtime, run_dir / "scratch")
    ctx = RunContext(job, run_dir, run_id, absolute(job.archive_dir, original_cwd), recorder,
                     Workspace(run_dir / "workspace"), evaluator, interface, cases)
    if job.method.uses_model:  # the model gets the demonstrations (and the references it may read)
        prepare_workspace(ctx, job.task, job.obs, job.runtime.progress)
        if job.method.reads_references and job.ref.reads_archive:
            give_references(ctx, job.ref, absolute(job.ref.archive, original_cwd))
    episode_context = {
        "task": task.name, "horizon": job.task.horizon, "obs": asdict(job.obs),
        "sandbox": {**{k: getattr(job.runtime, k) for k in ("sandbox", "memory_mb", "step_timeout_s",
                                                             "init_timeout_s", "episode_timeout_s")},
                    "backend": sandbox["backend"]},
        "interface": interface}
    if job.runtime.episode_cache:
        ctx.episode_cache = EpisodeCache(absolute(job.runtime.episode_cache, original_cwd), episode_context)
    if job.resume:
        ctx.episode_journal = EpisodeCache(run_dir / "episodes", episode_context, code_bound=False)
    return ctx


def interface_args(task: TaskConfig, obs: ObsConfig) -> tuple:
    """The arguments of ``interface_dict`` / ``interface_markdown`` for this task and obs option."""
    return (obs.option, task.name, "", task.horizon, obs.height, obs.width)


def prepare_workspace(ctx: RunContext, task: TaskConfig, obs: ObsConfig, progress: bool) -> None:
    """Record the scripted expert's demos on the Train cases and lay out the agent's workspace.

    Train cases are the cases with a successful demo: one the expert fails is replaced by the next
    unused Train case of the same family (``record_demos``); the run goes on with the replaced
    list (``ctx.cases['train']``, so Train episodes run on the demos' cases) and run.json's
    ``replaced_cases`` says which and why."""
    train, ws = ctx.cases["train"], ctx.workspace
    demos_full = ctx.run_dir / "demos" / "demos_full.hdf5"
    with Progress(disable=not progress) as bar:
        tid = bar.add_task("demos (scripted expert)", total=len(train))
        records = record_demos(ctx.evaluator.env(train[0]), train, demos_full, seed_base=ctx.cfg.seed_base,
                               builder_kw={"height": obs.height, "width": obs.width}, progress=lambda: bar.advance(tid))
    train = ctx.cases["train"] = [r.case for r in records]
    replaced = replaced_cases(records)
    for r in replaced:
        log.warning("Train case %d replaced by case %d: %s", r["case_id"], r["replaced_by"], r["reason"])
    ctx.recorder.write_run_json(replaced_cases=replaced)
    instruction = ctx.evaluator.env(train[0]).instruction()
    ctx.interface["instruction_example"] = instruction
    ws.init(ctx.interface, interface_markdown(*interface_args(task, obs)).replace(
        "Instruction: ", f"Instruction (per case; e.g.): {instruction}", 1))
    ws.demos.parent.mkdir(parents=True, exist_ok=True)
    export_demos(demos_full, ws.demos, obs.option)


def give_references(ctx: RunContext, ref: RefConfig, ref_dir: Path) -> None:
    """Link the archive ``ref`` reads into the workspace; run.json records which version it read."""
    manifest = archive.require(ref_dir, ref.name, source_tasks())
    link_archive(ctx.workspace, ref_dir)
    ctx.recorder.write_run_json(archive_read={"path": str(ref_dir), "replicate": ctx.cfg.replicate,
                                              "version": manifest.get("version"),
                                              "tasks": sorted(manifest["tasks"]),
                                              "writers": archive.writers(manifest)})


def link_archive(ws: Workspace, archive_dir: Path) -> None:
    """Expose the archive read-only inside the workspace (a link; nothing is copied)."""
    if ws.archive.is_symlink() or ws.archive.exists():
        ws.archive.unlink()
    os.symlink(archive_dir.resolve(), ws.archive, target_is_directory=True)
