"""Evaluate a policy package on a list of cases, with a progress bar.

``runtime.workers == 1``: episodes run one after the other in this process, on one reused
simulator. ``workers > 1``: a pool of that many worker processes (``spawn`` context: MuJoCo and
EGL do not survive ``fork``), each with its own simulator, builds its own sandboxed policy
processes (in its main thread) and runs whole episodes; results come back in case order and
are the same as a serial run's (an episode is a function of its case). The pool is started at
the first parallel ``run`` and kept for later ones (each worker keeps its simulator); ``close()``
ends it.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import fields
from pathlib import Path
from typing import Callable, Optional

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from clo.config import ObsConfig
from clo.runtime.episode import EpisodeResult
from clo.runtime.package import run_package_episode
from clo.runtime.sandbox import SandboxConfig
from clo.runtime.video import example_cases, package_digest, write_index
from clo.sim.cases import Case
from clo.sim.registry import make_env

log = logging.getLogger(__name__)

#: multiprocessing start method of the worker pool
START_METHOD = "spawn"


def obs_settings(obs_cfg) -> ObsConfig:
    """A plain, picklable ``ObsConfig`` from ``cfg.obs`` (missing fields take its defaults)."""
    return ObsConfig(**{f.name: getattr(obs_cfg, f.name) for f in fields(ObsConfig) if hasattr(obs_cfg, f.name)})


def episode_name(case: Case) -> str:
    """File stem of a case's scratch dir and video: ``{split}_{case_id}``."""
    return f"{case.split}_{case.case_id}"


# ---------------------------------------------------------------------------------------------
# worker side (runs in the pool's processes)

_worker_envs: dict = {}


def _worker_env(task: str, case: Case):
    env = _worker_envs.get(task)
    if env is None:
        env = _worker_envs[task] = make_env(task, case)
    return env


def _worker_episode(task: str, case: Case, policy_dir: str, interface: dict, obs: ObsConfig,
                    sandbox: SandboxConfig, scratch_dir: str, horizon: int,
                    video_path: Optional[str], frame_cameras: tuple[str, ...] = ()) -> EpisodeResult:
    # runs in the worker's main thread: the sandbox is tied to its creating thread
    return run_package_episode(_worker_env(task, case), case, Path(policy_dir), interface, obs, sandbox,
                               Path(scratch_dir), horizon, Path(video_path) if video_path else None,
                               frame_cameras)


def _worker_init(parent_pid: int) -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    logging.basicConfig(level=logging.WARNING)
    _die_with_parent(parent_pid)


def _die_with_parent(parent_pid: int) -> None:
    """A run killed with SIGKILL must not leave its simulators running (Linux PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the pool's own shutdown still applies
        return
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)


# ---------------------------------------------------------------------------------------------


class Evaluator:
    def __init__(self, task: str, horizon: int, obs_cfg, runtime_cfg, scratch_root: Path):
        self.task, self.horizon, self.obs_cfg = task, horizon, obs_cfg
        self.obs = obs_settings(obs_cfg)
        self.sandbox = SandboxConfig.from_runtime(runtime_cfg)
        self.progress = runtime_cfg.progress
        self.workers = max(1, int(getattr(runtime_cfg, "workers", 1) or 1))
        self.scratch_root = Path(scratch_root).resolve()
        self._env = None
        self._pool: Optional[ProcessPoolExecutor] = None

    def env(self, case: Case):
        """This process's simulator (serial episodes, demos, instructions)."""
        if self._env is None:
            self._env = make_env(self.task, case)
        return self._env

    # -- life cycle -----------------------------------------------------------------------
    def close(self) -> None:
        """Stop the worker pool (if one was started). The evaluator stays usable."""
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def __enter__(self) -> "Evaluator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            pool = self._pool
            if pool is not None:
                pool.shutdown(wait=False, cancel_futures=True)
        except Exception:
            pass

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            ctx = multiprocessing.get_context(START_METHOD)
            self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx,
                                             initializer=_worker_init, initargs=(os.getpid(),))
        return self._pool

    # -- running --------------------------------------------------------------------------
    def run(self, policy_dir: Path, interface: dict, cases: list[Case], label: str,
            video_dir: Optional[Path] = None, frame_cameras: tuple[str, ...] = (),
            on_result: Optional[Callable[[EpisodeResult], None]] = None) -> list[EpisodeResult]:
        """One episode per case, results in case order; ``on_result`` is called with each result as
        its episode ends (in completion order; the run's episode journal keeps it). ``video_dir`` (``runtime.video``): then
        the Test cases among them worth a video (``clo.runtime.video.example_cases``: the first
        success and the first failure) run again, each writing a rollout MP4 into
        ``video_dir/<package digest>/`` (:meth:`record_videos`); no video otherwise.
        ``frame_cameras``: key frames of these cameras per episode (Train feedback; none by default)."""
        policy_dir = Path(policy_dir).resolve()
        results = self._episodes(policy_dir, interface, cases, label, None, tuple(frame_cameras), on_result)
        if video_dir is not None and cases and cases[0].split == "test":
            examples = example_cases(results)
            out = Path(video_dir).resolve() / package_digest(policy_dir)
            reruns = self.record_videos(policy_dir, interface, [r.case for r in examples], out, f"{label} videos")
            for first, again in zip(examples, reruns):
                if (first.success, first.steps) != (again.success, again.steps):
                    log.warning("%s case %s: the video's episode differs from the counted one (success %s/%s, "
                                "steps %s/%s)", label, first.case.case_id, again.success, first.success,
                                again.steps, first.steps)
                first.video = again.video
        return results

    def record_videos(self, policy_dir: Path, interface: dict, cases: list[Case], out_dir: Path,
                      label: str = "videos") -> list[EpisodeResult]:
        """Episodes of ``cases``, each with its rollout MP4 ``{split}_{case_id}.mp4`` in ``out_dir``,
        listed in ``out_dir/index.json`` (``clo.runtime.video.write_index``)."""
        policy_dir = Path(policy_dir).resolve()
        results = self._episodes(policy_dir, interface, cases, label, Path(out_dir).resolve(), ())
        write_index(out_dir, policy_dir, results)
        return results

    def _episodes(self, policy_dir, interface, cases, label, video_dir, frame_cameras,
                  on_result=None) -> list[EpisodeResult]:
        columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("ok {task.fields[ok]}"), TimeElapsedColumn()]
        with Progress(*columns, disable=not self.progress, transient=False) as bar:
            tid = bar.add_task(label, total=len(cases), ok=0)
            ok = 0

            def done(r: EpisodeResult) -> None:
                nonlocal ok
                ok += bool(r.success)
                if r.error:
                    log.info("%s case %s: %s", label, r.case.case_id, r.error)
                bar.update(tid, advance=1, ok=ok)
                if on_result is not None:
                    on_result(r)

            if self.workers == 1 or len(cases) <= 1:
                return self._run_serial(policy_dir, interface, cases, video_dir, done, frame_cameras)
            return self._run_pool(policy_dir, interface, cases, video_dir, done, frame_cameras)

    def _video_path(self, video_dir: Optional[Path], case: Case) -> Optional[Path]:
        return video_dir / f"{episode_name(case)}.mp4" if video_dir is not None else None

    def _run_serial(self, policy_dir, interface, cases, video_dir, done, frame_cameras=()) -> list[EpisodeResult]:
        results = []
        for case in cases:
            r = run_package_episode(self.env(case), case, policy_dir, interface, self.obs, self.sandbox,
                                    self.scratch_root / episode_name(case), self.horizon,
                                    self._video_path(video_dir, case), frame_cameras)
            results.append(r)
            done(r)
        return results

    def _run_pool(self, policy_dir, interface, cases, video_dir, done, frame_cameras=()) -> list[EpisodeResult]:
        pool = self._get_pool()
        futures = {}
        try:
            for i, case in enumerate(cases):
                video = self._video_path(video_dir, case)
                fut = pool.submit(_worker_episode, self.task, case, str(policy_dir), dict(interface),
                                  self.obs, self.sandbox, str(self.scratch_root / episode_name(case)),
                                  self.horizon, str(video) if video else None, frame_cameras)
                futures[fut] = i
            results: list[Optional[EpisodeResult]] = [None] * len(cases)
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    r = fut.result()  # a simulator-side error propagates, as in a serial run
                    results[futures[fut]] = r
                    done(r)
            return results  # type: ignore[return-value]
        except BrokenProcessPool as exc:
            self._abandon_pool(futures)
            raise RuntimeError(f"an evaluation worker process died ({exc}); the simulator "
                               "crashed or was killed (out of memory?)") from exc
        except BaseException:
            self._abandon_pool(futures)
            raise

    def _abandon_pool(self, futures) -> None:
        for fut in futures:
            fut.cancel()
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
