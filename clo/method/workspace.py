"""The agent's workspace: the only place an agent reads from and writes to.

Layout: interface.md / interface.json, demos/demos.hdf5 (filtered to the obs option), policy/
(the candidate being written), feedback/gNN/ (Train traces and outcomes; Validation aggregate
only), feedback/history.json (scores of all candidates), archive/ (read-only references, or
absent). Test results are never written here.
"""
from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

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
