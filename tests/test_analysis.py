"""multirun_analysis on small synthetic run directories: loading, Tables I-III, Fig. 3, and
what the analysis takes from clo."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from clo.job.records import read_results
from clo.config import CONF_DIR
from clo.sim.registry import TASKS

from multirun_analysis import analyze, load_runs
from multirun_analysis import catalog
from multirun_analysis.__main__ import main

from analysis_sweeps import (IT, FE, ABLATION_N, SOURCE_N, ci, make_run, read_md, source_gens, write_results)


# ------------------------------------------------------------------ loading
def test_load_runs_skips_and_joins(source_sweep: Path) -> None:
    df, skipped = load_runs([source_sweep])
    assert sorted(df["task"].unique()) == ["OpenDrawer", "TurnOffSinkFaucet"]
    assert len(df) == 2 * 3 * (10 + 10 + 30)
    assert set(df["task_role"]) == {"source"}
    assert df["run_dir"].nunique() == 2
    assert df.loc[df["task"] == "OpenDrawer", "selected_generation"].iloc[0] == 3
    reasons = {Path(s.path).name: s.reason for s in skipped}
    assert reasons == {"3": "status running", "10": "results.parquet missing"}
    # selected rows = generation 3 for OpenDrawer, test successes 17
    sel = df[(df["task"] == "OpenDrawer") & df["selected"] & (df["split"] == "test")]
    assert int(sel["success"].sum()) == 17 and len(sel) == 30


def test_flags_derived_from_run_json_when_missing(tmp_path: Path) -> None:
    run = make_run(tmp_path / "r", task="OpenDrawer", selected=2, n=SOURCE_N,
                   successes=source_gens([1, 2], [1, 2], [4, 11]))
    df = read_results(run / "results.parquet").drop(columns=["selected",
                                                            "first_executable"])
    write_results(run / "results.parquet", df)
    tidy, _ = load_runs([tmp_path])
    test = tidy[tidy["split"] == "test"]
    assert int(test.loc[test["selected"], "success"].sum()) == 11
    assert int(test.loc[test["first_executable"], "success"].sum()) == 4


def test_unreadable_results_are_skipped(tmp_path: Path) -> None:
    run = make_run(tmp_path / "bad", task="OpenDrawer", selected=1, n=SOURCE_N,
                   successes=source_gens([1], [1], [1]))
    (run / "results.parquet").write_bytes(b"not a parquet file")
    df, skipped = load_runs([tmp_path])
    assert df.empty
    assert len(skipped) == 1 and skipped[0].reason.startswith("results.parquet unreadable")


def test_real_parquet_roundtrip(tmp_path: Path) -> None:
    make_run(tmp_path / "p", task="OpenDrawer", selected=1, n=SOURCE_N,
             successes=source_gens([1], [1], [7]))
    df, skipped = load_runs([tmp_path])
    assert not skipped
    assert int(df.loc[(df["split"] == "test") & df["selected"], "success"].sum()) == 7


# ------------------------------------------------------------------ CLI, Table I, Fig. 3
def test_cli_source_table1_and_fig3(source_sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(source_sweep)]) == 0
    captured = capsys.readouterr()
    assert "skipped 2 runs: " in captured.err
    assert f"{source_sweep / '3'} (status running)" in captured.err
    assert f"{source_sweep / '10'} (results.parquet missing)" in captured.err
    out = source_sweep / "analysis"
    assert str(out / "table1_source.md") in captured.out
    assert "table2_ablation: no data" in captured.out
    assert "table3_transfer: no data" in captured.out

    rows = read_md(out / "table1_source.md")
    assert rows[0] == ["Method", "TurnOffSinkFaucet", "OpenDrawer", "Mean"]
    by_label = {r[0]: r[1:] for r in rows[1:]}
    assert by_label[IT] == [f"70.0 (21/30) {ci(21, 30)}", "56.7 (17/30) [39, 73]", f"63.3 {ci(38, 60)}"]
    assert by_label[FE] == [f"10.0 (3/30) {ci(3, 30)}", f"16.7 (5/30) {ci(5, 30)}", f"13.3 {ci(8, 60)}"]
    # paper rows restricted to the task columns present
    assert by_label["Iterative software (reported)"] == [f"56.7 (17/30) {ci(17, 30)}",
                                                         f"70.0 (21/30) {ci(21, 30)}", f"63.3 {ci(38, 60)}"]
    assert by_label["BC-Transformer-10 (reported)"][1] == f"6.7 (2/30) {ci(2, 30)}"

    csv = pd.read_csv(out / "table1_source.csv").set_index("method")
    it = csv.loc[IT]
    assert (it["OpenDrawer_successes"], it["OpenDrawer_n"]) == (17, 30)
    assert it["TurnOffSinkFaucet_successes"] == 21
    assert it["mean_pct"] == pytest.approx((17 / 30 + 21 / 30) / 2 * 100, abs=1e-3)
    assert csv.loc[FE, "OpenDrawer_successes"] == 5

    tex = (out / "table1_source.tex").read_text()
    for rule in (r"\toprule", r"\midrule", r"\bottomrule"):
        assert rule in tex
    assert "56.7~(17/30)" in tex

    for ext in ("png", "pdf"):
        p = out / f"fig3_train_validation.{ext}"
        assert p.is_file() and p.stat().st_size > 1000
    assert (out / "fig3_train_validation.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "fig3_train_validation.pdf").read_bytes()[:4] == b"%PDF"
    fig = pd.read_csv(out / "fig3_train_validation.csv")
    drawer_val = fig[(fig["task"] == "OpenDrawer") & (fig["split"] == "val")]
    assert drawer_val.sort_values("generation")["successes"].tolist() == [1, 4, 6]
    faucet_train = fig[(fig["task"] == "TurnOffSinkFaucet") & (fig["split"] == "train")]
    assert faucet_train.sort_values("generation")["pct"].tolist() == [30.0, 90.0, 90.0]


def test_no_reported_and_out_dir(source_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "elsewhere"
    written = analyze([source_sweep], out, reported=False, warn=None)
    assert written["table1_source.md"] == out / "table1_source.md"
    assert all(p.parent == out and p.is_file() for p in written.values())
    labels = [r[0] for r in read_md(out / "table1_source.md")[1:]]
    assert labels == [IT, FE]


def test_replicates_are_pooled_in_table1(source_sweep: Path, tmp_path: Path) -> None:
    make_run(source_sweep / "4", task="OpenDrawer", selected=1, replicate=1, n=SOURCE_N,
             successes=source_gens([1], [1], [8]))
    analyze([source_sweep], tmp_path / "o", warn=None)
    csv = pd.read_csv(tmp_path / "o" / "table1_source.csv").set_index("method")
    assert csv.loc[IT, "OpenDrawer_successes"] == 17 + 8
    assert csv.loc[IT, "OpenDrawer_n"] == 60


def test_online_row(source_sweep: Path, tmp_path: Path) -> None:
    make_run(source_sweep / "5", task="OpenDrawer", method="online", selected=1, n=SOURCE_N,
             successes={("test", 1): 12})
    analyze([source_sweep], tmp_path / "o", warn=None)
    by_label = {r[0]: r[1:] for r in read_md(tmp_path / "o" / "table1_source.md")[1:]}
    assert by_label["Online (synth)"] == ["", f"40.0 (12/30) {ci(12, 30)}", f"40.0 {ci(12, 30)}"]
    csv = pd.read_csv(tmp_path / "o" / "table1_source.csv").set_index("method")
    assert csv.loc["Online (synth)", "llm_calls_per_episode"] == pytest.approx(2.0)


def test_nothing_usable_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    make_run(tmp_path / "s" / "0", task="OpenDrawer", selected=1, status="failed", n=SOURCE_N,
             successes=source_gens([1], [1], [1]))
    assert main([str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert "skipped 1 run: " in err and "(status failed)" in err
    assert "error: no usable runs" in err
    assert not (tmp_path / "s" / "analysis").exists()


# ------------------------------------------------------------------ Table II
def test_table2_ablation(ablation_sweep: Path, source_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    analyze([source_sweep, ablation_sweep], out, warn=None)
    rows = read_md(out / "table2_ablation.md")
    assert rows[0] == ["Observation", "RGB", "3D", "GT-Geom", "Contact", "OpenDrawer",
                       "TurnOnMicrowave", "Mean (%)", "\u0394 Full (pp)"]
    ck = "\u2713"
    assert rows[1][:8] == ["RGB only", ck, "", "", "", f"4/10 {ci(4, 10)}", f"1/10 {ci(1, 10)}",
                           f"25.0 {ci(5, 20)}"]
    assert rows[1][8].startswith("-25.0 [")   # its paired bootstrap interval follows
    assert rows[2][:8] == ["Without GT-Geom", ck, ck, "", ck, f"8/10 {ci(8, 10)}", f"0/10 {ci(0, 10)}",
                           f"40.0 {ci(8, 20)}"]
    assert rows[2][8].startswith("-10.0 [")
    assert rows[3] == ["Full", ck, ck, ck, ck, f"9/10 {ci(9, 10)}", f"1/10 {ci(1, 10)}", f"50.0 {ci(10, 20)}",
                       "0.0"]
    csv = pd.read_csv(out / "table2_ablation.csv").set_index("obs")
    assert csv.loc["no_geom", "delta_full_pp"] == pytest.approx(-10.0)
    assert csv.loc["rgb_only", "OpenDrawer_successes"] == 4
    assert bool(csv.loc["no_geom", "gt_geom"]) is False
    # Table I still uses only the table1_source experiment when both sweeps are given
    t1 = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert t1.loc[IT, "OpenDrawer_successes"] == 17
    assert "TurnOnMicrowave_successes" not in t1.columns
    assert r"$\checkmark$" in (out / "table2_ablation.tex").read_text()


def test_target_runs_without_refs_stay_out_of_tables_1_and_2_and_delta_uses_common_tasks(
        ablation_sweep: Path, tmp_path: Path) -> None:
    make_run(ablation_sweep / "90", task="CloseDrawer", role="target", experiment="table2_ablation",
             selected=1, n=ABLATION_N, successes=source_gens([1], [1], [7]))
    # a condition that ran one task only: its delta compares that task alone
    make_run(ablation_sweep / "91", task="OpenDrawer", obs="no_3d", experiment="table2_ablation",
             selected=1, n=ABLATION_N, successes=source_gens([1], [1], [5]))
    out = tmp_path / "o"
    analyze([ablation_sweep], out, warn=None)
    t2 = pd.read_csv(out / "table2_ablation.csv").set_index("obs")
    assert "CloseDrawer_successes" not in t2.columns
    assert t2.loc["no_3d", "mean_pct"] == pytest.approx(50.0)
    assert t2.loc["no_3d", "delta_full_pp"] == pytest.approx(-40.0)      # 5/10 vs Full's 9/10
    assert t2.loc["rgb_only", "delta_full_pp"] == pytest.approx(-25.0)   # both tasks: difference of means
    t1 = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert "CloseDrawer_successes" not in t1.columns


# ------------------------------------------------------------------ Table III
def test_table3_transfer(transfer_sweep: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    analyze([transfer_sweep], out, warn=None)
    # the sweep's ref=none runs are Table III's first column, not a Table I of target tasks
    assert not (out / "table1_source.md").exists() and not (out / "fig3_train_validation.csv").exists()
    rows = read_md(out / "table3_transfer.md")
    assert rows[0] == ["Transfer", "Target task", "No reference", "Best4"]
    by_task = {r[1] or r[0]: r for r in rows[1:]}
    # none's replicates are identical (7/10 each): no std is printed, a note says why
    assert by_task["CloseDrawer"] == ["Near", "CloseDrawer", f"70.0 \u00b1 n/a (21/30) {ci(21, 30)}",
                                      f"50.0 \u00b1 50.0 (15/30) {ci(15, 30)}"]
    # sample std (ddof=1) of 20, 60, 40 is 20.0 (ddof=0 would give 16.3)
    assert by_task["OpenMicrowave"] == ["Intermediate", "OpenMicrowave", f"30.0 \u00b1 n/a (3/10) {ci(3, 10)}",
                                        f"40.0 \u00b1 20.0 (12/30) {ci(12, 30)}"]
    # Overall: per-replicate macro averages over the cells both columns ran: replicate 0 has both
    # tasks, replicates 1 and 2 only CloseDrawer (none lacks OpenMicrowave there).
    # best4: (100 + 20) / 2 = 60, 0, 50 -> 36.7 +- 32.1; none: 50, 70, 70 -> 63.3 +- 11.5.
    mean_row = by_task["Mean (2 tasks, 3 runs; cells every column ran)"]
    assert mean_row[3] == f"36.7 \u00b1 32.1 (17/40) {ci(17, 40)}"
    assert mean_row[2] == f"63.3 \u00b1 11.5 (24/40) {ci(24, 40)}"

    csv = pd.read_csv(out / "table3_transfer.csv").set_index("task")
    assert csv.loc["Mean", "best4_std_pct"] == pytest.approx(32.146, abs=1e-3)
    assert csv.loc["OpenMicrowave", "best4_std_pct"] == pytest.approx(20.0)
    assert math.isnan(csv.loc["OpenMicrowave", "none_std_pct"])
    assert csv.loc["CloseDrawer", "best4_replicates"] == 3
    reps = pd.read_csv(out / "table3_transfer_replicates.csv")
    overall = reps[(reps["task"] == "Mean") & (reps["ref"] == "best4")].sort_values("replicate")
    assert overall["pct"].tolist() == pytest.approx([60.0, 0.0, 50.0])
    tex = (out / "table3_transfer.tex").read_text()
    assert r"\bottomrule" in tex and r"$\pm$" in tex


# ------------------------------------------------------------------ what the analysis takes from clo
def test_paper_lists_name_clo_tasks_and_obs_options() -> None:
    """catalog's paper lists only order, label and group the tables; roles and obs groups are clo's."""
    roles = {t.name: t.role for t in TASKS.values()}
    assert set(catalog.SOURCE_TASKS) == {t for t, r in roles.items() if r == "source"}
    assert set(catalog.TARGET_TASKS) == {t for t, r in roles.items() if r == "target"}
    assert set(catalog.OBS_ORDER) == set(catalog.OBS_LABELS) == set(catalog.OBS_CHECKS)  # clo's obs options
    experiments = {p.stem for p in (CONF_DIR / "experiment").glob("*.yaml")}
    assert set(catalog.TABLE_EXPERIMENTS.values()) <= experiments  # clo's experiment= presets


def test_role_from_the_registry_when_run_json_lacks_it(tmp_path: Path) -> None:
    for task in ("TurnOnMicrowave", "CloseDrawer", "StartCoffeeMachine", "NotATask"):
        run = make_run(tmp_path / task, task=task, selected=1, n=SOURCE_N, successes=source_gens([1], [1], [1]))
        meta = json.loads((run / "run.json").read_text())
        del meta["task_role"]
        (run / "run.json").write_text(json.dumps(meta))
    df, _ = load_runs([tmp_path])
    roles = df.groupby("task")["task_role"].first().to_dict()
    assert roles == {"TurnOnMicrowave": "source", "CloseDrawer": "target", "StartCoffeeMachine": "target",
                     "NotATask": "target"}


def test_analysis_does_not_load_the_simulator() -> None:
    code = ("import sys, multirun_analysis, multirun_analysis.figures; "
            "print(sorted(m for m in ('robosuite', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
