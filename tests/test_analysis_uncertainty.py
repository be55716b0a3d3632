"""Honest labels, intervals, paired differences, std n/a and cells.csv on synthetic run directories
(tests/test_analysis.py's make_run)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd
import pytest

from multirun_analysis import analyze
from multirun_analysis.catalog import SYNTH_NOTE
from multirun_analysis.stats import paired_bootstrap, wilson
from multirun_analysis.transfer import NA_NOTES, SHARED_CASES_NOTE
from test_analysis import ABLATION_N, SOURCE_N, make_run, read_md, source_gens

GPT = "openai/gpt-4.1"
GPT_TOOLS = f"{GPT}; tools"  # how labels name it under the tools scaffold (agent=tools)


def as_llm(run_dir: Path, name: str = "openai", litellm: str = GPT) -> Path:
    """Rewrite a synthetic run as one of ``model=name`` whose Hydra config names ``litellm``."""
    info = json.loads((run_dir / "run.json").read_text())
    (run_dir / "run.json").write_text(json.dumps({**info, "model": name}))
    df = pd.read_parquet(run_dir / "results.parquet").assign(model=name)
    df.to_parquet(run_dir / "results.parquet", index=False)
    (run_dir / ".hydra").mkdir(exist_ok=True)
    (run_dir / ".hydra" / "config.yaml").write_text(f"model:\n  name: {name}\n  model: {litellm}\n")
    return run_dir


def transfer_run(root: Path, job: int, task: str, ref: str, rep: int, k: int, seed_base: int = 0) -> Path:
    """A Table III run: 10 Test cases, the first k succeed in the selected generation 2."""
    return make_run(root / str(job), task=task, ref=ref, replicate=rep, role="target",
                    experiment="table3_transfer", selected=2, n={"train": 5, "test": 10},
                    successes={("train", 1): 1, ("train", 2): 2, ("test", 1): 0, ("test", 2): k},
                    seed_base=seed_base)


def labels(path: Path) -> list[str]:
    return [r[0] for r in read_md(path)[1:]]


# ------------------------------------------------------------------ labels
def test_every_measured_row_names_its_agent_and_model(tmp_path: Path) -> None:
    s = tmp_path / "s"
    make_run(s / "0", task="OpenDrawer", selected=2, n=SOURCE_N, successes=source_gens([1, 2], [1, 2], [5, 17]))
    as_llm(make_run(s / "1", task="OpenDrawer", selected=1, n=SOURCE_N, successes=source_gens([1], [1], [9])))
    as_llm(make_run(s / "2", task="OpenDrawer", method="online", selected=1, n=SOURCE_N,
                    successes={("test", 1): 12}))
    out = tmp_path / "o"
    analyze([s], out, warn=None)
    got = labels(out / "table1_source.md")
    # the iterative rows name the scaffold; online runs none, so its row names the model alone
    assert got[:5] == [f"Iterative ({GPT_TOOLS})", f"First executable ({GPT_TOOLS})", f"Online ({GPT})",
                       "Iterative (synth)", "First executable (synth)"]
    assert all(label.endswith("(reported)") for label in got[5:])
    md = (out / "table1_source.md").read_text()
    assert SYNTH_NOTE in md and "not an LLM" in SYNTH_NOTE
    csv = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert csv.loc[f"Online ({GPT})", "model"] == GPT and csv.loc["Iterative (synth)", "model"] == "synth"


def ablation(root: Path, model_runs: dict[str, tuple[int, int]], llm: bool = False) -> None:
    """OpenDrawer per obs option: selected-generation Test successes out of 10 (full, other)."""
    for job, (obs, k) in enumerate(model_runs.items()):
        run = make_run(root / str(job), task="OpenDrawer", obs=obs, experiment="table2_ablation",
                       selected=1, n=ABLATION_N, successes=source_gens([1], [1], [k]))
        if llm:
            as_llm(run)


def test_table2_names_its_one_model_in_the_caption_and_splits_rows_by_model(tmp_path: Path) -> None:
    ablation(tmp_path / "a", {"full": 9, "rgb_only": 4})
    analyze([tmp_path / "a"], tmp_path / "o1", warn=None)
    md = (tmp_path / "o1" / "table2_ablation.md").read_text()
    assert md.startswith("**Table II: Observation ablation (selected generation, Test): Iterative (synth).**")
    assert labels(tmp_path / "o1" / "table2_ablation.md") == ["RGB only", "Full"]
    ablation(tmp_path / "b", {"full": 6, "rgb_only": 2}, llm=True)
    analyze([tmp_path / "a", tmp_path / "b"], tmp_path / "o2", warn=None)
    assert labels(tmp_path / "o2" / "table2_ablation.md") == [
        f"RGB only, Iterative ({GPT_TOOLS})", f"Full, Iterative ({GPT_TOOLS})", "RGB only, Iterative (synth)",
        "Full, Iterative (synth)"]
    t2 = pd.read_csv(tmp_path / "o2" / "table2_ablation.csv").set_index("label")
    # each model's delta is against its own Full
    assert t2.loc[f"RGB only, Iterative ({GPT_TOOLS})", "delta_full_pp"] == pytest.approx(-40.0)
    assert t2.loc["RGB only, Iterative (synth)", "delta_full_pp"] == pytest.approx(-50.0)


# ------------------------------------------------------------------ intervals
def test_wilson_columns_equal_stats_wilson(tmp_path: Path) -> None:
    make_run(tmp_path / "s" / "0", task="OpenDrawer", selected=2, n=SOURCE_N,
             successes=source_gens([1, 2], [1, 2], [5, 17]))
    ablation(tmp_path / "a", {"full": 9, "rgb_only": 4})
    analyze([tmp_path / "s", tmp_path / "a"], tmp_path / "o", warn=None)
    t1 = pd.read_csv(tmp_path / "o" / "table1_source.csv").set_index("method")
    for label, k in (("Iterative (synth)", 17), ("First executable (synth)", 5)):
        lo, hi = wilson(k, 30)
        assert t1.loc[label, "OpenDrawer_ci_lo"] == pytest.approx(lo, abs=1e-4)
        assert t1.loc[label, "OpenDrawer_ci_hi"] == pytest.approx(hi, abs=1e-4)
        assert t1.loc[label, "mean_ci_lo"] == pytest.approx(lo, abs=1e-4)
    t2 = pd.read_csv(tmp_path / "o" / "table2_ablation.csv").set_index("obs")
    assert t2.loc["rgb_only", "OpenDrawer_ci_hi"] == pytest.approx(wilson(4, 10)[1], abs=1e-4)


def test_paired_differences_on_a_two_replicate_example(tmp_path: Path) -> None:
    """none 5/10 and 3/10, best4 7/10 in both replicates, on the same cases: 6 of 20 paired units
    flip from failure to success, so best4 - none = +30 pp; 2 units are best4-only successes."""
    t = tmp_path / "t"
    for job, (ref, rep, k) in enumerate([("none", 0, 5), ("none", 1, 3), ("best4", 0, 7), ("best4", 1, 7)]):
        transfer_run(t, job, "CloseDrawer", ref, rep, k)
    out = tmp_path / "o"
    analyze([t], out, warn=None)
    d = pd.read_csv(out / "table3_transfer_differences.csv")
    row = d[(d["comparison"] == "best4-none") & (d["task"] == "CloseDrawer")].iloc[0]
    assert row["diff_pp"] == pytest.approx(30.0) and row["units"] == 20
    pairs = pd.DataFrame({"task": "CloseDrawer", "b": [i < 5 for i in range(10)] + [i < 3 for i in range(10)],
                          "a": [i < 7 for i in range(10)] * 2})
    want = paired_bootstrap(pairs)
    assert (row["ci_lo"], row["ci_hi"]) == pytest.approx((want.lo, want.hi), abs=1e-4)
    assert 0 < want.lo < 30 < want.hi
    mean = d[(d["comparison"] == "best4-none") & (d["task"] == "Mean (1 task)")].iloc[0]
    assert mean["diff_pp"] == pytest.approx(30.0)
    md = (out / "table3_transfer.md").read_text()
    assert "Agent: Iterative (synth).**" in md.splitlines()[0] and SYNTH_NOTE in md
    assert f"+30.0 pp, 95% CI [{want.lo:.1f}, {want.hi:.1f}]" in md
    assert read_md(out / "table3_transfer_differences.md")[1] == [
        "Best4 \u2212 No reference", "CloseDrawer", "+30.0", f"[{want.lo:.1f}, {want.hi:.1f}]", "20"]


def test_table2_delta_gets_a_paired_interval(tmp_path: Path) -> None:
    ablation(tmp_path / "a", {"full": 9, "rgb_only": 4})
    analyze([tmp_path / "a"], tmp_path / "o", warn=None)
    t2 = pd.read_csv(tmp_path / "o" / "table2_ablation.csv").set_index("obs")
    want = paired_bootstrap(pd.DataFrame({"task": "OpenDrawer", "a": [i < 4 for i in range(10)],
                                          "b": [i < 9 for i in range(10)]}))
    assert t2.loc["rgb_only", "delta_full_paired_pp"] == pytest.approx(-50.0)
    assert (t2.loc["rgb_only", "delta_full_ci_lo"], t2.loc["rgb_only", "delta_full_ci_hi"]) == \
        pytest.approx((want.lo, want.hi), abs=1e-4)
    assert t2.loc["rgb_only", "delta_full_units"] == 10 and math.isnan(t2.loc["full", "delta_full_ci_lo"])
    row = read_md(tmp_path / "o" / "table2_ablation.md")[1]
    assert row[-1] == f"-50.0 [{want.lo:.0f}, {want.hi:.0f}]"


# ------------------------------------------------------------------ std only where replicates differ
@pytest.mark.parametrize("distinct_cases", [False, True])
def test_std_is_na_unless_replicates_differ(tmp_path: Path, distinct_cases: bool) -> None:
    t = tmp_path / "t"
    plan = [("CloseDrawer", "none", 0, 7), ("CloseDrawer", "none", 1, 7),     # identical
            ("CloseDrawer", "best4", 0, 9), ("CloseDrawer", "best4", 1, 5),   # differ: 90, 50
            ("OpenMicrowave", "none", 0, 4), ("OpenMicrowave", "best4", 0, 6)]  # one replicate
    for job, (task, ref, rep, k) in enumerate(plan):
        # clo's replicates keep the case ids and draw their own seeds (distinct scenes)
        transfer_run(t, job, task, ref, rep, k, seed_base=1000 * rep if distinct_cases else 0)
    out = tmp_path / "o"
    analyze([t], out, warn=None)
    csv = pd.read_csv(out / "table3_transfer.csv", keep_default_na=False, na_values=[""]).set_index("task")
    assert math.isnan(csv.loc["CloseDrawer", "none_std_pct"])
    assert csv.loc["CloseDrawer", "none_std_na"] == "identical across replicates"
    assert csv.loc["CloseDrawer", "best4_std_pct"] == pytest.approx(28.284, abs=1e-3)
    assert csv.loc["OpenMicrowave", "best4_std_na"] == "one replicate"
    rows = {r[1]: r for r in read_md(out / "table3_transfer.md")[1:]}
    assert rows["CloseDrawer"][2].startswith("70.0 \u00b1 n/a (14/20)")
    assert rows["CloseDrawer"][3].startswith("70.0 \u00b1 28.3 (14/20)")
    md = (out / "table3_transfer.md").read_text()
    assert all(note in md for note in NA_NOTES.values())
    assert (SHARED_CASES_NOTE in md) is not distinct_cases


# ------------------------------------------------------------------ provenance
def test_cells_csv_traces_a_cell_to_its_runs_and_rows(tmp_path: Path) -> None:
    t = tmp_path / "t"
    runs = {job: transfer_run(t, job, task, ref, rep, k) for job, (task, ref, rep, k) in enumerate(
        [("CloseDrawer", "best4", 0, 9), ("CloseDrawer", "best4", 1, 5), ("CloseDrawer", "none", 0, 3),
         ("CloseDrawer", "none", 1, 3), ("OpenMicrowave", "best4", 0, 2)])}
    make_run(tmp_path / "s" / "0", task="OpenDrawer", selected=2, n=SOURCE_N,
             successes=source_gens([1, 2], [1, 2], [5, 17]))
    out = tmp_path / "o"
    written = analyze([t, tmp_path / "s"], out, warn=None)
    cells = pd.read_csv(out / "cells.csv", keep_default_na=False)
    assert written["cells.csv"] == out / "cells.csv"

    def cell(table: str, row: str, column: str) -> pd.Series:
        hit = cells[(cells["table"] == table) & (cells["row"] == row) & (cells["column"] == column)]
        assert len(hit) == 1, (table, row, column)
        return hit.iloc[0]

    def run_id(job: int) -> str:
        return json.loads((runs[job] / "run.json").read_text())["run_id"]

    best4 = cell("table3_transfer", "CloseDrawer", "Best4")
    assert best4["run_ids"] == ";".join(sorted([run_id(0), run_id(1)])) and best4["rows"] == 20
    assert cell("table3_transfer", "OpenMicrowave", "Best4")["run_ids"] == run_id(4)
    diff = cell("table3_transfer_differences", "Best4 \u2212 No reference: CloseDrawer", "Difference (pp)")
    assert diff["run_ids"] == ";".join(sorted(run_id(j) for j in range(4))) and diff["rows"] == 40
    it = cell("table1_source", "Iterative (synth)", "OpenDrawer")
    assert it["run_ids"] == "OpenDrawer-full-none-0-0" and it["rows"] == 30
    assert cell("table1_source", "Iterative software (reported)", "OpenDrawer")["run_ids"] == ""
