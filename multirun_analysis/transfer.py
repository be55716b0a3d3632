"""Table III (transfer to target tasks) and its paired differences (best4/initial4 minus none)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from .catalog import (
    OTHER_GROUP, REF_LABELS, REF_ORDER, TABLE_EXPERIMENTS, TARGET_GROUPS, agent_label, model_notes,
    ordered, task_order,
)
from .render import CellSource, Table, cell_source, fmt_count, fmt_delta, with_interval
from .selection import case_key, counts_of, int_columns, prefer_experiment, test_episodes, without_probes
from .stats import PairedDifference, paired_bootstrap, paired_units, replicates_differ, wilson

TABLE3_NOTES = [
    "Cells: mean \u00b1 sample std (ddof=1) of the per-replicate success rates, total "
    "successes/cases, and [lo, hi]: the Wilson 95% interval of the pooled counts.",
    "Mean row: macro-average over the tasks within each replicate, then mean \u00b1 "
    "sample std over replicates; counts summed over tasks and replicates; only the "
    "(task, replicate) cells that every column ran count.",
]
ONE_REPLICATE = "one replicate"
IDENTICAL = "identical across replicates"
NA_NOTES = {
    ONE_REPLICATE: "\u00b1 n/a (one replicate): there is no spread across replicates to measure.",
    IDENTICAL: "\u00b1 n/a (identical across replicates): every replicate gave the same rate, so a "
               "std would be 0.0 by construction.",
}
SHARED_CASES_NOTE = ("Here replicates of a cell ran the same Test cases: a deterministic agent repeats "
                     "its result on them, and x/n counts the same episodes once per replicate.")
COMPARISONS: tuple[str, ...] = ("best4", "initial4")  # each minus "none"
REPLICATE_COLUMNS = ["model_id", "agent", "task", "ref", "replicate", "successes", "n", "pct"]


def transfer_episodes(df: pd.DataFrame, notes: list[str] | None = None) -> pd.DataFrame:
    """Final-policy Test episodes of the iterative obs-full runs on target tasks."""
    cand = without_probes(df[(df["task_role"] == "target") & (df["method"] == "iterative")
                             & (df["obs"] == "full")])
    return test_episodes(prefer_experiment(cand, TABLE_EXPERIMENTS["table3"]), "selected", notes)


def _replicates(runs: pd.DataFrame) -> pd.DataFrame:
    if runs.empty:
        return pd.DataFrame(columns=REPLICATE_COLUMNS)
    reps = runs.groupby(["model_id", "agent", "task", "ref", "replicate"], as_index=False)[["successes", "n"]].sum()
    reps["pct"] = 100.0 * reps["successes"] / reps["n"]
    return reps[REPLICATE_COLUMNS]


def transfer_replicates(df: pd.DataFrame, notes: list[str] | None = None) -> pd.DataFrame:
    """Per (model, agent, task, ref, replicate): final-policy Test successes, n and pct (target tasks)."""
    return _replicates(counts_of(transfer_episodes(df, notes)))


def spread(values: pd.Series) -> tuple[float, str]:
    """Sample std across replicates, or NaN and why it is not printed."""
    if len(values.dropna()) < 2:
        return math.nan, ONE_REPLICATE
    if not replicates_differ(values):
        return math.nan, IDENTICAL
    return float(values.std(ddof=1)), ""


@dataclass(frozen=True)
class Block:
    """One model and agent's part of Table III: its per-run counts, replicates and episodes."""

    model: str               # model_id
    agent: str               # the coding-agent scaffold (agent= option)
    label: str               # model_label: how row labels name the model and agent
    prefix: str              # row-label prefix when several (model, agent) pairs ran ("" otherwise)
    runs: pd.DataFrame
    reps: pd.DataFrame
    episodes: pd.DataFrame


@dataclass
class Part:
    """Rows, CSV records, cell provenance and n/a reasons built so far."""

    rows: list[list[str]]
    records: list[dict[str, object]]
    cells: list[CellSource]
    reasons: set[str]


def _ref_cell(ref: str, values: pd.Series, s: int, n: int, part: Part) -> tuple[str, dict[str, object]]:
    """Display text and CSV columns of one ref's cell from its per-replicate rates."""
    mean = float(values.mean())
    std, why = spread(values)
    if why:
        part.reasons.add(why)
    sd = "n/a" if why else f"{std:.1f}"
    lo, hi = wilson(s, n)
    text = with_interval(f"{mean:.1f} \u00b1 {sd} ({fmt_count(s, n)})", s, n)
    return text, {f"{ref}_mean_pct": mean, f"{ref}_std_pct": std, f"{ref}_std_na": why,
                  f"{ref}_successes": s, f"{ref}_n": n, f"{ref}_ci_lo": lo, f"{ref}_ci_hi": hi,
                  f"{ref}_replicates": len(values)}


def _task_row(b: Block, task: str, refs: list[str], part: Part) -> None:
    """One target task: per ref, mean ± std over its replicates and the summed counts."""
    group = TARGET_GROUPS.get(task, OTHER_GROUP)
    label = f"{b.prefix}{task}"
    row: list[str] = [group, label]
    rec: dict[str, object] = {"model": b.model, "agent": b.agent, "transfer": group, "task": task}
    for ref in refs:
        sub = b.reps[(b.reps["task"] == task) & (b.reps["ref"] == ref)]
        if sub.empty:
            row.append("")
            continue
        text, cols = _ref_cell(ref, sub["pct"], int(sub["successes"].sum()), int(sub["n"].sum()), part)
        row.append(text)
        rec.update(cols)
        runs = b.runs[(b.runs["task"] == task) & (b.runs["ref"] == ref)]
        part.cells.append(cell_source(label, REF_LABELS.get(ref, ref), runs))
    part.rows.append(row)
    part.records.append(rec)


def _overall_row(b: Block, refs: list[str], part: Part) -> list[pd.DataFrame]:
    """The Mean row: macro average over tasks within each replicate, then mean ± std over
    replicates, over the (task, replicate) cells every column ran, so that the columns compare
    like with like when a sweep is partial. Returns the per-replicate frames for the CSV."""
    reps = b.reps
    cells = reps.groupby(["task", "replicate"])["ref"].nunique()
    common = set(cells[cells == len(refs)].index)
    keep = [c in common for c in zip(reps["task"], reps["replicate"])]
    shared = reps[keep]
    n_reps, n_tasks = int(shared["replicate"].nunique()), int(shared["task"].nunique())
    label = f"Mean ({n_tasks} tasks, {n_reps} runs)" if len(common) == len(cells) else \
        f"Mean ({n_tasks} tasks, {n_reps} runs; cells every column ran)"
    label = f"{b.prefix}{label}"
    row: list[str] = [label, ""]
    rec: dict[str, object] = {"model": b.model, "agent": b.agent, "transfer": "", "task": "Mean"}
    per_ref: list[pd.DataFrame] = []
    runs_in = pd.Series([c in common for c in zip(b.runs["task"], b.runs["replicate"])], index=b.runs.index,
                        dtype=bool)
    for ref in refs:
        sub = shared[shared["ref"] == ref]
        per_rep = sub.groupby("replicate").agg(
            pct=("pct", "mean"), successes=("successes", "sum"), n=("n", "sum"),
            tasks=("task", "nunique")).reset_index()
        text, cols = _ref_cell(ref, per_rep["pct"], int(sub["successes"].sum()), int(sub["n"].sum()), part)
        row.append(text)
        rec.update(cols)
        runs = b.runs[runs_in & (b.runs["ref"] == ref)]
        part.cells.append(cell_source(label, REF_LABELS.get(ref, ref), runs))
        per_ref.append(per_rep.assign(model_id=b.model, agent=b.agent, task="Mean", ref=ref))
    part.rows.append(row)
    part.records.append(rec)
    return per_ref


def shares_cases(episodes: pd.DataFrame) -> bool:
    """Whether some (model, agent, task, ref) ran the same Test cases (``case_key``) in more than
    one replicate."""
    key = case_key(episodes)
    for _, g in episodes.groupby(["model_label", "task", "ref"]):
        cases = g.groupby("replicate")[key].apply(lambda c: frozenset(c.itertuples(index=False, name=None)))
        if len(cases) > 1 and cases.duplicated().any():
            return True
    return False


def _blocks(df: pd.DataFrame, notes: list[str] | None) -> list[Block]:
    """One block per (model, agent) pair (``model_label``), in label order."""
    episodes = transfer_episodes(df, notes)
    labels = sorted(set(episodes["model_label"]))
    out = []
    for label in labels:
        eps = episodes[episodes["model_label"] == label]
        runs = counts_of(eps)
        prefix = f"{agent_label('selected', label)}: " if len(labels) > 1 else ""
        out.append(Block(str(eps["model_id"].iloc[0]), str(eps["agent"].iloc[0]), label, prefix, runs,
                         _replicates(runs), eps))
    return out


def _notes(blocks: list[Block], part: Part, differences: list[str]) -> list[str]:
    notes = list(TABLE3_NOTES)
    notes += [NA_NOTES[r] for r in (ONE_REPLICATE, IDENTICAL) if r in part.reasons]
    if IDENTICAL in part.reasons and any(shares_cases(b.episodes) for b in blocks):
        notes.append(SHARED_CASES_NOTE)
    return notes + differences + model_notes(b.model for b in blocks)


def table3(df: pd.DataFrame, notes: list[str] | None = None) -> Table | None:
    """Transfer: mean ± sample std over replicates; overall = per-replicate macro average."""
    blocks = [b for b in _blocks(df, notes) if not b.reps.empty]
    if not blocks:
        return None
    refs = ordered(set(pd.concat([b.reps for b in blocks])["ref"]), REF_ORDER)
    part = Part([], [], [], set())
    rules: set[int] = set()
    details: list[pd.DataFrame] = []
    for b in blocks:
        last_group = None
        for task in task_order(set(b.reps["task"])):
            group = TARGET_GROUPS.get(task, OTHER_GROUP)
            if part.rows and group != last_group:
                rules.add(len(part.rows))
            last_group = group
            _task_row(b, task, refs, part)
        rules.add(len(part.rows))
        details += [b.reps.assign(tasks=1), *_overall_row(b, refs, part)]
    diff, diff_notes = differences_table(blocks, refs)
    single = f" Agent: {agent_label('selected', blocks[0].label)}." if len(blocks) == 1 else ""
    return Table(
        name="table3_transfer",
        number="III",
        caption="Transfer to target tasks, final policy on Test "
                f"(mean \u00b1 sample std over replicates, total successes/cases).{single}",
        header=["Transfer", "Target task", *[REF_LABELS.get(r, r) for r in refs]],
        rows=part.rows,
        data=int_columns(pd.DataFrame(part.records)),
        align="ll" + "r" * len(refs),
        rules_before=rules,
        notes=_notes(blocks, part, diff_notes),
        extra_csv={"table3_transfer_replicates": pd.concat(details, ignore_index=True)[
            [*REPLICATE_COLUMNS, "tasks"]]},
        cells=part.cells,
        companions=[diff] if diff else [],
    )


# ---------------------------------------------------------------- paired differences
DIFF_NOTE = ("Paired bootstrap (10,000 draws): (replicate, case) units that both conditions ran, "
             "resampled within each task; Mean rows: the macro average over tasks. Units: paired "
             "(task, replicate, case) episodes.")


def _fmt_ci(d: PairedDifference) -> str:
    return f"[{d.lo:.1f}, {d.hi:.1f}]"


def _diff_rows(b: Block, ref: str, tasks: list[str]) -> list[tuple[str, PairedDifference, pd.DataFrame]]:
    """(task or Mean label, difference, runs behind it) for ``ref`` minus none, per task and overall."""
    out = []
    both = b.runs[b.runs["ref"].isin([ref, "none"])]
    for task in tasks:
        d = paired_bootstrap(paired_units(b.episodes[b.episodes["task"] == task], "ref", ref, "none"))
        if d.units:
            out.append((task, d, both[both["task"] == task]))
    overall = paired_bootstrap(paired_units(b.episodes, "ref", ref, "none"))
    if overall.units:
        out.append((f"Mean ({overall.strata} task{'' if overall.strata == 1 else 's'})", overall, both))
    return out


def differences_table(blocks: list[Block], refs: list[str]) -> tuple[Table | None, list[str]]:
    """best4 - none and initial4 - none per task and macro-averaged, with paired bootstrap CIs;
    also Table III's note lines for the macro-averaged differences."""
    rows, records, cells, notes = [], [], [], []
    for b in blocks:
        tasks = task_order(set(b.reps["task"]))
        for ref in [r for r in COMPARISONS if r in refs and "none" in refs]:
            name = f"{b.prefix}{REF_LABELS.get(ref, ref)} \u2212 {REF_LABELS['none']}"
            for scope, d, runs in _diff_rows(b, ref, tasks):
                rows.append([name, scope, fmt_delta(d.diff), _fmt_ci(d), str(d.units)])
                records.append({"model": b.model, "agent": b.agent, "comparison": f"{ref}-none", "task": scope,
                                "diff_pp": d.diff, "ci_lo": d.lo, "ci_hi": d.hi, "units": d.units,
                                "tasks": d.strata})
                cells.append(cell_source(f"{name}: {scope}", "Difference (pp)", runs))
                if scope.startswith("Mean"):
                    notes.append(f"{name} ({scope}): {fmt_delta(d.diff)} pp, 95% CI {_fmt_ci(d)} "
                                 f"(paired bootstrap over {d.units} (replicate, case) units within tasks; "
                                 "table3_transfer_differences).")
    if not rows:
        return None, []
    return Table(
        name="table3_transfer_differences",
        caption="Transfer: reference minus no reference, final policy on Test (percentage points).",
        header=["Comparison", "Target task", "Difference (pp)", "95% CI (pp)", "Units"],
        rows=rows, data=pd.DataFrame(records), align="llrrr", notes=[DIFF_NOTE], cells=cells,
    ), notes
