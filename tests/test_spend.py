"""Spend control and provenance: the sweep ledger (``budget.sweep_cost_usd``) shared by parallel
jobs, the provider's resolved model and fingerprint in calls.jsonl, package versions in run.json,
and config digests that sweep-level keys leave alone. Against the local OpenAI-compatible server
(tests/llm_server.py); the whole-sweep checks are in tests/test_spend_sweep.py."""
from __future__ import annotations

import json
import multiprocessing
import subprocess
import sys

import pytest

from clo.errors import ConfigError
from clo.job.records import config_digest
from clo.llm.limits import SweepBudgetExhausted, SweepLedger
from llm_helpers import MODEL, budget, model_cfg, records
from llm_server import FINGERPRINT, FakeLLMServer, reply


def _charge_many(path: str, n: int) -> None:
    ledger = SweepLedger(path, cap=1000.0)
    for _ in range(n):
        ledger.charge(0.25, session="s")


def test_the_ledger_sums_charges_of_parallel_processes(tmp_path):
    path = str(tmp_path / "sweep" / "llm_spend.jsonl")
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_charge_many, args=(path, 50)) for _ in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    ledger = SweepLedger(path, cap=50.0)
    assert ledger.spent() == pytest.approx(4 * 50 * 0.25)  # no line lost or torn
    with pytest.raises(SweepBudgetExhausted, match=r"spent \$50.0000 of budget.sweep_cost_usd=\$50.0000") as e:
        ledger.check()
    assert e.value.fatal and e.value.kind == "sweep_budget"
    SweepLedger(path, cap=50.01).check()  # under the cap: no error


def test_a_cap_without_a_ledger_is_a_config_error():
    with pytest.raises(ConfigError, match="budget.sweep_ledger"):
        SweepLedger(None, 1.0)
    SweepLedger(None, None).charge(1.0)  # no cap: nothing is kept


def test_a_new_session_after_the_cap_is_refused_and_recorded(tmp_path, key):
    from clo.llm import LLMClient

    calls = tmp_path / "llm" / "calls.jsonl"
    ledger = tmp_path / "llm_spend.jsonl"
    cfg = model_cfg(None, input_cost_per_token=1e-6, output_cost_per_token=2e-6)
    with FakeLLMServer([reply("one"), reply("two")], served_model="clo-fake-model-2026-12-01") as server:
        cfg.api_base = server.base_url
        capped = budget(sweep_cost_usd=1e-9, sweep_ledger=str(ledger))
        client = LLMClient(cfg, capped, calls, session="01-initial")
        client.complete([{"role": "user", "content": "hi"}])
        client.complete([{"role": "user", "content": "hi again"}])  # a running session goes on
        with pytest.raises(SweepBudgetExhausted):
            LLMClient(cfg, capped, calls, session="02-improve")
        assert len(server.chat_requests) == 2
    spent = SweepLedger(str(ledger), None).spent()
    assert spent == pytest.approx(client.usage.cost_usd) and spent > 0
    answers = [r for r in records(calls) if r.get("event") == "llm_call"]
    assert [(r["response_model"], r["system_fingerprint"]) for r in answers] == \
        [("clo-fake-model-2026-12-01", FINGERPRINT)] * 2
    assert answers[0]["model"] == MODEL  # what was asked for, beside what answered
    stop = records(calls)[-1]
    assert stop["event"] == "session_stopped" and stop["session"] == "02-improve" and stop["kind"] == "sweep_budget"


def test_run_json_versions_name_every_package_without_importing_torch():
    code = ("import sys, json; from clo.job.records import package_versions; v = package_versions(); "
            "print(json.dumps(v)); assert 'torch' not in sys.modules and 'litellm' not in sys.modules")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    versions = json.loads(done.stdout)
    for name in ("clo", "litellm", "mini-swe-agent", "torch", "robomimic", "mujoco", "robosuite", "openai", "python"):
        assert name in versions
    from importlib import metadata
    assert versions["litellm"] == metadata.version("litellm")


def test_sweep_budget_and_dry_run_leave_the_config_digest_alone(compose):
    base = config_digest(compose([]))
    assert config_digest(compose(["budget.sweep_cost_usd=5", "budget.sweep_ledger=/x/l.jsonl", "dry_run=true"])) == base
    assert config_digest(compose(["budget.cost_usd=5"])) != base


def test_archive_versions_and_job_folders_use_one_writer_name(compose):
    cfg = compose(["model=openai_compatible", "model.model=openai/gpt-4.1", "agent=mini_swe_agent"])
    assert cfg.archive_dir.endswith("/openai-gpt-4.1_mini_swe_agent/r0")
    assert compose([]).archive_dir.endswith("/synth/r0")


def test_a_missing_archive_names_the_source_command_of_its_model_and_replicate(compose, tmp_path):
    from clo.archive import ArchiveMissing
    from clo.archive.build import ensure_archive

    cfg = compose(["task=close_drawer", "ref=best4", "model=openai_compatible", "model.model=openai/gpt-4.1",
                   "replicate=2", "archive_autobuild=false", f"archive_root={tmp_path}"])
    with pytest.raises(ArchiveMissing) as e:
        ensure_archive(cfg, tmp_path)
    assert f"{tmp_path}/openai-gpt-4.1_tools/r2/" in str(e.value)
    assert ("clo -m experiment=table1_source model=openai_compatible model.model=openai/gpt-4.1 agent=tools "
            "replicate=2  (or only") in str(e.value)


def test_the_plan_bounds_sessions_calls_and_usd(compose, tmp_path):
    from clo.job.plan import job_plan

    priced = ["model=openai_compatible", "budget=source", "model.client.input_cost_per_token=1e-6",
              "model.client.output_cost_per_token=4e-6", "model.client.context_window=10000",
              "model.params.max_tokens=1000"]
    plan = job_plan(compose(priced), tmp_path, set())
    # 5 generations x (3 attempts + 1 repair); a call costs at most 10000 x 1e-6 + 1000 x 4e-6 = $0.014
    assert (plan.sessions, plan.calls) == (20, 20 * 80) and plan.usd == pytest.approx(20 * min(20.0, 80 * 0.014))
    assert job_plan(compose(priced[:2]), tmp_path, set()).usd == 0.0  # the server's prices: 0
    unpriced = job_plan(compose(["model=openai", "budget=source"]), tmp_path, set())
    assert unpriced.usd == 20 * 20.0  # litellm's map: the session cap bounds it
    assert job_plan(compose([]), tmp_path, set()).sessions == 0  # synth sends nothing
