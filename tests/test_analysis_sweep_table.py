"""Every sweep gets its own table (sweep_table.md/.csv/.tex and a figure): Test success by every key
that varied across the runs, with Wilson intervals and paired differences against each factor's
baseline; Fig. 3's bands; the success-against-cost figure. Synthetic run directories
(tests/analysis_sweeps.py) as a Hydra sweep writes them."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from analysis_sweeps import (
    README_SWEEP, SOURCE_N, as_hydra_job, ci, make_readme_sweep, make_run, read_md, source_gens, with_llm_usage,
)
from multirun_analysis import analyze
from multirun_analysis.__main__ import main
from multirun_analysis.stats import fmt_interval, paired_bootstrap, wilson
from test_report_html import parse

TEST_N = 10


@pytest.fixture
def readme_sweep(tmp_path: Path) -> Path:
    return make_readme_sweep(tmp_path)


def table(path: Path) -> tuple[list[str], list[list[str]]]:
    rows = read_md(path)
    return rows[0], rows[1:]


def cell(s: int, n: int) -> str:
    return f"{100 * s / n:.1f} ({s}/{n}) {ci(s, n)}"


def first_k_difference(a: int, b: int, n: int = TEST_N) -> str:
    """Δ of two cells that ran the same n cases, the first a (b) of which succeeded, as printed."""
    pairs = pd.DataFrame({"task": "T", "a": [i < a for i in range(n)], "b": [i < b for i in range(n)]})
    d = paired_bootstrap(pairs)
    return f"{d.diff:+.1f} {fmt_interval(d.lo, d.hi)}"


def test_the_readme_sweep_gets_all_six_cells_with_differences_to_each_baseline(readme_sweep: Path) -> None:
    out = readme_sweep / "analysis"
    assert main([str(readme_sweep)]) == 0
    header, rows = table(out / "sweep_table.md")
    assert header == ["obs", "ref", "Runs", "Test success (%)", "\u0394 obs vs full (pp)", "\u0394 ref vs none (pp)"]
    # baselines first: obs=full, ref=none
    assert [r[:2] for r in rows] == [["full", "none"], ["full", "initial4"], ["full", "best4"],
                                     ["rgb_only", "none"], ["rgb_only", "initial4"], ["rgb_only", "best4"]]
    by = {(r[0], r[1]): r for r in rows}
    for obs, refs in README_SWEEP.items():
        for ref, k in refs.items():
            assert by[(obs, ref)][2:4] == ["1", cell(k, TEST_N)]
            full, none = README_SWEEP["full"][ref], refs["none"]
            assert by[(obs, ref)][4] == ("baseline" if obs == "full" else first_k_difference(k, full))
            assert by[(obs, ref)][5] == ("baseline" if ref == "none" else first_k_difference(k, none))
    csv = pd.read_csv(out / "sweep_table.csv").set_index(["obs", "ref"])
    best = csv.loc[("full", "best4")]
    assert (best["test_successes"], best["test_n"], best["runs"]) == (9, 10, 1)
    assert (best["test_ci_lo"], best["test_ci_hi"]) == pytest.approx(wilson(9, 10))
    assert best["delta_ref_pp"] == pytest.approx(50.0) and best["delta_ref_units"] == TEST_N
    assert best["delta_ref_vs"] == "none" and pd.isna(best["delta_obs_pp"])
    note = (out / "sweep_table.md").read_text()
    assert "6 runs; varied: obs (full, rgb_only), ref (none, initial4, best4)" in note
    assert "the same in every run: task=OpenDrawer, model=synth, method=iterative" in note
    assert "\\begin{tabular}" in (out / "sweep_table.tex").read_text()
    assert (out / "sweep_table.png").stat().st_size > 1000 and (out / "sweep_table.pdf").is_file()
    cells = pd.read_csv(out / "cells.csv").set_index(["table", "row", "column"])
    run_id = json.loads((readme_sweep / "5_OpenDrawer_full_best4_r0" / "run.json").read_text())["run_id"]
    assert cells.loc[("sweep_table", "obs=full, ref=best4", "Test success (%)"), "run_ids"] == run_id
    assert cells.loc[("sweep_table", "obs=full, ref=best4", "\u0394 ref vs none (pp)"), "runs"] == 2


def test_replicates_pool_no_code_runs_count_zero_and_failed_runs_are_left_out(readme_sweep: Path) -> None:
    # a second replicate of rgb_only/none whose agent wrote no executable policy: 0 on each Test case
    make_run(readme_sweep / "6_nocode_r1", task="OpenDrawer", obs="rgb_only", ref="none", replicate=1,
             experiment="default", selected=None, first_exec=None, n={"train": 3, "test": TEST_N},
             successes={("train", 1): 0, ("test", 1): 0})
    as_hydra_job(readme_sweep / "6_nocode_r1", ["obs=rgb_only", "ref=none", "replicate=1"])
    # a failed run (infrastructure) of full/none: listed as not counted, in no cell
    make_run(readme_sweep / "7_failed", task="OpenDrawer", obs="full", ref="none", status="failed",
             experiment="default", selected=2, n={"test": TEST_N}, successes={("test", 2): 10})
    out = readme_sweep / "analysis"
    analyze([readme_sweep], out, warn=None)
    header, rows = table(out / "sweep_table.md")
    assert header[:2] == ["obs", "ref"]                       # replicate is pooled, not a factor
    by = {(r[0], r[1]): r for r in rows}
    assert by[("rgb_only", "none")][2:4] == ["2", cell(2, 2 * TEST_N)]
    assert by[("full", "none")][2:4] == ["1", cell(README_SWEEP["full"]["none"], TEST_N)]
    # rgb_only/best4 - rgb_only/none pairs over the units both ran: replicate 0 only
    assert by[("rgb_only", "best4")][5] == first_k_difference(6, 2)
    assert "7_failed" in (out / "runs_not_counted.md").read_text()


def _budget_run(root: Path, job: int, task: str, generations: int, k: int, replicate: int = 0) -> Path:
    run = make_run(root / f"{job}", task=task, replicate=replicate, experiment="default", selected=1,
                   n={"train": 2, "test": TEST_N}, successes={("train", 1): 1, ("test", 1): k})
    overrides = [f"task={task.lower()}", f"budget.generations={generations}", "hydra.launcher.n_jobs=2",
                 "runtime.workers=2", f"+smoke_job=cell_r{replicate}"]
    return as_hydra_job(run, overrides, {"budget": {"name": "quick", "generations": generations},
                                        "split": {"name": "quick"}, "seed": 0, "replicate": replicate})


def test_any_overridden_key_is_a_factor_valued_from_the_config(tmp_path: Path) -> None:
    """budget.generations=3,10,1 task=a,b: both are factors (numbers in numeric order, the first level
    the baseline); launcher and runtime keys and a key the replicate implies are not; no Δ for tasks."""
    sweep = tmp_path / "s"
    job = 0
    for task in ("OpenDrawer", "TurnOnMicrowave"):
        for gens, k in ((3, 5), (10, 8), (1, 2)):
            _budget_run(sweep, job, task, gens, k)
            job += 1
    _budget_run(sweep, job, "OpenDrawer", 10, 6, replicate=1)
    out = tmp_path / "o"
    analyze([sweep], out, warn=None)
    header, rows = table(out / "sweep_table.md")
    assert header == ["task", "budget.generations", "Runs", "Test success (%)",
                      "\u0394 budget.generations vs 1 (pp)"]
    assert [r[:2] for r in rows] == [[t, g] for t in ("OpenDrawer", "TurnOnMicrowave") for g in ("1", "3", "10")]
    by = {(r[0], r[1]): r for r in rows}
    assert by[("OpenDrawer", "10")][2:4] == ["2", cell(14, 2 * TEST_N)]
    assert by[("OpenDrawer", "10")][4] == first_k_difference(8, 2)      # replicate 1 has no baseline run
    assert by[("TurnOnMicrowave", "1")][4] == "baseline"
    assert "No \u0394 for task" in (out / "sweep_table.md").read_text()


def test_a_missing_baseline_cell_and_unshared_cases_are_said(tmp_path: Path) -> None:
    sweep = tmp_path / "s"
    for job, (obs, ref, seeds) in enumerate((("full", "none", 0), ("full", "best4", 100), ("rgb_only", "best4", 100))):
        run = make_run(sweep / str(job), task="OpenDrawer", obs=obs, ref=ref, experiment="default", selected=1,
                       n={"test": TEST_N}, successes={("test", 1): 5}, seed_base=seeds)
        as_hydra_job(run, [f"obs={obs}", f"ref={ref}"])
    analyze([sweep], tmp_path / "o", warn=None)
    by = {(r[0], r[1]): r for r in table(tmp_path / "o" / "sweep_table.md")[1]}
    assert by[("rgb_only", "best4")][4:] == ["0.0 [0, 0]", "no baseline cell"]   # no rgb_only/none run
    assert by[("full", "best4")][5] == "no shared cases"                       # other seeds: other scenes


def test_runs_that_vary_nothing_get_one_row(tmp_path: Path) -> None:
    run = make_run(tmp_path / "s" / "0", task="OpenDrawer", selected=2, n=SOURCE_N,
                   successes=source_gens([1, 2], [1, 2], [3, 12]))
    shutil.copytree(run, tmp_path / "s" / "1")
    analyze([tmp_path / "s"], tmp_path / "o", warn=None)
    header, rows = table(tmp_path / "o" / "sweep_table.md")
    assert header == ["Sweep", "Runs", "Test success (%)"]
    assert rows == [["all runs", "2", cell(24, 60)]]


def test_the_html_report_shows_the_sweep_table_first(readme_sweep: Path) -> None:
    assert main([str(readme_sweep), "--html"]) == 0
    report = readme_sweep / "analysis" / "report.html"
    html = report.read_text(encoding="utf-8")
    assert html.index("Sweep: Test success by every key") < html.index("Table I:")
    assert html.index("sweep_table.png") < html.index("fig3_train_validation.png")
    rows = parse(report).tables["sweep_table"]
    assert [c[0].strip() for c in rows[0]][:4] == ["obs", "ref", "Runs", "Test success (%)"]
    success = rows[1][3]                                      # obs=full, ref=none: its one run's page
    assert success[0].strip().startswith(cell(README_SWEEP["full"]["none"], TEST_N))
    assert len(success[1]) == 1 and (report.parent / success[1][0]).is_file()
    assert len(rows[2][5][1]) == 2                            # Δ ref: both cells' runs


def test_fig3_has_the_wilson_band_of_the_pooled_rate(source_sweep: Path, tmp_path: Path) -> None:
    make_run(source_sweep / "11", task="OpenDrawer", selected=3, n=SOURCE_N, replicate=1,
             successes=source_gens([4, 5, 6], [1, 4, 6], [5, 12, 17]))
    analyze([source_sweep], tmp_path / "o", warn=None)
    fig = pd.read_csv(tmp_path / "o" / "fig3_train_validation.csv")
    g1 = fig[(fig.task == "OpenDrawer") & (fig.split == "train") & (fig.generation == 1)].iloc[0]
    assert (g1["successes"], g1["n"], g1["runs"]) == (6, 20, 2)
    assert (g1["ci_lo"], g1["ci_hi"]) == pytest.approx(wilson(6, 20), abs=1e-3)


def test_success_against_cost_per_generation_and_model(tmp_path: Path) -> None:
    sweep = tmp_path / "s"
    usage = {"openai/a": {1: (1000, 200, 0.01), 2: (3000, 500, 0.03)}, "openai/b": {1: (400, 100, 0.002)}}
    for job, (model, per_gen) in enumerate(usage.items()):
        gens = len(per_gen)
        with_llm_usage(make_run(sweep / str(job), task="OpenDrawer", selected=gens, n=SOURCE_N,
                                successes=source_gens([1, 6][:gens], [2, 7][:gens], [3, 9][:gens])), model, per_gen)
    written = analyze([sweep], tmp_path / "o", warn=None)
    assert {"fig_success_cost.png", "fig_success_cost.pdf"} <= set(written)
    got = pd.read_csv(written["fig_success_cost.csv"]).set_index(["model_label", "generation"])
    a2 = got.loc[("openai/a; tools", 2)]
    assert (a2["split"], a2["successes"], a2["n"]) == ("test", 9, 30)     # every generation was tested
    assert (a2["cum_tokens"], a2["cum_cost_usd"]) == pytest.approx((4700, 0.04))
    assert got.loc[("openai/b; tools", 1), "cum_tokens"] == 500 and len(got) == 3
    # as clo runs by default: only the selected generation tested, so the curve is Validation's
    results = pd.read_parquet(sweep / "0" / "results.parquet")
    results[(results.split != "test") | results.selected].to_parquet(sweep / "0" / "results.parquet", index=False)
    written = analyze([sweep], tmp_path / "o", warn=None)
    got = pd.read_csv(written["fig_success_cost.csv"]).set_index(["model_label", "generation"])
    assert got.loc[("openai/a; tools", 2), ["split", "successes", "n"]].tolist() == ["val", 7, 10]


def test_no_cost_figure_without_llm_runs(readme_sweep: Path, tmp_path: Path) -> None:
    written = analyze([readme_sweep], tmp_path / "o", warn=None)
    assert not any(name.startswith("fig_success_cost") for name in written)


@pytest.mark.slow
def test_a_sweep_of_two_llms_against_the_local_server_gets_its_table_and_cost_figure(tmp_path: Path) -> None:
    """A real sweep (`clo -m model.model=A,B`, two generations each) whose coding agent is the local
    OpenAI-compatible test server: the sweep table has a row per model, the cost figure per generation."""
    import os
    import subprocess
    import sys

    from llm_helpers import POLICY
    from llm_server import KEY_ENV, SECRET, FakeLLMServer, reply

    sweep = tmp_path / "sweep"
    with FakeLLMServer() as server:
        def answer(body: dict) -> dict:  # model b writes longer answers: more tokens for the same policy
            notes = "# a longer answer\n" * (200 if "clo-fake-b" in str(body.get("model")) else 0)
            return reply(f"Here is the policy.\n```python\n{POLICY}{notes}```")

        server.add(*[answer] * 12)
        cmd = [sys.executable, "-m", "clo", "-m", "model=openai_compatible",
               "model.model=openai/clo-fake-a,openai/clo-fake-b", f"model.api_base={server.base_url}",
               f"model.api_key_env={KEY_ENV}", "model.client.max_retries=0", "model.params.max_tokens=256",
               "model.client.input_cost_per_token=0.000002", "model.client.output_cost_per_token=0.000008",
               "agent.tool_calling=false", "agent.max_turns=2", "task=open_drawer", "task.horizon=40",
               "split.train=1", "split.val=1", "split.test=1", "budget.generations=2", "budget.error_repairs=0",
               "export_archive=false", f"archive_root={tmp_path / 'archives'}", f"hydra.sweep.dir={sweep}",
               "runtime.progress=false"]
        done = subprocess.run(cmd, cwd=tmp_path, env=dict(os.environ, **{KEY_ENV: SECRET}), capture_output=True,
                              text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-3000:]
        calls = len(server.chat_requests)
    assert calls >= 4                                         # two sessions per run at least
    written = analyze([sweep], tmp_path / "o", warn=None)
    header, rows = table(written["sweep_table.md"])
    assert header[:3] == ["model", "Runs", "Test success (%)"]
    assert [r[0] for r in rows] == ["openai/clo-fake-a", "openai/clo-fake-b"]
    assert rows[1][3].startswith(("+", "-", "0.0")) and rows[0][3] == "baseline"
    cost = pd.read_csv(written["fig_success_cost.csv"])
    assert sorted(set(cost["model_label"])) == ["openai/clo-fake-a; tools", "openai/clo-fake-b; tools"]
    assert cost.groupby("model_label")["generation"].apply(list).tolist() == [[1, 2], [1, 2]]
    for _, line in cost.groupby("model_label"):
        assert line["cum_tokens"].is_monotonic_increasing and (line["cum_cost_usd"] > 0).all()
    assert (cost["split"] == "val").all()                     # only the selected generation ran Test
    a, b = (cost[cost["model_label"].str.contains(m)]["cum_tokens"].max() for m in ("fake-a", "fake-b"))
    assert b > a
    assert {"fig_success_cost.png", "fig_success_cost.pdf"} <= set(written)


def test_cells_at_all_or_nothing_get_their_figure(tmp_path: Path) -> None:
    """30/30 and 0/30: the Wilson bound equals the rate up to rounding, and the figure is drawn
    (a negative error bar used to stop the analysis)."""
    for i, (task, k) in enumerate((("TurnOnMicrowave", 30), ("OpenDrawer", 0))):
        make_run(tmp_path / "s" / str(i), task=task, selected=1, n=SOURCE_N,
                 successes=source_gens([10], [10], [k]))
    analyze([tmp_path / "s"], tmp_path / "o", warn=None)
    header, rows = table(tmp_path / "o" / "sweep_table.md")
    assert [r[-1] for r in rows] == [cell(30, 30), cell(0, 30)] or [r[-1] for r in rows] == [cell(0, 30), cell(30, 30)]
    assert (tmp_path / "o" / "sweep_table.png").stat().st_size > 0
