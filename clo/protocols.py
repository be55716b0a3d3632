"""The boundaries the rest of clo codes against: no clo imports here (stdlib only).

- ``Workspace``: the only place a coding agent reads from and writes to.
- ``CodingAgent``: what a method asks of an agent (``initial`` / ``improve`` / ``repair``).
- ``Usage`` and ``AgentTurn``: what one agent session spent and wrote down.

Agents and methods import this module, not each other.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

# ---------------------------------------------------------------------------------- workspace
SCAFFOLD = '''"""Policy scaffold: replace with a closed-loop policy for the task in interface.md."""
import numpy as np


class Policy:
    def __init__(self, interface):
        self.interface = interface

    def reset(self, obs):
        self.phase = "idle"

    def act(self, obs):
        action = np.zeros(12)
        action[6] = -1.0   # gripper open
        action[11] = -1.0  # arm mode
        return action
'''


@dataclass
class Workspace:
    """The agent's workspace.

    Layout: interface.md / interface.json, demos/demos.hdf5 (filtered to the obs option), policy/
    (the candidate being written), feedback/gNN/ (Train traces and outcomes; Validation aggregate
    only), feedback/history.json (scores of all candidates), archive/ (read-only references, or
    absent). Test results are never written here.
    """

    root: Path

    @property
    def interface_md(self) -> Path:
        return self.root / "interface.md"

    @property
    def interface_json(self) -> Path:
        return self.root / "interface.json"

    @property
    def demos(self) -> Path:
        return self.root / "demos" / "demos.hdf5"

    @property
    def policy_dir(self) -> Path:
        return self.root / "policy"

    @property
    def feedback_dir(self) -> Path:
        return self.root / "feedback"

    @property
    def archive(self) -> Path:
        return self.root / "archive"

    def feedback(self, generation: int) -> Path:
        return self.feedback_dir / f"g{generation:02d}"

    def interface(self) -> dict:
        return json.loads(self.interface_json.read_text())

    def history(self) -> list[dict]:
        p = self.feedback_dir / "history.json"
        return json.loads(p.read_text()) if p.exists() else []

    def current(self) -> dict:
        """What the agent is asked to do now: {generation, revise_from, reason}."""
        return json.loads((self.feedback_dir / "current.json").read_text())

    # ------------------------------------------------------------ written by the method
    def init(self, interface: dict, interface_md: str) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        self.interface_json.write_text(json.dumps(interface, indent=1))
        self.interface_md.write_text(interface_md)
        self.feedback_dir.mkdir(exist_ok=True)
        if not self.policy_dir.exists():
            self.policy_dir.mkdir()
            (self.policy_dir / "policy.py").write_text(SCAFFOLD)

    def load_policy(self, src: Path) -> None:
        """Make ``src`` the code the agent revises next."""
        shutil.rmtree(self.policy_dir, ignore_errors=True)
        shutil.copytree(src, self.policy_dir, ignore=shutil.ignore_patterns("__pycache__"))

    # The agent's own files (notes, scratch) outside the managed entries: its memory across
    # generations. A snapshot is kept with each completed generation, so a resumed run redoes an
    # interrupted generation from the memory it had then, not from the half-finished attempt's.
    MANAGED = ("interface.md", "interface.json", "demos", "archive", "feedback", "policy")

    def memory_entries(self) -> list[Path]:
        if not self.root.exists():
            return []
        return sorted(p for p in self.root.iterdir() if p.name not in self.MANAGED)

    def save_memory(self, dst: Path) -> None:
        shutil.rmtree(dst, ignore_errors=True)
        dst.mkdir(parents=True)
        for p in self.memory_entries():
            (shutil.copytree if p.is_dir() else shutil.copy2)(p, dst / p.name)

    def restore_memory(self, src: Path | None) -> None:
        """Make the agent's memory what ``src`` holds (None: empty)."""
        for p in self.memory_entries():
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        if src is not None and src.is_dir():
            for p in sorted(src.iterdir()):
                (shutil.copytree if p.is_dir() else shutil.copy2)(p, self.root / p.name)

    def set_current(self, **task) -> None:
        (self.feedback_dir / "current.json").write_text(json.dumps(task, indent=1))

    def write_history(self, rows: list[dict]) -> None:
        (self.feedback_dir / "history.json").write_text(json.dumps(rows, indent=1))


# ---------------------------------------------------------------------------------- usage
@dataclass
class Usage:
    """LLM usage of a session, an episode or a generation; ``a + b`` adds field by field."""

    llm_calls: int = 0
    prompt_tokens: int = 0
    completion_tokens: int = 0
    cost_usd: float = 0.0

    def __add__(self, other: Usage) -> Usage:
        return Usage(self.llm_calls + other.llm_calls, self.prompt_tokens + other.prompt_tokens,
                     self.completion_tokens + other.completion_tokens, self.cost_usd + other.cost_usd)


# ---------------------------------------------------------------------------------- coding agent
@dataclass
class AgentTurn:
    """What one agent session did: its usage (for results rows), transcript entries, the
    archived implementations it drew on, and files the method keeps in the generation's
    directory beside the transcript (name -> text; e.g. a scaffold's own trajectory)."""

    usage: Usage = field(default_factory=Usage)
    transcript: list[dict] = field(default_factory=list)
    references_used: list[str] = field(default_factory=list)
    artifacts: dict[str, str] = field(default_factory=dict)


class CodingAgent(Protocol):
    """A coding agent writes and revises the policy package in ``ws.policy_dir``."""

    name: str

    def initial(self, ws: Workspace) -> AgentTurn:
        """Write the first policy into ``ws.policy_dir`` from demos and interface (+ archive)."""

    def improve(self, ws: Workspace) -> AgentTurn:
        """Revise ``ws.policy_dir`` (the best candidate so far) from its Train feedback."""

    def repair(self, ws: Workspace) -> AgentTurn:
        """Fix ``ws.policy_dir`` after its Train execution raised; it reruns on the same cases."""


# ---------------------------------------------------------------------------------- policy controller
class StepObservation(Protocol):
    """One step's observation as the episode loop serves it: cheap fields computed at the start
    of the step, camera fields rendered on demand (at most once per step each)."""

    eager: dict                 # every present non-camera field
    lazy: list[str]             # the present camera fields, produced by ``fetch(name)``
    absent: dict[str, str]      # removed field -> the message a policy reading it gets

    def fetch(self, name: str) -> object:
        """The value of lazy field ``name`` this step."""


class ControllerError(Exception):
    """A controller ended its episode early: the episode is a failure, the run goes on.

    ``kind`` becomes the episode's ``error_kind`` and ``str(err)`` (``"[kind] message"``) its
    ``error``; ``details`` (a traceback, a stderr tail) its ``traceback``; ``at_step``: whether
    the step it stopped at is recorded as ``error_step``.
    """

    def __init__(self, kind: str, message: str, details: str = "", at_step: bool = True):
        super().__init__(kind, message)
        self.kind, self.message, self.details, self.at_step = kind, message, details, at_step

    def __str__(self) -> str:
        return f"[{self.kind}] {self.message}"


class PolicyController(Protocol):
    """What the episode loop drives: a policy package in its sandbox, or a model acting online.

    The loop calls ``start(instruction)`` once the scene is reset, ``reset(obs)`` with the first
    observation, then ``act(obs)`` once per control step until success or the horizon, and
    ``close()`` at the end whatever happened; a ``ControllerError`` from any of them ends the
    episode as a failure.
    """

    phase: str                  # the controller's label of its last action ("" for none)
    policy_s: float             # wall-clock seconds spent deciding this episode
    fetch_counts: dict          # lazy field -> fetches this episode

    def start(self, instruction: str) -> None:
        """Get ready for an episode of ``instruction``."""

    def reset(self, obs: StepObservation) -> None:
        """See the episode's first observation."""

    def act(self, obs: StepObservation) -> object:
        """The next action: 12 floats in [-1, 1] (a numpy array)."""

    def close(self) -> None:
        """Release what ``start`` took (idempotent)."""
