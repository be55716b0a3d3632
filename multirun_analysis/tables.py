"""Tables I and II of the paper from the tidy episode frame (see ``load.load_runs``); Table III is
in ``transfer``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from .catalog import (
    OBS_CHECK_KEYS, OBS_CHECKS, OBS_GROUPS, OBS_LABELS, OBS_ORDER, PROBE_NOTE, PROBES, SCAFFOLD_FREE_METHODS,
    SOURCE_TASKS, TABLE_EXPERIMENTS, agent_label, infer_agent, model_notes, ordered, source_first,
)
from .render import (
    CHECK, CellSource, Table, cell_source, fmt_count, fmt_delta, fmt_pct, fmt_pct_count_ci, pct, with_interval,
)
from .reported import REPORTED_N, TABLE1_REPORTED
from .selection import (
    Counts, count_columns, counts_of, int_columns, macro, per_run_counts, pooled, prefer_experiment,
    prefer_source, source_candidates, summed, test_episodes, without_probes,
)
from .stats import fmt_interval, paired_bootstrap, paired_units, wilson

INTERVAL_NOTE = ("[lo, hi]: Wilson 95% interval of the rate (a Mean's: of the counts summed over its tasks).")


# ---------------------------------------------------------------- Table I
@dataclass(frozen=True)
class MethodRow:
    """One row of Table I: pooled Test counts per task of one agent and model (or the paper's)."""

    label: str
    source: str          # "ours" | "probe" | "reported"
    model: str
    counts: Counts
    runs: pd.DataFrame | None = None  # per-run counts behind the row (None: the paper's numbers)
    calls: float = math.nan  # LLM calls per Test episode (online rows)
    agent: str = ""      # the coding-agent scaffold (agent= option; "" for the paper's rows)


def _counted(label: str, source: str, model_agent: tuple[str, str], runs: pd.DataFrame,
             calls: float = math.nan) -> MethodRow:
    model, agent = model_agent
    return MethodRow(label, source, model, pooled(runs), runs, calls, agent)


def model_and_agent(rows: pd.DataFrame) -> tuple[str, str]:
    """(model_id, agent) of rows that share one ``model_label`` (agent "" for a method that runs no
    agent scaffold: ``catalog.SCAFFOLD_FREE_METHODS``)."""
    method = str(rows["method"].iloc[0])
    return str(rows["model_id"].iloc[0]), "" if method in SCAFFOLD_FREE_METHODS else str(rows["agent"].iloc[0])


def _online_row(runs: pd.DataFrame, key: str, notes: list[str] | None) -> MethodRow:
    test = runs[runs["split"] == "test"]
    calls = (float(test["llm_calls"].mean())
             if "llm_calls" in test.columns and len(test) else math.nan)
    return _counted(agent_label("online", key), "ours", model_and_agent(runs), per_run_counts(runs, None, notes),
                    calls)


def _our_rows(it: pd.DataFrame, on: pd.DataFrame, notes: list[str] | None) -> list[MethodRow]:
    """Per model: the selected and first-executable rows of its iterative runs, one pair per agent
    (``model_label``: the same model under two scaffolds gives two pairs), then its online row."""
    rows: list[MethodRow] = []
    for model in sorted(set(it["model_id"]) | set(on["model_id"])):
        itm, onm = it[it["model_id"] == model], on[on["model_id"] == model]
        for key in sorted(set(itm["model_label"])):
            mine = itm[itm["model_label"] == key]
            for flag in ("selected", "first_executable"):
                rows.append(_counted(agent_label(flag, key), "ours", model_and_agent(mine),
                                     per_run_counts(mine, flag, notes)))
        for key in sorted(set(onm["model_label"])):
            rows.append(_online_row(onm[onm["model_label"] == key], key, notes))
    return rows


def _probe_rows(it: pd.DataFrame, notes: list[str] | None) -> list[MethodRow]:
    """One row per probe present: its (only) package's Test successes, labelled as a probe."""
    return [_counted(label, "probe", (model, infer_agent(model)),
                     per_run_counts(it[it["model"] == model], "selected", notes))
            for model, label in PROBES.items() if (it["model"] == model).any()]


BC_LABEL = "BC-Transformer-{demos} (measured, robomimic)"  # method=bc rows
BC_NOTE = ("BC-Transformer-N (measured, robomimic): robomimic's BC-Transformer trained per task on the run's "
           "N Train demos (three RGB views + proprioception), its last checkpoint run on the Test cases in the "
           "policy sandbox; each run's schedule is in its run.json (bc.schedule).")


def _bc_rows(bc: pd.DataFrame, notes: list[str] | None) -> list[MethodRow]:
    """method=bc runs: robomimic's BC-Transformer trained on each run's demos, one row per demo count."""
    rows = []
    for demos in sorted(set(bc["train_cases"].dropna().astype(int))):
        mine = bc[bc["train_cases"] == demos]
        rows.append(_counted(BC_LABEL.format(demos=demos), "ours", model_and_agent(mine),
                             per_run_counts(mine, "selected", notes)))
    return rows


def _reported_rows(tasks: list[str]) -> list[MethodRow]:
    """The paper's Table I rows, restricted to the paper's tasks among ``tasks``."""
    paper_tasks = [t for t in tasks if t in SOURCE_TASKS]
    if not paper_tasks:
        return []
    return [MethodRow(f"{r.label} (reported)", "reported", "",
                      {t: (r.successes[t], REPORTED_N) for t in paper_tasks})
            for r in TABLE1_REPORTED]


def _table1_record(row: MethodRow, tasks: list[str], mean: float) -> dict[str, object]:
    rec: dict[str, object] = {"method": row.label, "source": row.source, "model": row.model, "agent": row.agent}
    for t in tasks:
        count_columns(rec, t, row.counts.get(t))
    rec["mean_pct"] = mean
    rec["mean_ci_lo"], rec["mean_ci_hi"] = _summed_interval(row.counts)
    rec["llm_calls_per_episode"] = row.calls
    return rec


def _summed_interval(counts: Counts) -> tuple[float, float]:
    return wilson(*summed(counts)) if counts else (math.nan, math.nan)


def _row_cells(row: MethodRow, tasks: list[str]) -> list[CellSource]:
    """Provenance of a Table I row's cells (a reported row has no runs behind it)."""
    runs = row.runs if row.runs is not None else pd.DataFrame(columns=["task", "run_id", "n"])
    cells = [cell_source(row.label, t, runs[runs["task"] == t]) for t in tasks if t in row.counts]
    return [*cells, cell_source(row.label, "Mean", runs[runs["task"].isin(tasks)])]


def _table1_notes(spec: list[MethodRow], tasks: list[str]) -> list[str]:
    notes = ["Cells: Test success rate (%) with successes/cases, pooled over runs "
             "(replicates); Mean: macro-average of the task percentages.", INTERVAL_NOTE]
    if any(r.source != "reported" and any(t not in r.counts for t in tasks) for r in spec):
        notes.append("A row's Mean averages only the task columns it has.")
    notes += [f"{r.label}: {r.calls:.1f} LLM calls per Test episode on average."
              for r in spec if not math.isnan(r.calls)]
    notes += model_notes(r.model for r in spec if r.source == "ours")
    if any(r.label.endswith(BC_LABEL.split("}")[1]) for r in spec):
        notes.append(BC_NOTE)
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
    bc = source_candidates(df, "bc")
    if it.empty and on.empty and bc.empty:
        return None
    tasks = source_first(set(it["task"]) | set(on["task"]) | set(bc["task"]))
    spec = _our_rows(without_probes(it), without_probes(on), notes) + _bc_rows(bc, notes) + _probe_rows(it, notes)
    if reported:
        spec += _reported_rows(tasks)
    rows, records, cells = [], [], []
    for r in spec:
        mean = macro(r.counts)
        rows.append([r.label, *[fmt_pct_count_ci(*r.counts[t]) if t in r.counts else "" for t in tasks],
                     with_interval(fmt_pct(mean), *summed(r.counts))])
        records.append(_table1_record(r, tasks, mean))
        cells += _row_cells(r, tasks)
    return Table(
        name="table1_source",
        number="I",
        caption="Source policy success on Test cases per task (obs full, no reference).",
        header=["Method", *tasks, "Mean"],
        rows=rows,
        data=int_columns(pd.DataFrame(records)),
        rules_before={i for i in range(1, len(spec)) if spec[i].source != spec[i - 1].source},
        notes=_table1_notes(spec, tasks),
        cells=cells,
    )


# ---------------------------------------------------------------- Table II
TABLE2_NOTE = ("Task cells: successes/Test cases of the selected generation, pooled over runs; "
               "Mean: macro-average success rate over tasks; "
               "\u0394 Full: mean over the tasks both conditions ran of condition minus Full "
               "(percentage points; the difference of the means when both ran every task).")
TABLE2_DELTA_NOTE = ("\u0394 Full's [lo, hi]: paired bootstrap 95% interval of condition minus Full over "
                     "the (replicate, case) units both ran, resampled within each task (macro average "
                     "over tasks; CSV delta_full_paired_pp is its point value).")


def delta_to_full(counts: Counts, full: Counts) -> float:
    """Mean over the tasks both this condition and Full ran of (condition - Full), in points."""
    common = [t for t in counts if t in full and counts[t][1] and full[t][1]]
    if not common:
        return math.nan
    return sum(pct(*counts[t]) - pct(*full[t]) for t in common) / len(common)


@dataclass(frozen=True)
class Condition:
    """One Table II row: an observation option of one model and agent, its runs and episodes, and Full's."""

    obs: str
    label: str
    runs: pd.DataFrame       # per-run counts of this model and agent (every obs option)
    episodes: pd.DataFrame   # test_episodes of this model and agent (every obs option)


def _delta_cells(c: Condition, tasks: list[str]) -> tuple[float, object, str]:
    """Δ Full: the point value, the paired bootstrap over shared units, and the display cell."""
    counts = pooled(c.runs[c.runs["obs"] == c.obs])
    full = pooled(c.runs[c.runs["obs"] == "full"])
    delta = delta_to_full(counts, full)
    eps = c.episodes[c.episodes["task"].isin(tasks)]
    paired = paired_bootstrap(paired_units(eps, "obs", c.obs, "full")) if c.obs != "full" else None
    ci = fmt_interval(paired.lo, paired.hi) if paired is not None else ""
    return delta, paired, " ".join(x for x in (fmt_delta(delta), ci) if x)


def _table2_row(c: Condition, tasks: list[str]) -> tuple[list[str], dict[str, object], list[CellSource]]:
    """Display cells, CSV record and cell provenance of one observation option."""
    checks = OBS_CHECKS.get(c.obs)
    mine = c.runs[c.runs["obs"] == c.obs]
    counts = pooled(mine)
    mean = macro(counts)
    delta, paired, delta_text = _delta_cells(c, tasks)
    row = [c.label, *[(CHECK if x else "") for x in (checks or ("",) * 4)],
           *[with_interval(fmt_count(*counts[t]), *counts[t]) if t in counts else "" for t in tasks],
           with_interval(fmt_pct(mean), *summed(counts)), delta_text]
    model, agent = model_and_agent(mine)
    rec: dict[str, object] = {"obs": c.obs, "label": c.label, "model": model, "agent": agent}
    for k, x in zip(OBS_CHECK_KEYS, checks or (None,) * 4):
        rec[k] = pd.NA if x is None else x
    for t in tasks:
        count_columns(rec, t, counts.get(t))
    rec["mean_pct"] = mean
    rec["mean_ci_lo"], rec["mean_ci_hi"] = _summed_interval(counts)
    rec["delta_full_pp"] = delta
    for key, attr in (("paired_pp", "diff"), ("ci_lo", "lo"), ("ci_hi", "hi"), ("units", "units")):
        rec[f"delta_full_{key}"] = getattr(paired, attr) if paired is not None else math.nan
    both = c.runs[c.runs["obs"].isin([c.obs, "full"]) & c.runs["task"].isin(list(counts))]
    cells = [*[cell_source(c.label, t, mine[mine["task"] == t]) for t in tasks if t in counts],
             cell_source(c.label, "Mean (%)", mine), cell_source(c.label, "\u0394 Full (pp)", both)]
    return row, rec, cells


def _conditions(cand: pd.DataFrame, obs_opts: list[str], notes: list[str] | None) -> list[Condition]:
    """Table II's rows: per model and agent (rows split by them when several ran), per obs option it ran."""
    episodes = test_episodes(cand, "selected", notes)
    models = sorted(set(episodes["model_label"]))
    out = []
    for model in models:
        eps = episodes[episodes["model_label"] == model]
        runs = counts_of(eps)
        for o in obs_opts:
            if (runs["obs"] == o).any():
                label = OBS_LABELS.get(o, o)
                if len(models) > 1:
                    label = f"{label}, {agent_label('selected', model)}"
                out.append(Condition(o, label, runs, eps))
    return out


def table2(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Observation ablation: selected-generation Test successes per obs option and task.

    Returns None unless at least two obs options are present among iterative ref-none runs.
    """
    cand = without_probes(df[(df["method"] == "iterative") & (df["ref"] == "none")])
    cand = prefer_source(prefer_experiment(cand, TABLE_EXPERIMENTS["table2"]))
    obs_opts = ordered(set(cand["obs"]), OBS_ORDER)
    if len(obs_opts) < 2:
        return None
    tasks = source_first(set(cand["task"]))
    built = [_table2_row(c, tasks) for c in _conditions(cand, obs_opts, notes)]
    models = sorted(set(cand["model_label"]))
    out_notes = [TABLE2_NOTE, INTERVAL_NOTE, TABLE2_DELTA_NOTE, *model_notes(set(cand["model_id"]))]
    if "full" not in obs_opts:
        out_notes.append("No Full runs: \u0394 Full is blank.")
    agent = f": {agent_label('selected', models[0])}" if len(models) == 1 else ""
    return Table(
        name="table2_ablation",
        number="II",
        caption=f"Observation ablation (selected generation, Test){agent}.",
        header=["Observation", *OBS_GROUPS, *tasks, "Mean (%)", "\u0394 Full (pp)"],
        rows=[row for row, _, _ in built],
        data=int_columns(pd.DataFrame([rec for _, rec, _ in built])),
        align="l" + "c" * len(OBS_GROUPS) + "r" * (len(tasks) + 2),
        notes=out_notes,
        cells=[c for _, _, cells in built for c in cells],
    )
