"""Tables I-III of the paper from the tidy episode frame (see ``load.load_runs``)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from .catalog import (
    OBS_CHECK_KEYS, OBS_CHECKS, OBS_GROUPS, OBS_LABELS, OBS_ORDER, OTHER_GROUP, PROBE_NOTE, PROBES,
    REF_LABELS, REF_ORDER, SOURCE_TASKS, TABLE_EXPERIMENTS, TARGET_GROUPS, ordered, source_first,
    task_order,
)
from .render import CHECK, Table, fmt_count, fmt_delta, fmt_pct, fmt_pct_count, pct
from .reported import REPORTED_N, TABLE1_REPORTED
from .selection import (
    Counts, count_columns, int_columns, macro, per_run_counts, pooled, prefer_experiment,
    prefer_source, source_candidates, without_probes,
)


# ---------------------------------------------------------------- Table I
@dataclass(frozen=True)
class MethodRow:
    """One row of Table I: pooled Test counts per task of one method (ours or the paper's)."""

    label: str
    source: str          # "ours" | "probe" | "reported"
    model: str
    counts: Counts
    calls: float = math.nan  # LLM calls per Test episode (online rows)


def _online_row(runs: pd.DataFrame, suffix: str, model: str,
                notes: list[str] | None) -> MethodRow:
    test = runs[runs["split"] == "test"]
    calls = (float(test["llm_calls"].mean())
             if "llm_calls" in test.columns and len(test) else math.nan)
    return MethodRow(f"Online (ours){suffix}", "ours", model,
                     pooled(per_run_counts(runs, None, notes)), calls)


def _our_rows(it: pd.DataFrame, on: pd.DataFrame, notes: list[str] | None) -> list[MethodRow]:
    """Selected and first-executable rows of the iterative runs, and the online row, per model."""
    models = sorted((set(it["model"]) | set(on["model"])) - set(PROBES))
    rows: list[MethodRow] = []
    for model in models:
        sfx = f" [{model}]" if len(models) > 1 else ""
        itm, onm = it[it["model"] == model], on[on["model"] == model]
        if not itm.empty:
            rows.append(MethodRow(f"Iterative software (ours){sfx}", "ours", model,
                                  pooled(per_run_counts(itm, "selected", notes))))
            rows.append(MethodRow(f"First executable software{sfx}", "ours", model,
                                  pooled(per_run_counts(itm, "first_executable", notes))))
        if not onm.empty:
            rows.append(_online_row(onm, sfx, model, notes))
    return rows


def _probe_rows(it: pd.DataFrame, notes: list[str] | None) -> list[MethodRow]:
    """One row per probe present: its (only) package's Test successes, labelled as a probe."""
    return [MethodRow(label, "probe", model, pooled(per_run_counts(it[it["model"] == model], "selected", notes)))
            for model, label in PROBES.items() if (it["model"] == model).any()]


def _reported_rows(tasks: list[str]) -> list[MethodRow]:
    """The paper's Table I rows, restricted to the paper's tasks among ``tasks``."""
    paper_tasks = [t for t in tasks if t in SOURCE_TASKS]
    if not paper_tasks:
        return []
    return [MethodRow(f"{r.label} (reported)", "reported", "",
                      {t: (r.successes[t], REPORTED_N) for t in paper_tasks})
            for r in TABLE1_REPORTED]


def _table1_record(row: MethodRow, tasks: list[str], mean: float) -> dict[str, object]:
    rec: dict[str, object] = {"method": row.label, "source": row.source, "model": row.model}
    for t in tasks:
        count_columns(rec, t, row.counts.get(t))
    rec["mean_pct"] = mean
    rec["llm_calls_per_episode"] = row.calls
    return rec


def _table1_notes(spec: list[MethodRow], tasks: list[str]) -> list[str]:
    notes = ["Cells: Test success rate (%) with successes/cases, pooled over runs "
             "(replicates); Mean: macro-average of the task percentages."]
    if any(r.source != "reported" and any(t not in r.counts for t in tasks) for r in spec):
        notes.append("A row's Mean averages only the task columns it has.")
    notes += [f"{r.label}: {r.calls:.1f} LLM calls per Test episode on average."
              for r in spec if not math.isnan(r.calls)]
    if any(r.source == "probe" for r in spec):
        notes.append(PROBE_NOTE)
    if any(r.source == "reported" for r in spec):
        notes.append(f"Rows marked (reported) are the paper's Table I "
                     f"({REPORTED_N} Test cases per task), shown for comparison.")
    return notes


def table1(df: pd.DataFrame, reported: bool = True,
           notes: list[str] | None = None) -> Table | None:
    """Source success: selected vs first-executable generation (+ online, + paper rows)."""
    it = source_candidates(df, "iterative")
    on = source_candidates(df, "online")
    if it.empty and on.empty:
        return None
    tasks = source_first(set(it["task"]) | set(on["task"]))
    spec = _our_rows(without_probes(it), without_probes(on), notes) + _probe_rows(it, notes)
    if reported:
        spec += _reported_rows(tasks)
    rows, records = [], []
    for r in spec:
        mean = macro(r.counts)
        rows.append([r.label, *[fmt_pct_count(*r.counts[t]) if t in r.counts else "" for t in tasks],
                     fmt_pct(mean)])
        records.append(_table1_record(r, tasks, mean))
    return Table(
        name="table1_source",
        number="I",
        caption="Source policy success on Test cases per task (obs full, no reference).",
        header=["Method", *tasks, "Mean"],
        rows=rows,
        data=int_columns(pd.DataFrame(records)),
        rules_before={i for i in range(1, len(spec)) if spec[i].source != spec[i - 1].source},
        notes=_table1_notes(spec, tasks),
    )


# ---------------------------------------------------------------- Table II
TABLE2_NOTE = ("Task cells: successes/Test cases of the selected generation, pooled over runs; "
               "Mean: macro-average success rate over tasks; "
               "\u0394 Full: mean over the tasks both conditions ran of condition minus Full "
               "(percentage points; the difference of the means when both ran every task).")


def delta_to_full(counts: Counts, full: Counts) -> float:
    """Mean over the tasks both this condition and Full ran of (condition - Full), in points."""
    common = [t for t in counts if t in full and counts[t][1] and full[t][1]]
    if not common:
        return math.nan
    return sum(pct(*counts[t]) - pct(*full[t]) for t in common) / len(common)


def _table2_row(obs: str, counts: Counts, tasks: list[str],
                full: Counts) -> tuple[list[str], dict[str, object]]:
    """Display cells and CSV record of one observation option."""
    checks = OBS_CHECKS.get(obs)
    mean, delta = macro(counts), delta_to_full(counts, full)
    label = OBS_LABELS.get(obs, obs)
    row = [label, *[(CHECK if c else "") for c in (checks or ("",) * 4)],
           *[fmt_count(*counts[t]) if t in counts else "" for t in tasks],
           fmt_pct(mean), fmt_delta(delta)]
    rec: dict[str, object] = {"obs": obs, "label": label}
    for k, c in zip(OBS_CHECK_KEYS, checks or (None,) * 4):
        rec[k] = pd.NA if c is None else c
    for t in tasks:
        count_columns(rec, t, counts.get(t))
    rec["mean_pct"] = mean
    rec["delta_full_pp"] = delta
    return row, rec


def table2(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Observation ablation: selected-generation Test successes per obs option and task.

    Returns None unless at least two obs options are present among iterative ref-none runs.
    """
    cand = without_probes(df[(df["method"] == "iterative") & (df["ref"] == "none")])
    cand = prefer_source(prefer_experiment(cand, TABLE_EXPERIMENTS["table2"]))
    obs_opts = ordered(set(cand["obs"]), OBS_ORDER)
    if len(obs_opts) < 2:
        return None
    runs = per_run_counts(cand, "selected", notes)
    tasks = source_first(set(cand["task"]))
    per_obs: dict[str, Counts] = {o: pooled(runs[runs["obs"] == o]) for o in obs_opts}
    cells = [_table2_row(o, per_obs[o], tasks, per_obs.get("full", {})) for o in obs_opts]
    out_notes = [TABLE2_NOTE]
    if "full" not in obs_opts:
        out_notes.append("No Full runs: \u0394 Full is blank.")
    return Table(
        name="table2_ablation",
        number="II",
        caption="Observation ablation (selected generation, Test).",
        header=["Observation", *OBS_GROUPS, *tasks, "Mean (%)", "\u0394 Full (pp)"],
        rows=[row for row, _ in cells],
        data=int_columns(pd.DataFrame([rec for _, rec in cells])),
        align="l" + "c" * len(OBS_GROUPS) + "r" * (len(tasks) + 2),
        notes=out_notes,
    )


# ---------------------------------------------------------------- Table III
TABLE3_NOTES = [
    "Std: sample standard deviation (ddof=1) across replicates; n/a with one replicate.",
    "Mean row: macro-average over the tasks within each replicate, then mean \u00b1 "
    "sample std over replicates; counts summed over tasks and replicates; only the "
    "(task, replicate) cells that every column ran count.",
]


def _mean_std(values: pd.Series) -> tuple[float, float]:
    mean = float(values.mean())
    std = float(values.std(ddof=1)) if len(values) > 1 else math.nan
    return mean, std


def _fmt_mean_std(mean: float, std: float, s: int, n: int) -> str:
    sd = "n/a" if math.isnan(std) else f"{std:.1f}"
    return f"{mean:.1f} \u00b1 {sd} ({fmt_count(s, n)})"


def transfer_replicates(df: pd.DataFrame, notes: list[str] | None = None) -> pd.DataFrame:
    """Per (task, ref, replicate): final-policy Test successes, n and pct (target tasks)."""
    cand = without_probes(df[(df["task_role"] == "target") & (df["method"] == "iterative")
                             & (df["obs"] == "full")])
    cand = prefer_experiment(cand, TABLE_EXPERIMENTS["table3"])
    runs = per_run_counts(cand, "selected", notes)
    if runs.empty:
        return pd.DataFrame(columns=["task", "ref", "replicate", "successes", "n", "pct"])
    reps = runs.groupby(["task", "ref", "replicate"], as_index=False)[["successes", "n"]].sum()
    reps["pct"] = 100.0 * reps["successes"] / reps["n"]
    return reps


def _ref_cell(ref: str, mean: float, std: float, s: object, n: object, k: object) -> dict[str, object]:
    return {f"{ref}_mean_pct": mean, f"{ref}_std_pct": std, f"{ref}_successes": s,
            f"{ref}_n": n, f"{ref}_replicates": k}


def _task_row(reps: pd.DataFrame, task: str, group: str,
              refs: list[str]) -> tuple[list[str], dict[str, object]]:
    """One target task: per ref, mean ± std over its replicates and the summed counts."""
    row: list[str] = [group, task]
    rec: dict[str, object] = {"transfer": group, "task": task}
    for ref in refs:
        sub = reps[(reps["task"] == task) & (reps["ref"] == ref)]
        if sub.empty:
            row.append("")
            rec.update(_ref_cell(ref, math.nan, math.nan, pd.NA, pd.NA, pd.NA))
            continue
        mean, std = _mean_std(sub["pct"])
        s, n = int(sub["successes"].sum()), int(sub["n"].sum())
        row.append(_fmt_mean_std(mean, std, s, n))
        rec.update(_ref_cell(ref, mean, std, s, n, len(sub)))
    return row, rec


def _overall_row(reps: pd.DataFrame,
                 refs: list[str]) -> tuple[list[str], dict[str, object], list[pd.DataFrame]]:
    """The Mean row: macro average over tasks within each replicate, then mean ± std over
    replicates, over the (task, replicate) cells every column ran, so that the columns compare
    like with like when a sweep is partial (a column that lacks a cell would otherwise average
    other tasks). Also returns the per-replicate frames for the replicates CSV."""
    cells = reps.groupby(["task", "replicate"])["ref"].nunique()
    common = set(cells[cells == len(refs)].index)
    shared = reps[[c in common for c in zip(reps["task"], reps["replicate"])]]
    n_reps, n_tasks = int(shared["replicate"].nunique()), int(shared["task"].nunique())
    label = f"Mean ({n_tasks} tasks, {n_reps} runs)" if len(common) == len(cells) else \
        f"Mean ({n_tasks} tasks, {n_reps} runs; cells every column ran)"
    row: list[str] = [label, ""]
    rec: dict[str, object] = {"transfer": "", "task": "Mean"}
    per_ref: list[pd.DataFrame] = []
    for ref in refs:
        sub = shared[shared["ref"] == ref]
        per_rep = sub.groupby("replicate").agg(
            pct=("pct", "mean"), successes=("successes", "sum"), n=("n", "sum"),
            tasks=("task", "nunique")).reset_index()
        mean, std = _mean_std(per_rep["pct"])
        s, n = int(sub["successes"].sum()), int(sub["n"].sum())
        row.append(_fmt_mean_std(mean, std, s, n))
        rec.update(_ref_cell(ref, mean, std, s, n, len(per_rep)))
        per_rep.insert(0, "ref", ref)
        per_rep.insert(0, "task", "Mean")
        per_ref.append(per_rep)
    return row, rec, per_ref


def table3(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Transfer: mean ± sample std over replicates; overall = per-replicate macro average."""
    reps = transfer_replicates(df, notes)
    if reps.empty:
        return None
    refs = ordered(set(reps["ref"]), REF_ORDER)
    rows: list[list[str]] = []
    records: list[dict[str, object]] = []
    rules: set[int] = set()
    last_group = None
    for task in task_order(set(reps["task"])):
        group = TARGET_GROUPS.get(task, OTHER_GROUP)
        if last_group is not None and group != last_group:
            rules.add(len(rows))
        last_group = group
        row, rec = _task_row(reps, task, group, refs)
        rows.append(row)
        records.append(rec)
    rules.add(len(rows))
    row, rec, per_ref = _overall_row(reps, refs)
    rows.append(row)
    records.append(rec)
    detail = pd.concat([reps.assign(tasks=1), *per_ref], ignore_index=True)
    return Table(
        name="table3_transfer",
        number="III",
        caption="Transfer to target tasks, final policy on Test "
                "(mean \u00b1 sample std over replicates, total successes/cases).",
        header=["Transfer", "Target task", *[REF_LABELS.get(r, r) for r in refs]],
        rows=rows,
        data=int_columns(pd.DataFrame(records)),
        align="ll" + "r" * len(refs),
        rules_before=rules,
        notes=list(TABLE3_NOTES),
        extra_csv={"table3_transfer_replicates":
                   detail[["task", "ref", "replicate", "successes", "n", "pct", "tasks"]]},
    )
