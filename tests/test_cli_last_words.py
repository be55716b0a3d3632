"""A run's last words, read from a tiny run's records: per generation Train and Validation and
what changed, Test x/N with its Wilson interval for the first executable and the selected
generation, the run directory and the next commands."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import pandas as pd

from clo.job.last_words import last_words
from clo.job.records import NO_EXECUTABLE, POLICY_SELECTED, write_results
from clo.method.candidates import Candidate
from multirun_analysis.stats import fmt_interval, wilson

IDENTITY = {"task": "OpenDrawer", "method": "iterative", "obs": "full", "ref": "none", "model": "synth",
            "replicate": 0}


def rows(generation: int, split: str, successes: list[bool]) -> list[dict]:
    return [{"generation": generation, "split": split, "case_id": i, "success": s} for i, s in enumerate(successes)]


def tiny_run(run_dir: Path, candidates: list[Candidate], policies: dict[int, str], results: list[dict],
             **info) -> Path:
    for c in candidates:
        gen = run_dir / "generations" / f"g{c.generation:02d}"
        (gen / "policy").mkdir(parents=True)
        (gen / "policy" / "policy.py").write_text(policies[c.generation])
        (gen / "candidate.json").write_text(json.dumps(asdict(c)))
    (run_dir / "run.json").write_text(json.dumps({**IDENTITY, "status": "done", **info}))
    write_results(pd.DataFrame(results), run_dir / "results.parquet")
    return run_dir


def test_generations_test_intervals_and_next_commands(tmp_path):
    cands = [Candidate(1, True, 1, 2, 0, 2, 1), Candidate(2, True, 2, 2, 2, 2, 2), Candidate(3, True, 2, 2, 1, 2, 1)]
    policies = {1: "a = 1\nb = 2\n", 2: "a = 1\nb = 3\nc = 4\n", 3: "a = 1\nb = 3\nc = 4\n"}
    results = (rows(1, "train", [True, False]) + rows(1, "val", [False, False]) + rows(2, "train", [True, True])
               + rows(2, "val", [True, True]) + rows(3, "train", [True, True]) + rows(3, "val", [True, False])
               + rows(1, "test", [False, False, True]) + rows(2, "test", [True, True, False]))
    run_dir = tiny_run(tmp_path / "run", cands, policies, results, outcome=POLICY_SELECTED,
                       first_executable_generation=1, selected_generation=2)
    lines = last_words(run_dir).splitlines()
    assert lines[0].startswith("OpenDrawer (") and "policy selected" in lines[0]
    table = {line.split()[0]: line.split(maxsplit=3)[1:] for line in lines[1:5]}
    assert table["1"] == ["1/2", "0/2", "first policy"]
    assert table["2"] == ["2/2", "2/2", "from generation 1: policy.py, +2 -1; 2 attempts"]
    assert table["3"] == ["2/2", "1/2", "from generation 2: unchanged"]  # g2 was the best so far
    text = "\n".join(lines)
    assert f"Test, first executable (generation 1): 1/3, 95% Wilson interval {fmt_interval(*wilson(1, 3))}%" in text
    assert f"Test, selected (generation 2): 2/3, 95% Wilson interval {fmt_interval(*wilson(2, 3))}%" in text
    assert f"Run directory: {run_dir}" in text
    assert f"python -m multirun_analysis {run_dir} --html" in text
    assert f"python -m multirun_analysis.videos {run_dir}" in text


def test_a_run_without_an_executable_policy(tmp_path):
    cands = [Candidate(1, False, 0, 2, 0, 0, 3)]
    results = rows(1, "train", [False, False]) + rows(0, "test", [False, False])
    run_dir = tiny_run(tmp_path / "run", cands, {1: "raise SystemExit\n"}, results, outcome=NO_EXECUTABLE,
                       first_executable_generation=None, selected_generation=None)
    text = last_words(run_dir)
    assert "first policy; 3 attempts; not executable" in text
    assert "Test: 0/2 (no executable policy" in text
