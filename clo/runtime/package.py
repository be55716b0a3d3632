"""A policy package as a controller of the episode loop: one sandboxed process per episode."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Optional

import numpy as np

from clo.protocols import StepObservation
from clo.runtime.episode import EpisodeResult, run_episode
from clo.runtime.policy_error import PolicyError, python_places
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import SandboxConfig
from clo.sim.cases import Case


class PackageController:
    """``policy.py``'s ``Policy`` in its own sandboxed process (a fresh one per episode)."""

    def __init__(self, policy_dir: Path, interface: dict, scratch_dir: Path, sandbox: SandboxConfig):
        self.policy_dir, self.interface = Path(policy_dir), dict(interface)
        self.scratch_dir, self.sandbox = Path(scratch_dir), sandbox
        self.process: Optional[PolicyProcess] = None

    @contextmanager
    def _relative_paths(self) -> Iterator[None]:
        """The policy's errors name its files as ``policy/...`` and no host directory: they reach
        the agent's prompts (Train feedback), which must not depend on where the run lives."""
        try:
            yield
        except PolicyError as err:
            raise err.hide_host_paths({str(self.policy_dir): "policy", str(self.scratch_dir): "scratch",
                                       **python_places()})

    def start(self, instruction: str) -> None:
        self.scratch_dir.mkdir(parents=True, exist_ok=True)
        self.process = PolicyProcess(self.policy_dir, dict(self.interface, instruction=instruction),
                                     self.scratch_dir, self.sandbox)
        with self._relative_paths():
            self.process.start()

    def reset(self, obs: StepObservation) -> None:
        with self._relative_paths():
            self.process.reset(obs.eager, obs.lazy, obs.absent, obs.fetch)

    def act(self, obs: StepObservation) -> np.ndarray:
        with self._relative_paths():
            return self.process.act(obs.eager, obs.lazy, obs.absent, obs.fetch)

    def close(self) -> None:
        if self.process is not None:
            self.process.close()

    @property
    def phase(self) -> str:
        return self.process.last_phase if self.process is not None else ""

    @property
    def policy_s(self) -> float:
        return self.process.total_policy_s if self.process is not None else 0.0

    @property
    def fetch_counts(self) -> dict:
        return self.process.fetch_counts if self.process is not None else {}


def run_package_episode(env, case: Case, policy_dir: Path, interface: dict, obs, sandbox: SandboxConfig,
                        scratch_dir: Path, horizon: int, video_path: Path | None = None,
                        frame_cameras: tuple[str, ...] = ()) -> EpisodeResult:
    """One episode of ``case`` with the package in ``policy_dir`` (``obs``: an ObsConfig;
    ``frame_cameras``: Train key frames of these cameras, see ``clo.runtime.keyframes``)."""
    controller = PackageController(policy_dir, interface, scratch_dir, sandbox)
    return run_episode(env, controller, case, horizon, obs, video_path, frame_cameras)
