"""Tables I-III of the paper from the tidy episode frame (see ``load.load_runs``)."""

from __future__ import annotations

import math

import pandas as pd

from .catalog import (
    OBS_CHECKS, OBS_GROUPS, OBS_LABELS, OBS_ORDER, OTHER_GROUP, REF_LABELS, REF_ORDER,
    SOURCE_TASKS, TABLE_EXPERIMENTS, TARGET_GROUPS, ordered, source_first, task_order,
)
from .render import CHECK, Table, fmt_count, fmt_delta, fmt_pct, fmt_pct_count, pct
from .reported import REPORTED_N, TABLE1_REPORTED

Counts = dict[str, tuple[int, int]]  # task -> (successes, n)
NO_EXECUTABLE = "no_executable_policy"  # run.json outcome of a run that never wrote executable code

RUN_META: list[str] = [
    "run_dir", "run_id", "experiment", "task", "task_role", "obs", "ref", "model", "method",
    "replicate",
]


# ---------------------------------------------------------------- selection helpers
def prefer_experiment(df: pd.DataFrame, experiment: str) -> pd.DataFrame:
    """Only the rows of ``experiment`` when there are any, else all rows."""
    mask = df["experiment"] == experiment
    return df[mask] if mask.any() else df


def prefer_source(df: pd.DataFrame) -> pd.DataFrame:
    """Only the source tasks' rows when there are any (a sweep that also ran target tasks without
    references keeps those out of Tables I and II), else all rows."""
    mask = df["task_role"] == "source"
    return df[mask] if mask.any() else df


def source_candidates(df: pd.DataFrame, method: str = "iterative") -> pd.DataFrame:
    """Rows behind Table I and Fig. 3: ``method``, obs full, ref none, source tasks where present
    (table1_source preferred). The transfer experiment's runs are left out: its ref=none runs
    are Table III's "No reference" column on target tasks, not source policies."""
    base = df[(df["method"] == method) & (df["obs"] == "full") & (df["ref"] == "none")
              & (df["experiment"] != TABLE_EXPERIMENTS["table3"])]
    return prefer_source(prefer_experiment(base, TABLE_EXPERIMENTS["table1"]))


def per_run_counts(df: pd.DataFrame, flag: str | None,
                   notes: list[str] | None = None) -> pd.DataFrame:
    """One row per run: Test ``successes`` and ``n`` over the rows where ``flag`` holds.

    ``flag=None`` takes every Test row. A run with Test rows but none flagged (no selected or
    no executable generation: run.json outcome ``no_executable_policy``, whose Test rows are all
    failures) counts as 0 successes out of its distinct Test cases.
    Runs without Test rows are left out (and noted).
    """
    test = df[df["split"] == "test"]
    rows: list[dict[str, object]] = []
    for run_dir, g in test.groupby("run_dir", sort=False):
        chosen = g if flag is None else g[g[flag]]
        if chosen.empty:
            successes, n = 0, int(g["case_id"].nunique())
            if notes is not None:
                outcome = str(g["outcome"].iloc[0]) if "outcome" in g.columns else ""
                notes.append(f"{run_dir}: no executable policy (outcome {outcome}); counted as 0/{n}"
                             if outcome == NO_EXECUTABLE else
                             f"{run_dir}: no Test rows with {flag}; counted as 0/{n}")
        else:
            successes, n = int(chosen["success"].sum()), len(chosen)
        first = g.iloc[0]
        rows.append({**{c: first[c] for c in RUN_META}, "successes": successes, "n": n})
    if notes is not None:
        for run_dir in sorted(set(df["run_dir"]) - set(test["run_dir"])):
            notes.append(f"{run_dir}: no Test rows; not counted")
    return pd.DataFrame(rows, columns=[*RUN_META, "successes", "n"])


def pooled(runs: pd.DataFrame, by: str = "task") -> Counts:
    """Successes and n summed over runs, per value of ``by``."""
    if runs.empty:
        return {}
    g = runs.groupby(by)[["successes", "n"]].sum()
    return {str(k): (int(r["successes"]), int(r["n"])) for k, r in g.iterrows()}


def macro(counts: Counts) -> float:
    """Mean over tasks of the success percentage (each task weighs the same)."""
    values = [pct(s, n) for s, n in counts.values() if n]
    return sum(values) / len(values) if values else math.nan


def _count_columns(record: dict[str, object], prefix: str, c: tuple[int, int] | None) -> None:
    record[f"{prefix}_successes"] = c[0] if c else pd.NA
    record[f"{prefix}_n"] = c[1] if c else pd.NA
    record[f"{prefix}_pct"] = pct(*c) if c else math.nan


def _int_columns(frame: pd.DataFrame) -> pd.DataFrame:
    for col in frame.columns:
        if col.endswith(("_successes", "_n", "_replicates")):
            frame[col] = frame[col].astype("Int64")
    return frame


# ---------------------------------------------------------------- Table I
def table1(df: pd.DataFrame, reported: bool = True,
           notes: list[str] | None = None) -> Table | None:
    """Source success: selected vs first-executable generation (+ online, + paper rows)."""
    it = source_candidates(df, "iterative")
    on = source_candidates(df, "online")
    if it.empty and on.empty:
        return None
    tasks = source_first(set(it["task"]) | set(on["task"]))
    models = sorted(set(it["model"]) | set(on["model"]))
    spec: list[tuple[str, str, str, Counts, float]] = []  # label, source, model, counts, calls
    for model in models:
        sfx = f" [{model}]" if len(models) > 1 else ""
        itm, onm = it[it["model"] == model], on[on["model"] == model]
        if not itm.empty:
            spec.append((f"Iterative software (ours){sfx}", "ours", model,
                         pooled(per_run_counts(itm, "selected", notes)), math.nan))
            spec.append((f"First executable software{sfx}", "ours", model,
                         pooled(per_run_counts(itm, "first_executable", notes)), math.nan))
        if not onm.empty:
            test = onm[onm["split"] == "test"]
            calls = (float(test["llm_calls"].mean())
                     if "llm_calls" in test.columns and len(test) else math.nan)
            spec.append((f"Online (ours){sfx}", "ours", model,
                         pooled(per_run_counts(onm, None, notes)), calls))
    n_ours = len(spec)
    paper_tasks = [t for t in tasks if t in SOURCE_TASKS]
    if reported and paper_tasks:
        for r in TABLE1_REPORTED:
            spec.append((f"{r.label} (reported)", "reported", "",
                         {t: (r.successes[t], REPORTED_N) for t in paper_tasks}, math.nan))

    rows, records = [], []
    incomplete = False
    for label, source, model, counts, calls in spec:
        incomplete |= source == "ours" and any(t not in counts for t in tasks)
        mean = macro(counts)
        rows.append([label, *[fmt_pct_count(*counts[t]) if t in counts else "" for t in tasks],
                     fmt_pct(mean)])
        rec: dict[str, object] = {"method": label, "source": source, "model": model}
        for t in tasks:
            _count_columns(rec, t, counts.get(t))
        rec["mean_pct"] = mean
        rec["llm_calls_per_episode"] = calls
        records.append(rec)

    out_notes = ["Cells: Test success rate (%) with successes/cases, pooled over runs "
                 "(replicates); Mean: macro-average of the task percentages."]
    if incomplete:
        out_notes.append("A row's Mean averages only the task columns it has.")
    for label, _, _, _, calls in spec:
        if not math.isnan(calls):
            out_notes.append(f"{label}: {calls:.1f} LLM calls per Test episode on average.")
    if n_ours < len(spec):
        out_notes.append(f"Rows marked (reported) are the paper's Table I "
                         f"({REPORTED_N} Test cases per task), shown for comparison.")
    return Table(
        name="table1_source",
        number="I",
        caption="Source policy success on Test cases per task (obs full, no reference).",
        header=["Method", *tasks, "Mean"],
        rows=rows,
        data=_int_columns(pd.DataFrame(records)),
        rules_before={n_ours} if n_ours < len(spec) else set(),
        notes=out_notes,
    )


# ---------------------------------------------------------------- Table II
def table2(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Observation ablation: selected-generation Test successes per obs option and task.

    Returns None unless at least two obs options are present among iterative ref-none runs.
    """
    cand = df[(df["method"] == "iterative") & (df["ref"] == "none")]
    cand = prefer_source(prefer_experiment(cand, TABLE_EXPERIMENTS["table2"]))
    obs_opts = ordered(set(cand["obs"]), OBS_ORDER)
    if len(obs_opts) < 2:
        return None
    runs = per_run_counts(cand, "selected", notes)
    tasks = source_first(set(cand["task"]))
    per_obs: dict[str, Counts] = {o: pooled(runs[runs["obs"] == o]) for o in obs_opts}
    means = {o: macro(per_obs[o]) for o in obs_opts}
    full = per_obs.get("full", {})

    def delta_to_full(counts: Counts) -> float:
        """Mean over the tasks both this condition and Full ran of (condition - Full), in points."""
        common = [t for t in counts if t in full and counts[t][1] and full[t][1]]
        if not common:
            return math.nan
        return sum(pct(*counts[t]) - pct(*full[t]) for t in common) / len(common)

    rows, records = [], []
    keys = ("rgb", "3d", "gt_geom", "contact")
    for o in obs_opts:
        checks = OBS_CHECKS.get(o)
        counts = per_obs[o]
        delta = delta_to_full(counts)
        rows.append([
            OBS_LABELS.get(o, o),
            *[(CHECK if c else "") for c in (checks or ("",) * 4)],
            *[fmt_count(*counts[t]) if t in counts else "" for t in tasks],
            fmt_pct(means[o]),
            fmt_delta(delta),
        ])
        rec: dict[str, object] = {"obs": o, "label": OBS_LABELS.get(o, o)}
        for k, c in zip(keys, checks or (None,) * 4):
            rec[k] = pd.NA if c is None else c
        for t in tasks:
            _count_columns(rec, t, counts.get(t))
        rec["mean_pct"] = means[o]
        rec["delta_full_pp"] = delta
        records.append(rec)

    out_notes = ["Task cells: successes/Test cases of the selected generation, pooled over runs; "
                 "Mean: macro-average success rate over tasks; "
                 "\u0394 Full: mean over the tasks both conditions ran of condition minus Full "
                 "(percentage points; the difference of the means when both ran every task)."]
    if "full" not in obs_opts:
        out_notes.append("No Full runs: \u0394 Full is blank.")
    return Table(
        name="table2_ablation",
        number="II",
        caption="Observation ablation (selected generation, Test).",
        header=["Observation", *OBS_GROUPS, *tasks, "Mean (%)", "\u0394 Full (pp)"],
        rows=rows,
        data=_int_columns(pd.DataFrame(records)),
        align="l" + "c" * len(OBS_GROUPS) + "r" * (len(tasks) + 2),
        notes=out_notes,
    )


# ---------------------------------------------------------------- Table III
def _mean_std(values: pd.Series) -> tuple[float, float]:
    mean = float(values.mean())
    std = float(values.std(ddof=1)) if len(values) > 1 else math.nan
    return mean, std


def _fmt_mean_std(mean: float, std: float, s: int, n: int) -> str:
    sd = "n/a" if math.isnan(std) else f"{std:.1f}"
    return f"{mean:.1f} \u00b1 {sd} ({fmt_count(s, n)})"


def transfer_replicates(df: pd.DataFrame, notes: list[str] | None = None) -> pd.DataFrame:
    """Per (task, ref, replicate): final-policy Test successes, n and pct (target tasks)."""
    cand = df[(df["task_role"] == "target") & (df["method"] == "iterative")
              & (df["obs"] == "full")]
    cand = prefer_experiment(cand, TABLE_EXPERIMENTS["table3"])
    runs = per_run_counts(cand, "selected", notes)
    if runs.empty:
        return pd.DataFrame(columns=["task", "ref", "replicate", "successes", "n", "pct"])
    reps = runs.groupby(["task", "ref", "replicate"], as_index=False)[["successes", "n"]].sum()
    reps["pct"] = 100.0 * reps["successes"] / reps["n"]
    return reps


def table3(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Transfer: mean ± sample std over replicates; overall = per-replicate macro average."""
    reps = transfer_replicates(df, notes)
    if reps.empty:
        return None
    tasks = task_order(set(reps["task"]))
    refs = ordered(set(reps["ref"]), REF_ORDER)

    rows: list[list[str]] = []
    records: list[dict[str, object]] = []
    rules: set[int] = set()
    last_group = None
    for task in tasks:
        group = TARGET_GROUPS.get(task, OTHER_GROUP)
        if last_group is not None and group != last_group:
            rules.add(len(rows))
        last_group = group
        row, rec = [group, task], {"transfer": group, "task": task}
        for ref in refs:
            sub = reps[(reps["task"] == task) & (reps["ref"] == ref)]
            if sub.empty:
                row.append("")
                mean = std = math.nan
                s = n = k = pd.NA
            else:
                mean, std = _mean_std(sub["pct"])
                s, n, k = int(sub["successes"].sum()), int(sub["n"].sum()), len(sub)
                row.append(_fmt_mean_std(mean, std, s, n))
            rec.update({f"{ref}_mean_pct": mean, f"{ref}_std_pct": std, f"{ref}_successes": s,
                        f"{ref}_n": n, f"{ref}_replicates": k})
        rows.append(row)
        records.append(rec)

    # Overall: macro average over tasks within each replicate, then mean ± std over replicates,
    # over the (task, replicate) cells every column ran, so that the columns compare like with
    # like when a sweep is partial (a column that lacks a cell would otherwise average other tasks).
    overall_rows = []
    rules.add(len(rows))
    cells = reps.groupby(["task", "replicate"])["ref"].nunique()
    common = set(cells[cells == len(refs)].index)
    shared = reps[[c in common for c in zip(reps["task"], reps["replicate"])]]
    n_reps = int(shared["replicate"].nunique())
    n_tasks = int(shared["task"].nunique())
    label = f"Mean ({n_tasks} tasks, {n_reps} runs)" if len(common) == len(cells) else \
        f"Mean ({n_tasks} tasks, {n_reps} runs; cells every column ran)"
    row, rec = [label, ""], {"transfer": "", "task": "Mean"}
    for ref in refs:
        sub = shared[shared["ref"] == ref]
        per_rep = sub.groupby("replicate").agg(
            pct=("pct", "mean"), successes=("successes", "sum"), n=("n", "sum"),
            tasks=("task", "nunique")).reset_index()
        mean, std = _mean_std(per_rep["pct"])
        s, n = int(sub["successes"].sum()), int(sub["n"].sum())
        row.append(_fmt_mean_std(mean, std, s, n))
        rec.update({f"{ref}_mean_pct": mean, f"{ref}_std_pct": std, f"{ref}_successes": s,
                    f"{ref}_n": n, f"{ref}_replicates": len(per_rep)})
        per_rep.insert(0, "ref", ref)
        per_rep.insert(0, "task", "Mean")
        overall_rows.append(per_rep)
    rows.append(row)
    records.append(rec)

    detail = pd.concat([reps.assign(tasks=1), *overall_rows], ignore_index=True)
    detail = detail[["task", "ref", "replicate", "successes", "n", "pct", "tasks"]]
    return Table(
        name="table3_transfer",
        number="III",
        caption="Transfer to target tasks, final policy on Test "
                "(mean \u00b1 sample std over replicates, total successes/cases).",
        header=["Transfer", "Target task", *[REF_LABELS.get(r, r) for r in refs]],
        rows=rows,
        data=_int_columns(pd.DataFrame(records)),
        align="ll" + "r" * len(refs),
        rules_before=rules,
        notes=["Std: sample standard deviation (ddof=1) across replicates; n/a with one replicate.",
               "Mean row: macro-average over the tasks within each replicate, then mean \u00b1 "
               "sample std over replicates; counts summed over tasks and replicates; only the "
               "(task, replicate) cells that every column ran count."],
        extra_csv={"table3_transfer_replicates": detail},
    )
