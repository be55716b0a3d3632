"""Synthetic run directories (run.json + results.parquet) and sweeps of them, shared by the
multirun_analysis tests; the sweeps are pytest fixtures."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest


from multirun_analysis.stats import fmt_interval, wilson

IT, FE = "Iterative (synth)", "First executable (synth)"


def ci(s: int, n: int) -> str:
    """A cell's compact Wilson interval, as the tables print it."""
    return fmt_interval(*wilson(s, n))


def write_results(path: Path, df: pd.DataFrame) -> None:
    df.to_parquet(path, index=False)


# ------------------------------------------------------------------ synthetic runs
def make_run(
    run_dir: Path,
    *,
    task: str,
    successes: dict[tuple[str, int], int],
    n: dict[str, int],
    selected: int | None,
    first_exec: int | None = 1,
    obs: str = "full",
    ref: str = "none",
    method: str = "iterative",
    experiment: str = "table1_source",
    replicate: int = 0,
    role: str = "source",
    status: str = "done",
    results: bool = True,
    seed_base: int = 0,
) -> Path:
    """``successes[(split, generation)]`` = how many of the split's ``n[split]`` cases succeed
    (cases ``{split}-{i:02d}`` with seeds ``seed_base + i``, as clo's replicates reuse case ids with
    their own seeds; the first k succeed)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    gens = sorted({g for _, g in successes})
    run_id = f"{task}-{obs}-{ref}-{replicate}-{run_dir.name}"
    meta = {
        "run_id": run_id, "status": status, "experiment": experiment, "task": task,
        "task_role": role, "obs": obs, "ref": ref, "model": "synth", "method": method,
        "replicate": replicate, "generations": len(gens),
        "first_executable_generation": first_exec, "selected_generation": selected,
        "config_digest": "abc", "versions": {"clo": "0.1.0"}, "error": None,
    }
    (run_dir / "run.json").write_text(json.dumps(meta))
    if not results:
        return run_dir
    rows = []
    for (split, gen), k in successes.items():
        for i in range(n[split]):
            rows.append({
                "run_id": run_id, "experiment": experiment, "task": task, "obs": obs,
                "ref": ref, "model": "synth", "method": method, "replicate": replicate,
                "generation": gen, "split": split, "case_id": f"{split}-{i:02d}", "seed": seed_base + i,
                "success": i < k, "steps": 100, "horizon": 300, "error": "", "sim_s": 0.1,
                "policy_s": 0.01, "llm_calls": 2 if method == "online" else 0,
                "prompt_tokens": 0, "completion_tokens": 0, "cost_usd": 0.0,
                "selected": gen == selected, "first_executable": gen == first_exec,
            })
    write_results(run_dir / "results.parquet", pd.DataFrame(rows))
    return run_dir


SOURCE_N = {"train": 10, "val": 10, "test": 30}


def source_gens(train: list[int], val: list[int], test: list[int]) -> dict[tuple[str, int], int]:
    out: dict[tuple[str, int], int] = {}
    for split, values in (("train", train), ("val", val), ("test", test)):
        for g, k in enumerate(values, start=1):
            out[(split, g)] = k
    return out


@pytest.fixture
def source_sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "multirun" / "2026-12-12" / "10-00-00"
    # OpenDrawer: selected generation 3 (17/30), first executable generation 1 (5/30).
    make_run(sweep / "0", task="OpenDrawer", selected=3, n=SOURCE_N,
             successes=source_gens([2, 5, 8], [1, 4, 6], [5, 12, 17]))
    # TurnOffSinkFaucet: selected generation 2 (21/30), first executable 1 (3/30).
    make_run(sweep / "1", task="TurnOffSinkFaucet", selected=2, n=SOURCE_N,
             successes=source_gens([3, 9, 9], [2, 8, 7], [3, 21, 19]))
    # A running run (would add 30/30 if it were counted) and one without results.
    make_run(sweep / "3", task="OpenDrawer", selected=1, status="running", n=SOURCE_N,
             successes=source_gens([10], [10], [30]))
    make_run(sweep / "10", task="OpenDrawer", selected=1, n=SOURCE_N, results=False,
             successes=source_gens([10], [10], [30]))
    return sweep


ABLATION_N = {"train": 5, "val": 5, "test": 10}
# obs -> (OpenDrawer, TurnOnMicrowave) selected-generation Test successes out of 10
ABLATION = {"full": (9, 1), "rgb_only": (4, 1), "no_geom": (8, 0)}


@pytest.fixture
def ablation_sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "ablation"
    job = 0
    for obs, per_task in ABLATION.items():
        for task, k in zip(("OpenDrawer", "TurnOnMicrowave"), per_task):
            # generation 2 is selected; generation 1 and 3 have other Test numbers
            make_run(sweep / str(job), task=task, obs=obs, experiment="table2_ablation",
                     selected=2, n=ABLATION_N,
                     successes=source_gens([1, 2, 3], [1, 3, 2], [0, k, 10 - k]))
            job += 1
    return sweep


# (task, ref) -> final-generation Test successes out of 10, per replicate
TRANSFER = {
    ("CloseDrawer", "best4"): [10, 0, 5],
    ("OpenMicrowave", "best4"): [2, 6, 4],
    ("CloseDrawer", "none"): [7, 7, 7],
    ("OpenMicrowave", "none"): [3],  # one replicate only
}


@pytest.fixture
def transfer_sweep(tmp_path: Path) -> Path:
    sweep = tmp_path / "transfer"
    job = 0
    for (task, ref), values in TRANSFER.items():
        for rep, k in enumerate(values):
            make_run(sweep / str(job), task=task, ref=ref, replicate=rep, role="target",
                     experiment="table3_transfer", selected=2, n={"train": 5, "test": 10},
                     successes={("train", 1): 1, ("train", 2): 2, ("test", 1): 9 - k // 2,
                                ("test", 2): k})
            job += 1
    return sweep


def read_md(path: Path) -> list[list[str]]:
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("|") and not line.startswith("|:") and not line.startswith("|-"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


# ------------------------------------------------------------------ sweeps of any keys
def as_hydra_job(run_dir: Path, overrides: list[str], config: dict | None = None) -> Path:
    """Give a synthetic run the files a Hydra sweep job has: ``.hydra/overrides.yaml`` (``overrides``
    as typed) and clo's ``config.json`` (``config``, the resolved values)."""
    (run_dir / ".hydra").mkdir(exist_ok=True)
    (run_dir / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    if config is not None:
        (run_dir / "config.json").write_text(json.dumps(config))
    return run_dir


def with_llm_usage(run_dir: Path, model_id: str, per_generation: dict[int, tuple[int, int, float]]) -> Path:
    """Make a synthetic run an LLM run of ``model_id`` (model=openai_compatible, agent=tools):
    generation g's Train/Validation rows carry its session totals ``per_generation[g]`` = (prompt
    tokens, completion tokens, USD), as clo records them."""
    info = json.loads((run_dir / "run.json").read_text())
    info.update(model="openai_compatible", agent="tools", model_id=model_id)
    (run_dir / "run.json").write_text(json.dumps(info))
    df = pd.read_parquet(run_dir / "results.parquet").assign(model="openai_compatible", agent="tools")
    for g, (prompt, completion, usd) in per_generation.items():
        rows = df["split"].isin(["train", "val"]) & (df["generation"] == g)
        df.loc[rows, ["llm_calls", "prompt_tokens", "completion_tokens", "cost_usd"]] = [4, prompt, completion, usd]
    write_results(run_dir / "results.parquet", df)
    return run_dir


# obs -> ref -> selected-generation Test successes out of 10 (README's sweep: obs=rgb_only,full ref=none,initial4,best4)
README_SWEEP = {"rgb_only": {"none": 2, "initial4": 3, "best4": 6}, "full": {"none": 4, "initial4": 7, "best4": 9}}


def make_readme_sweep(root: Path) -> Path:
    """The README's 6-job sweep as a Hydra multirun writes it (job number, overrides), OpenDrawer."""
    sweep = root / "multirun" / "2026-12-24_10-00-00"
    job = 0
    for obs, refs in README_SWEEP.items():
        for ref, k in refs.items():
            run = make_run(sweep / f"{job}_OpenDrawer_{obs}_{ref}_r0", task="OpenDrawer", obs=obs, ref=ref,
                           experiment="default", selected=2, n={"train": 3, "val": 3, "test": 10},
                           successes={("train", 1): 1, ("val", 1): 1, ("test", 1): 0,
                                      ("train", 2): 2, ("val", 2): 2, ("test", 2): k})
            as_hydra_job(run, [f"obs={obs}", f"ref={ref}"])
            job += 1
    return sweep
