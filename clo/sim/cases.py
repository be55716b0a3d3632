"""Seeded task cases: the same case id gives the same initial state on any machine.

A case is identified by (task, split, index). Case ids live in disjoint numeric ranges per split,
so Train, Validation and Test never share a case by construction, and the random stream of a
case is derived from a cryptographic hash of (seed_base, task, case_id), never from global state.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

SPLITS = ("train", "val", "test")
#: Case families. ``dev``: development, tuning and the test suite; ``report``: the ``experiment=``
#: presets, whose numbers go into tables. Never change tasks, experts, agents or thresholds because
#: of a ``report`` result. Replicate r of a family draws every case (demos, Train, Validation,
#: Test) from ``family_seed_base(family, r)``; conditions within a replicate share them.
FAMILY_BASES = {"dev": 0, "report": 1_000_000}
MAX_REPLICATES = 1_000_000  # bases are this far apart, so the families never share a seed_base
SPLIT_OFFSET = {"train": 0, "val": 100_000, "test": 200_000}
MAX_CASES_PER_SPLIT = 100_000


@dataclass(frozen=True)
class Case:
    task: str
    split: str
    index: int
    case_id: int
    seed: int

    def rng(self) -> np.random.Generator:
        return np.random.default_rng(self.seed)


def family_seed_base(family: str, replicate: int = 0) -> int:
    """The ``seed_base`` of replicate ``replicate`` of a case family (dev replicate 0 is 0)."""
    if family not in FAMILY_BASES:
        raise ValueError(f"unknown case family {family!r}; choose one of {sorted(FAMILY_BASES)}")
    if not 0 <= replicate < MAX_REPLICATES:
        raise ValueError(f"replicate {replicate} out of range [0, {MAX_REPLICATES})")
    return FAMILY_BASES[family] + replicate


def case_seed(task: str, case_id: int, seed_base: int) -> int:
    digest = hashlib.sha256(f"clo/{seed_base}/{task}/{case_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def make_case(task: str, split: str, index: int, seed_base: int = 0) -> Case:
    if split not in SPLIT_OFFSET:
        raise ValueError(f"unknown split {split!r}; choose one of {SPLITS}")
    if not 0 <= index < MAX_CASES_PER_SPLIT:
        raise ValueError(f"case index {index} out of range [0, {MAX_CASES_PER_SPLIT})")
    case_id = SPLIT_OFFSET[split] + index
    return Case(task, split, index, case_id, case_seed(task, case_id, seed_base))


def make_cases(task: str, split: str, n: int, seed_base: int = 0, start: int = 0) -> list[Case]:
    return [make_case(task, split, start + i, seed_base) for i in range(n)]
