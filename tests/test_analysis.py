"""multirun_analysis on small synthetic run directories (run.json + results.parquet)."""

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

import multirun_analysis
from multirun_analysis import analyze, count_source, load_runs
from multirun_analysis import catalog
from multirun_analysis.__main__ import main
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
    case_prefix: str = "",
) -> Path:
    """``successes[(split, generation)]`` = how many of the split's ``n[split]`` cases succeed
    (cases ``{case_prefix}{split}-{i:02d}``; the first k succeed)."""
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
                "generation": gen, "split": split, "case_id": f"{case_prefix}{split}-{i:02d}", "seed": i,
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


# ------------------------------------------------------------------ branch counts
POLICY = '''\
S = "if x: pass"
T = """
if inside_a_docstring:
    pass
"""


def act(x):
    if x > 1:
        y = 1
    elif x > 0:
        y = 2
    elif x < -5:
        y = 3
    else:
        if x == -1:
            y = 4
        else:
            y = 5
    z = 1 if x else 2
    w = [i for i in range(3) if i]
    # if in a comment
    return y, z, w
'''
HELPER = "def f(a):\n    if a:\n        if not a:\n            return 1\n    return 0\n"
TEST_FILE = "def test_x():\n    if True:\n        pass\n    if False:\n        pass\n"


def test_count_source() -> None:
    c = count_source(POLICY)
    assert (c.ifs, c.elifs, c.total) == (2, 2, 4)
    assert count_source(HELPER).total == 2


def make_archive(root: Path) -> Path:
    (root / "manifest.json").parent.mkdir(parents=True, exist_ok=True)
    (root / "manifest.json").write_text(json.dumps({"tasks": ["OpenDrawer", "TurnOnMicrowave"]}))
    drawer = root / "OpenDrawer" / "policy"
    (drawer / "helpers").mkdir(parents=True)
    (drawer / "tests").mkdir()
    (drawer / "policy.py").write_text(POLICY)
    (drawer / "helpers" / "util.py").write_text(HELPER)
    (drawer / "test_policy.py").write_text(TEST_FILE)
    (drawer / "policy_test.py").write_text(TEST_FILE)
    (drawer / "tests" / "helper.py").write_text(TEST_FILE)
    (drawer / "notes.txt").write_text("if x: pass\n")
    micro = root / "TurnOnMicrowave" / "policy"
    micro.mkdir(parents=True)
    (micro / "policy.py").write_text("def g(a):\n    if a:\n        return 1\n"
                                     "    elif not a:\n        return 2\n")
    return root


def test_branch_counts_cli(source_sweep: Path, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    archive = make_archive(tmp_path / "archives" / "best4")
    out = tmp_path / "o"
    assert main([str(source_sweep), "--out", str(out), "--archive", str(archive)]) == 0
    csv = pd.read_csv(out / "branch_counts.csv").set_index("implementation")
    assert csv.loc["OpenDrawer", "files"] == 2
    assert (csv.loc["OpenDrawer", "if"], csv.loc["OpenDrawer", "elif"]) == (4, 2)
    assert csv.loc["OpenDrawer", "if_elif"] == 6
    assert csv.loc["TurnOnMicrowave", "if_elif"] == 2
    assert csv.loc["Total", "if_elif"] == 8
    assert set(csv["archive"]) == {"best4"}
    md = read_md(out / "branch_counts.md")
    assert ["best4", "Total", "3", "5", "3", "8"] in md
    assert r"\toprule" in (out / "branch_counts.tex").read_text()
    assert str(out / "branch_counts.csv") in capsys.readouterr().out


def test_a_sweeps_archives_are_found_per_writer_and_replicate(tmp_path: Path) -> None:
    """Without --archive, the archives inside a sweep directory are counted wherever the writer
    and replicate put them (archives/<writer>/r<replicate>/<kind>/), each labelled by its path
    below the folder the archives share."""
    from multirun_analysis.branches import branch_table
    from multirun_analysis.report import found_archives

    versions = [tmp_path / "archives" / "synth" / f"r{r}" for r in (0, 1)]
    for version in versions:
        for kind in ("initial4", "best4"):
            make_archive(version / kind)
            (version / kind / "manifest.json").write_text('{"tasks": {}}')
    (tmp_path / "0_OpenDrawer_full_none_r0" / "generations").mkdir(parents=True)  # a run: no archive
    found = found_archives([tmp_path])
    assert found == [v / k for k in ("initial4", "best4") for v in versions]
    labels = set(branch_table(found).data["archive"])
    assert labels == {f"r{r}/{k}" for r in (0, 1) for k in ("initial4", "best4")}


def test_package_exports() -> None:
    assert callable(multirun_analysis.analyze) and callable(multirun_analysis.load_runs)


def test_run_without_flagged_rows_counts_zero(source_sweep: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    # never executable: no generation selected or first-executable, 30 Test cases all fail
    make_run(source_sweep / "6", task="OpenDrawer", selected=None, first_exec=None,
             replicate=2, n=SOURCE_N, successes=source_gens([0, 0], [0, 0], [4, 4]))
    out = tmp_path / "o"
    assert main([str(source_sweep), "--out", str(out), "--no-reported"]) == 0
    assert "no Test rows with selected; counted as 0/30" in capsys.readouterr().out
    csv = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert csv.loc[IT, "OpenDrawer_successes"] == 17
    assert csv.loc[IT, "OpenDrawer_n"] == 60
    assert csv.loc[FE, "OpenDrawer_n"] == 60


def test_llm_usage_counts_each_generation_once(source_sweep: Path, tmp_path: Path) -> None:
    run = source_sweep / "0"
    df = read_results(run / "results.parquet")
    # an LLM agent's session totals are repeated on every Train/Validation row of its generation
    per_gen = {1: (3, 100, 0.5), 2: (5, 200, 1.0), 3: (7, 300, 1.5)}
    for col, k in (("llm_calls", 0), ("prompt_tokens", 1), ("cost_usd", 2)):
        df[col] = [per_gen[g][k] if s in ("train", "val") else 0 for g, s in zip(df.generation, df.split)]
    write_results(run / "results.parquet", df)
    out = tmp_path / "o"
    analyze([source_sweep], out, warn=None)
    usage = pd.read_csv(out / "llm_usage.csv").set_index("task")
    task = df.task.iloc[0]
    assert usage.loc[task, "llm_calls"] == 15 and usage.loc[task, "prompt_tokens"] == 600
    assert usage.loc[task, "cost_usd"] == pytest.approx(3.0) and usage.loc[task, "runs"] == 1


# ------------------------------------------------------------------ no executable policy, runs not counted
def make_nocode_run(run_dir: Path, *, task: str, n: dict[str, int], **kw) -> Path:
    """The layout clo writes when no generation became executable (outcome no_executable_policy):
    failed Train rows, and every Test case as a failed generation-0 row, nothing selected."""
    make_run(run_dir, task=task, n=n, selected=None, first_exec=None,
             successes={("train", 1): 0, ("test", 0): 0}, **kw)
    meta = json.loads((run_dir / "run.json").read_text())
    meta.update(outcome="no_executable_policy", generations=1)
    (run_dir / "run.json").write_text(json.dumps(meta))
    df = pd.read_parquet(run_dir / "results.parquet")
    test = df["split"] == "test"
    df.loc[test, "error_kind"] = "no_executable_policy"
    df.loc[test, "error"] = "[no_executable_policy] no generation produced an executable policy"
    write_results(run_dir / "results.parquet", df)
    return run_dir


def test_no_code_runs_count_zero_in_tables_2_and_3(ablation_sweep: Path, transfer_sweep: Path,
                                                   tmp_path: Path) -> None:
    make_nocode_run(ablation_sweep / "80", task="OpenDrawer", obs="no_contact", experiment="table2_ablation",
                    n=ABLATION_N)
    make_nocode_run(ablation_sweep / "81", task="OpenDrawer", obs="full", experiment="table2_ablation",
                    replicate=1, n=ABLATION_N)
    make_nocode_run(transfer_sweep / "80", task="CloseDrawer", ref="best4", replicate=3, role="target",
                    experiment="table3_transfer", n={"train": 5, "test": 10})
    out = tmp_path / "o"
    analyze([ablation_sweep, transfer_sweep], out, warn=None)
    t2 = pd.read_csv(out / "table2_ablation.csv").set_index("obs")
    assert (t2.loc["no_contact", "OpenDrawer_successes"], t2.loc["no_contact", "OpenDrawer_n"]) == (0, 10)
    assert (t2.loc["full", "OpenDrawer_successes"], t2.loc["full", "OpenDrawer_n"]) == (9, 20)
    rows = {r[1]: r for r in read_md(out / "table3_transfer.md")[1:] if r[1]}
    assert rows["CloseDrawer"][3] == f"37.5 \u00b1 47.9 (15/40) {ci(15, 40)}"      # replicates 100, 0, 50 and 0 (no code)
    runs = pd.read_csv(out / "runs.csv").set_index("run_dir")
    assert runs.loc[str(ablation_sweep / "80"), "outcome"] == "no_executable_policy"
    assert runs.loc[str(ablation_sweep / "80"), "test_n"] == 10
    fig = pd.read_csv(out / "fig3_train_validation.csv")   # Train rows of the no-code run are drawn too
    assert not fig.empty
    assert read_md(out / "runs_not_counted.md")[1][0] == "none"


def test_runs_not_counted_table(source_sweep: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a job Hydra started whose run never began (e.g. a missing API key): .hydra/ but no run.json
    job = source_sweep / "7"
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(
        "task:\n  name: TurnOnMicrowave\nobs:\n  option: full\nref:\n  name: none\nmodel:\n  name: openai\n")
    # a run that failed before this fix because its agent wrote no executable code
    make_run(source_sweep / "8", task="OpenDrawer", selected=None, status="failed", n=SOURCE_N,
             successes=source_gens([0], [0], [0]))
    meta = json.loads((source_sweep / "8" / "run.json").read_text())
    meta["error"] = "RuntimeError: no generation produced an executable policy; see generations/*/x.json"
    (source_sweep / "8" / "run.json").write_text(json.dumps(meta))
    assert main([str(source_sweep), "--no-reported"]) == 0
    printed = capsys.readouterr().out
    out = source_sweep / "analysis"
    rows = {r[0]: r[1:] for r in read_md(out / "runs_not_counted.md")[1:]}
    assert set(rows) == {str(source_sweep / d) for d in ("3", "7", "8", "10")}
    no_pid = "status running and run.json has no process id: interrupted, or still running"
    assert rows[str(source_sweep / "3")][4:] == ["synth", "running", no_pid]
    # the agent a Hydra config without an agent node implies: an LLM model= runs the tools scaffold
    assert rows[str(source_sweep / "7")][:6] == ["TurnOnMicrowave", "full", "none", "openai", "tools", "not started"]
    assert rows[str(source_sweep / "8")][5] == "failed"
    assert "rerun the same command in this directory" in rows[str(source_sweep / "8")][6]
    assert rows[str(source_sweep / "10")][4:] == ["synth", "done", "results.parquet missing"]
    assert "4 of 6 run directories not counted" in (out / "runs_not_counted.md").read_text()
    assert str(source_sweep / "7") in printed and "Runs not counted" in printed
    csv = pd.read_csv(out / "runs_not_counted.csv")
    assert list(csv.columns) == ["run_dir", "task", "obs", "ref", "model", "agent", "method", "experiment",
                                 "status", "reason"] and len(csv) == 4
    # Table I is unchanged by them
    t1 = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert t1.loc[IT, "OpenDrawer_successes"] == 17
    assert t1.loc[IT, "OpenDrawer_n"] == 30


def test_runs_not_counted_says_none(ablation_sweep: Path, tmp_path: Path) -> None:
    analyze([ablation_sweep], tmp_path / "o", warn=None)
    md = (tmp_path / "o" / "runs_not_counted.md").read_text()
    assert read_md(tmp_path / "o" / "runs_not_counted.md")[1][0] == "none"
    assert "none: all 6 run directories found were counted." in md
    csv = pd.read_csv(tmp_path / "o" / "runs_not_counted.csv")
    assert csv.empty and "reason" in csv.columns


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
