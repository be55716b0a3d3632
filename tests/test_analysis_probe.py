"""The replay probe in multirun_analysis: a Table I row of its own, labelled as a probe, and out of
Fig. 3 and Tables II-III (synthetic run directories from tests/test_analysis.py's make_run)."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd

from multirun_analysis import analyze
from multirun_analysis.catalog import PROBE_NOTE, PROBES
from test_analysis import SOURCE_N, make_run, read_md, source_gens

REPLAY = PROBES["replay"]


def as_model(run_dir: Path, model: str) -> Path:
    """Rewrite a synthetic run (make_run writes model synth) as a run of ``model``."""
    info = json.loads((run_dir / "run.json").read_text())
    (run_dir / "run.json").write_text(json.dumps({**info, "model": model}))
    df = pd.read_parquet(run_dir / "results.parquet").assign(model=model)
    df.to_parquet(run_dir / "results.parquet", index=False)
    return run_dir


def sweep_with_replay(root: Path, experiment: str = "table1_source", **kw) -> Path:
    """OpenDrawer by synth (selected 17/30) and by replay (one package, 6/30)."""
    make_run(root / "0", task="OpenDrawer", selected=2, n=SOURCE_N, experiment=experiment,
             successes=source_gens([2, 5], [1, 4], [5, 17]), **kw)
    as_model(make_run(root / "1", task="OpenDrawer", selected=1, n=SOURCE_N, experiment=experiment,
                      successes=source_gens([4, 4], [2, 2], [6, 6]), **kw), "replay")
    return root


def test_replay_is_a_probe_row_of_table1_not_a_model_result(tmp_path: Path) -> None:
    out = tmp_path / "o"
    analyze([sweep_with_replay(tmp_path / "s")], out, warn=None)
    by_label = {r[0]: r[1:] for r in read_md(out / "table1_source.md")[1:]}
    # synth's rows name their model once; replay is a probe row, not a second model
    assert by_label["Iterative (synth)"] == ["56.7 (17/30) [39, 73]", "56.7 [39, 73]"]
    assert by_label["First executable (synth)"] == ["16.7 (5/30) [7, 34]", "16.7 [7, 34]"]
    assert by_label[REPLAY] == ["20.0 (6/30) [10, 37]", "20.0 [10, 37]"]
    assert REPLAY == "Replay (demos; open-loop probe)"
    assert not any("[replay]" in label for label in by_label)
    csv = pd.read_csv(out / "table1_source.csv").set_index("method")
    assert (csv.loc[REPLAY, "source"], csv.loc[REPLAY, "model"]) == ("probe", "replay")
    assert PROBE_NOTE in (out / "table1_source.md").read_text()
    fig = pd.read_csv(out / "fig3_train_validation.csv")  # synth's curve only
    assert fig[(fig["split"] == "train") & (fig["generation"] == 1)]["successes"].tolist() == [2]


def test_replay_runs_stay_out_of_tables_2_and_3(tmp_path: Path) -> None:
    sweep = sweep_with_replay(tmp_path / "s", experiment="table2_ablation")
    for job, obs in ((2, "rgb_only"), (3, "rgb_only")):
        run = make_run(sweep / str(job), task="OpenDrawer", obs=obs, selected=1, n=SOURCE_N,
                       experiment="table2_ablation", successes=source_gens([1], [1], [3]))
        if job == 3:
            as_model(run, "replay")
    target = sweep_with_replay(tmp_path / "t", experiment="table3_transfer", role="target")
    out = tmp_path / "o"
    analyze([sweep, target], out, warn=None)
    t2 = {r[0]: r for r in read_md(out / "table2_ablation.md")[1:]}
    assert t2["Full"][5] == "17/30 [39, 73]" and t2["RGB only"][5] == "3/30 [3, 26]"
    t3 = {r[1]: r for r in read_md(out / "table3_transfer.md")[1:]}
    assert t3["OpenDrawer"][2] == "56.7 \u00b1 n/a (17/30) [39, 73]"
