"""``python -m multirun_analysis.pack``: a packed sweep, unpacked in another directory, rebuilds
byte-identical tables, carries no episode journals, and its LLM response cache replays a recorded
agent session with zero requests (the real litellm against the local test server)."""
from __future__ import annotations

import json
import os
import tarfile
from pathlib import Path

import pytest
from analysis_sweeps import SOURCE_N, make_run, source_gens
from llm_helpers import POLICY, budget, make_ws, model_cfg, tool_script
from llm_server import KEY_ENV, FakeLLMServer

from clo.agents.tools.agent import ToolLoopAgent
from clo.job.records import read_results
from clo.job.runner import run_job
from multirun_analysis import analyze
from multirun_analysis.pack import main

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
ARCHIVE_POLICY = "def act(x):\n    if x > 0:\n        return 1\n    elif x < 0:\n        return -1\n    return 0\n"
LEFT_OUT = ("episodes", "workspace", "generations", "scratch", "demos")


def make_sweep(sweep: Path, server) -> None:
    """Runs of Tables I-III, a run still running, a job that never started, an archive, one run's
    model named only by its .hydra config, one run's LLM cache recorded by a real agent session,
    and what a run keeps that is not shared (episode journal, workspace, generations, scratch)."""
    make_run(sweep / "0", task="OpenDrawer", selected=2, n=SOURCE_N, successes=source_gens([2, 5], [1, 4], [5, 12]))
    make_run(sweep / "1", task="TurnOffSinkFaucet", selected=1, n=SOURCE_N, successes=source_gens([3], [2], [9]))
    make_run(sweep / "2", task="OpenDrawer", obs="rgb_only", selected=1, n=SOURCE_N,
             successes=source_gens([1], [1], [4]))
    make_run(sweep / "3", task="OpenDrawer", selected=1, status="running", n=SOURCE_N,
             successes=source_gens([10], [10], [30]))
    for job, (ref, k) in enumerate((("none", 3), ("best4", 7)), start=4):
        make_run(sweep / str(job), task="CloseDrawer", ref=ref, role="target", experiment="table3_transfer",
                 selected=1, n={"train": 5, "test": 10}, successes={("train", 1): 2, ("test", 1): k})
    (sweep / "1" / ".hydra").mkdir()
    (sweep / "1" / ".hydra" / "config.yaml").write_text("model:\n  name: openai_compatible\n  model: openai/tiny\n")
    (sweep / "6" / ".hydra").mkdir(parents=True)  # a job whose run never started
    (sweep / "6" / ".hydra" / "config.yaml").write_text("task:\n  name: OpenCabinet\nexperiment: table1_source\n")
    archive = sweep / "archives" / "synth" / "r0" / "initial4"
    (archive / "OpenDrawer" / "policy").mkdir(parents=True)
    (archive / "manifest.json").write_text(json.dumps({"tasks": ["OpenDrawer"]}))
    (archive / "OpenDrawer" / "policy" / "policy.py").write_text(ARCHIVE_POLICY)
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    run = sweep / "0"
    for name in LEFT_OUT:
        (run / name).mkdir(exist_ok=True)
        (run / name / "kept_here.npz").write_bytes(b"\0" * 16)
    server.add(*tool_script())
    ToolLoopAgent(model_cfg(server), seed=7, budget=budget(), cache_dir=run / "llm" / "cache").initial(
        make_ws(run / "workspace" / "session"))
    assert len(server.chat_requests) == 4


def tables(where: Path, monkeypatch) -> dict[str, bytes]:
    """The analysis of ``where/sweep`` run as a user runs it there (``python -m multirun_analysis sweep``)."""
    monkeypatch.chdir(where)
    written = analyze(["sweep"], "sweep/analysis", warn=None)
    return {name: path.read_bytes() for name, path in written.items() if name.endswith((".md", ".csv"))}


def test_a_packed_sweep_rebuilds_identical_tables_and_replays(tmp_path, server, key, monkeypatch, capsys):
    make_sweep(tmp_path / "here" / "sweep", server)
    before = tables(tmp_path / "here", monkeypatch)
    for name in ("table1_source.md", "table2_ablation.csv", "table3_transfer.md", "branch_counts.csv",
                 "runs_not_counted.md", "runs.csv", "cells.csv"):
        assert name in before, name
    assert b"openai/tiny" in before["table1_source.md"]  # the model named by sweep/1/.hydra
    assert b"OpenCabinet" in before["runs_not_counted.md"] and b"sweep/3" in before["runs_not_counted.md"]

    shared = tmp_path / "share.tar.gz"
    assert main([str(tmp_path / "here" / "sweep"), str(shared)]) == 0
    assert "packed" in capsys.readouterr().out
    with tarfile.open(shared) as tar:
        names = tar.getnames()
        (tmp_path / "elsewhere").mkdir()
        tar.extractall(tmp_path / "elsewhere", filter="data")
    assert "sweep/0/llm/cache" in "\n".join(names) and "sweep/archives/synth/r0/initial4/manifest.json" in names
    assert not [n for n in names if set(Path(n).parts) & {*LEFT_OUT, "analysis"}], names
    assert tables(tmp_path / "elsewhere", monkeypatch) == before

    # the shared cache replays the recorded session: zero requests, the same policy written
    with FakeLLMServer() as silent:
        cache = tmp_path / "elsewhere" / "sweep" / "0" / "llm" / "cache"
        replayed = make_ws(tmp_path / "replay" / "ws")
        ToolLoopAgent(model_cfg(silent), seed=7, budget=budget(), cache_dir=cache, replay=True).initial(replayed)
        assert silent.requests == []
    assert (replayed.policy_dir / "policy.py").read_text() == POLICY


def test_packing_a_folder_without_runs_is_an_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), str(tmp_path / "out.tar.gz")]) == 2
    assert "no run directories (run.json)" in capsys.readouterr().err
    assert not (tmp_path / "out.tar.gz").exists()
    assert main([str(tmp_path / "missing"), str(tmp_path / "out.tar.gz")]) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_the_archive_is_reproducible(tmp_path):
    make_run(tmp_path / "sweep" / "0", task="OpenDrawer", selected=1, n=SOURCE_N, successes=source_gens([1], [1], [1]))
    assert main([str(tmp_path / "sweep"), str(tmp_path / "a.tar.gz")]) == 0
    assert main([str(tmp_path / "sweep"), str(tmp_path / "b.tar.gz")]) == 0
    assert (tmp_path / "a.tar.gz").read_bytes() == (tmp_path / "b.tar.gz").read_bytes()


def tools_run(server, root: Path, *extra: str) -> list[str]:
    """A real iterative run of the tools agent against the local server, tiny and short."""
    return ["task=open_drawer", "model=openai_compatible", "agent=tools", f"model.api_base={server.base_url}",
            "model.model=openai/clo-fake-model", f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0",
            "model.params.max_tokens=256", "split.train=1", "split.val=1", "split.test=2", "budget.generations=1",
            "budget.error_repairs=0", "task.horizon=40", "runtime.progress=false",
            f"archive_root={root / 'archives'}", *extra]


ROW = ["generation", "split", "case_id", "seed", "success", "steps", "llm_calls"]


@pytest.mark.slow
def test_a_packed_real_run_replays_with_zero_requests(tmp_path, server, key, compose, monkeypatch):
    """A real run recorded against the server, packed and unpacked elsewhere: the same tables, and
    ``model.replay=true`` with the unpacked cache reruns it with no request and the same rows."""
    sweep = tmp_path / "here" / "sweep"
    server.add(*tool_script())
    run_job(compose(tools_run(server, sweep)), sweep / "0_run", tmp_path / "here")
    assert (sweep / "0_run" / "episodes").is_dir() and len(server.chat_requests) == 4
    before = tables(tmp_path / "here", monkeypatch)
    assert main([str(sweep), str(tmp_path / "share.tar.gz")]) == 0
    with tarfile.open(tmp_path / "share.tar.gz") as tar:
        assert not [n for n in tar.getnames() if "episodes" in Path(n).parts]
        tar.extractall(tmp_path / "elsewhere", filter="data")
    assert tables(tmp_path / "elsewhere", monkeypatch) == before

    unpacked = tmp_path / "elsewhere" / "sweep"
    with FakeLLMServer() as silent:
        cfg = compose(tools_run(silent, tmp_path / "replay", "model.replay=true",
                                f"model.cache_dir={unpacked / '0_run' / 'llm' / 'cache'}"))
        run_job(cfg, tmp_path / "replay" / "run", tmp_path / "replay")
        assert silent.requests == []
    recorded = read_results(unpacked / "0_run" / "results.parquet")[ROW]
    replayed = read_results(tmp_path / "replay" / "run" / "results.parquet")[ROW]
    assert replayed.equals(recorded)
