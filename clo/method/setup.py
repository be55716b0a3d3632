"""Everything a run needs before the loop starts: cases, demos, workspace, evaluator, records."""
from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf
from rich.progress import Progress

from clo import archive
from clo.demos.hdf5 import export_demos, record_demos
from clo.protocols import Workspace
from clo.obs.schema import interface_dict, interface_markdown
from clo.results import RunRecorder
from clo.runtime.episode_cache import EpisodeCache
from clo.runtime.evaluator import Evaluator
from clo.runtime.sandbox import sandbox_for_run
from clo.sim.cases import SPLITS, Case, make_cases
from clo.sim.registry import get_task, source_tasks

log = logging.getLogger(__name__)


@dataclass
class RunContext:
    cfg: object
    run_dir: Path
    run_id: str
    archive_root: Path
    recorder: RunRecorder
    workspace: Workspace
    evaluator: Evaluator
    interface: dict
    cases: dict[str, list[Case]] = field(default_factory=dict)
    #: (policy digest, split) -> (label, results) of the evaluations done in this process
    evaluated: dict = field(default_factory=dict)

    #: episodes shared with the sweep's other runs (``runtime.episode_cache``), or None
    episode_cache: EpisodeCache | None = None

    def evaluate(self, policy_dir: Path, split: str, label: str, video_dir: Path | None = None):
        """Episodes of ``policy_dir`` on the split's cases. An episode is a function of the policy
        code and its case, so a package byte-identical to one already evaluated on this split
        (a generation the agent left unchanged) reuses those results instead of re-simulating
        them (``runtime.reuse_identical_evaluations``); the reuse is logged and kept in run.json.
        With ``runtime.episode_cache``, episodes another run of the sweep simulated for the same
        package and case are taken from there (run.json ``episodes_from_cache``)."""
        digest = policy_digest(policy_dir)
        key = (digest, split)
        if self.cfg.runtime.reuse_identical_evaluations and key in self.evaluated:
            earlier, results = self.evaluated[key]
            log.info("%s: the policy is byte-identical to %s's; reusing its %d episodes", label, earlier, len(results))
            reused = dict(self.recorder.info.get("reused_evaluations") or {}, **{label: earlier})
            self.recorder.write_run_json(reused_evaluations=reused)
            return list(results)
        video = video_dir if self.cfg.runtime.video else None
        cases, cache = self.cases[split], self.episode_cache if video is None else None
        cached = {}
        if cache is not None:
            cached = {i: r for i, c in enumerate(cases) if (r := cache.get(digest, c)) is not None}
        todo = [c for i, c in enumerate(cases) if i not in cached]
        fresh = self.evaluator.run(policy_dir, self.interface, todo, label, video_dir=video) if todo else []
        if cache is not None:
            for r in fresh:
                cache.put(digest, r)
        simulated = iter(fresh)
        results = [cached[i] if i in cached else next(simulated) for i in range(len(cases))]
        if cached:
            log.info("%s: %d of %d episodes taken from the episode cache %s", label, len(cached), len(cases), cache.root)
            from_cache = dict(self.recorder.info.get("episodes_from_cache") or {}, **{label: len(cached)})
            self.recorder.write_run_json(episodes_from_cache=from_cache)
        self.evaluated[key] = (label, list(results))
        return results


def policy_digest(policy_dir: Path) -> str:
    """SHA-256 over the package's files (relative path and bytes), caches left out."""
    h = hashlib.sha256()
    for p in sorted(Path(policy_dir).rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(str(p.relative_to(policy_dir)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def identity(cfg, run_id: str) -> dict:
    return {"run_id": run_id, "experiment": cfg.experiment, "task": cfg.task.name, "obs": cfg.obs.option,
            "ref": cfg.ref.name, "model": cfg.model.name, "method": cfg.method.name, "replicate": cfg.replicate}


def runs_trusted_code_only(cfg) -> bool:
    """Only clo's own code runs in the sandbox: the embedded agent (model=synth) writes the
    policies, or method=online (the model acts; no code of its runs). method=evaluate scores a
    package from anywhere: untrusted."""
    return cfg.method.name == "online" or (cfg.method.name == "iterative" and cfg.model.name == "synth")


def make_context(cfg, run_dir: Path, run_id: str, config_digest: str, original_cwd: Path) -> RunContext:
    # before anything is simulated: refuses LLM-written code where nothing isolates the filesystem
    sandbox = sandbox_for_run(cfg.runtime.sandbox, trusted_code=runs_trusted_code_only(cfg))
    task = get_task(cfg.task.name)
    root = Path(cfg.archive_root)
    archive_root = root if root.is_absolute() else original_cwd / root
    cases = {s: make_cases(task.name, s, getattr(cfg.split, s), seed_base=cfg.split.seed_base) for s in SPLITS}
    info = {"task_role": cfg.task.role, "generations": cfg.budget.generations, "config_digest": config_digest,
            "split": cfg.split.name, "budget": cfg.budget.name, "cases": {s: len(c) for s, c in cases.items()},
            "sandbox": sandbox}
    recorder = RunRecorder(run_dir, identity(cfg, run_id), info, resume=cfg.resume)
    ws = Workspace(run_dir / "workspace")
    iface_args = (cfg.obs.option, task.name, "", cfg.task.horizon, cfg.obs.height, cfg.obs.width)
    interface = interface_dict(*iface_args)
    evaluator = Evaluator(task.name, cfg.task.horizon, cfg.obs, cfg.runtime, run_dir / "scratch")
    ctx = RunContext(cfg, run_dir, run_id, archive_root, recorder, ws, evaluator, interface, cases)
    if cfg.method.name in ("iterative", "online"):  # both get the demonstrations
        demos_full = run_dir / "demos" / "demos_full.hdf5"
        with Progress(disable=not cfg.runtime.progress) as bar:
            tid = bar.add_task("demos (scripted expert)", total=len(cases["train"]))
            record_demos(evaluator.env(cases["train"][0]), cases["train"], demos_full,
                         builder_kw={"height": cfg.obs.height, "width": cfg.obs.width},
                         progress=lambda: bar.advance(tid))
        instruction = evaluator.env(cases["train"][0]).instruction()
        interface["instruction_example"] = instruction
        ws.init(interface, interface_markdown(*iface_args).replace("Instruction: ", f"Instruction (per case; e.g.): {instruction}", 1))
        ws.demos.parent.mkdir(parents=True, exist_ok=True)
        export_demos(demos_full, ws.demos, cfg.obs.option)
        if cfg.ref.name != "none":
            ref_dir = Path(cfg.ref.archive)
            ref_dir = ref_dir if ref_dir.is_absolute() else original_cwd / ref_dir
            manifest = archive.require(ref_dir, cfg.ref.name, source_tasks())
            link_archive(ws, ref_dir)
            recorder.write_run_json(archive_read={"path": str(ref_dir), "version": manifest.get("version"),
                                                  "tasks": sorted(manifest["tasks"])})
    if cfg.runtime.episode_cache:
        root = Path(cfg.runtime.episode_cache)
        ctx.episode_cache = EpisodeCache(root if root.is_absolute() else original_cwd / root, {
            "task": task.name, "horizon": cfg.task.horizon, "obs": OmegaConf.to_container(cfg.obs, resolve=True),
            "sandbox": {**{k: cfg.runtime[k] for k in ("sandbox", "memory_mb", "step_timeout_s", "init_timeout_s",
                                                       "episode_timeout_s")}, "backend": sandbox["backend"]},
            "interface": interface})
    return ctx


def link_archive(ws: Workspace, archive_dir: Path) -> None:
    """Expose the archive read-only inside the workspace (a link; nothing is copied)."""
    if ws.archive.is_symlink() or ws.archive.exists():
        ws.archive.unlink()
    os.symlink(archive_dir.resolve(), ws.archive, target_is_directory=True)
