"""Candidates of a run and the selection rule (stdlib only, so the analysis can apply it too)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Candidate:
    generation: int
    executable: bool
    train_successes: int
    train_episodes: int
    val_successes: int
    val_episodes: int
    attempts: int

    @property
    def train_rate(self) -> float:
        return self.train_successes / self.train_episodes if self.train_episodes else 0.0

    @property
    def val_rate(self) -> float:
        return self.val_successes / self.val_episodes if self.val_episodes else 0.0


def best_candidate(candidates: list[Candidate], use_val: bool) -> Candidate | None:
    """Validation success, then Train success, then the earlier generation. Without Validation
    cases (the transfer protocol) the latest executable candidate is the final one."""
    eligible = [c for c in candidates if c.executable]
    if not eligible:
        return None
    if not use_val:
        return eligible[-1]
    return max(eligible, key=lambda c: (c.val_rate, c.train_rate, -c.generation))


def improvement_parent(candidates: list[Candidate]) -> Candidate | None:
    """Each revision starts from the best eligible evaluated candidate (Validation, then Train)."""
    return best_candidate(candidates, use_val=True)
