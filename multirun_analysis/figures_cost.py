"""Success against cost: per model and agent, each generation's success against the tokens and USD
spent up to and including it (written when runs made LLM calls)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .figures import save
from .stats import wilson
from .usage import USAGE

NAME = "fig_success_cost"
SPLIT_LABELS: dict[str, str] = {"test": "Test", "val": "Validation", "train": "Train"}
COLUMNS = ["model_label", "generation", "split", "runs", "successes", "n", "pct", "ci_lo", "ci_hi",
           "cum_tokens", "cum_cost_usd"]
AXES: tuple[tuple[str, str], ...] = (("cum_tokens", "Cumulative tokens (prompt + completion)"),
                                     ("cum_cost_usd", "Cumulative cost (USD)"))


def _llm_rows(df: pd.DataFrame) -> pd.DataFrame:
    """Rows of the runs whose agent sessions made LLM calls (online runs have no generations)."""
    if not set(USAGE) <= set(df.columns):
        return df.iloc[0:0]
    gen = df[(df["method"] != "online")]
    calls = gen[gen["split"].isin(["train", "val"])].groupby("run_dir")["llm_calls"].sum()
    return gen[gen["run_dir"].isin(calls[calls > 0].index)]


def _usage(rows: pd.DataFrame) -> pd.DataFrame:
    """Per run and generation: that generation's session totals (repeated on each of its Train and
    Validation rows), summed over the generations so far."""
    gen = rows[rows["split"].isin(["train", "val"])].groupby(["run_dir", "generation"], as_index=False).first()
    gen = gen.sort_values(["run_dir", "generation"])
    gen["cum_tokens"] = (gen["prompt_tokens"] + gen["completion_tokens"]).groupby(gen["run_dir"]).cumsum()
    gen["cum_cost_usd"] = gen["cost_usd"].groupby(gen["run_dir"]).cumsum()
    return gen[["run_dir", "model_label", "generation", "cum_tokens", "cum_cost_usd"]]


def success_split(rows: pd.DataFrame, usage: pd.DataFrame) -> str:
    """Test where every generation was tested (``method.evaluate_all_generations_on_test``), else
    Validation where every run has it, else Train."""
    gens = set(usage[["run_dir", "generation"]].itertuples(index=False, name=None))
    for split in ("test", "val"):
        have = set(rows.loc[rows["split"] == split, ["run_dir", "generation"]].itertuples(index=False, name=None))
        if gens <= have:
            return split
    return "train"


def cost_curves(df: pd.DataFrame) -> pd.DataFrame:
    """Per model and agent (``model_label``) and generation: success pooled over the runs that reached
    it, its Wilson interval, and the mean cumulative tokens and USD of those runs."""
    rows = _llm_rows(df)
    if rows.empty:
        return pd.DataFrame(columns=COLUMNS)
    usage = _usage(rows)
    split = success_split(rows, usage)
    ok = rows[rows["split"] == split].groupby(["run_dir", "generation"], as_index=False).agg(
        successes=("success", "sum"), n=("success", "size"))
    both = usage.merge(ok, on=["run_dir", "generation"])
    g = both.groupby(["model_label", "generation"], as_index=False).agg(
        runs=("run_dir", "nunique"), successes=("successes", "sum"), n=("n", "sum"),
        cum_tokens=("cum_tokens", "mean"), cum_cost_usd=("cum_cost_usd", "mean"))
    g["split"] = split
    g["successes"] = g["successes"].astype(int)
    g["pct"] = 100.0 * g["successes"] / g["n"]
    bounds = [wilson(s, n) for s, n in zip(g["successes"], g["n"])]
    g["ci_lo"], g["ci_hi"] = [b[0] for b in bounds], [b[1] for b in bounds]
    return g[COLUMNS]


def cost_figure(df: pd.DataFrame, out: Path, name: str = NAME) -> dict[str, Path]:
    """Write NAME.png, NAME.pdf and NAME.csv; {} when no run made LLM calls."""
    data = cost_curves(df)
    if data.empty:
        return {}
    split = SPLIT_LABELS[str(data["split"].iloc[0])]
    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, (column, label) in zip(axes, AXES):
        for i, (model, line) in enumerate(data.groupby("model_label", sort=True)):
            line = line.sort_values("generation")
            colour = f"C{i % 10}"
            ax.errorbar(line[column], line["pct"], yerr=[(line["pct"] - line["ci_lo"]).clip(lower=0), (line["ci_hi"] - line["pct"]).clip(lower=0)],
                        fmt="-o", color=colour, capsize=3, label=model)
            for x, y, g in zip(line[column], line["pct"], line["generation"]):
                ax.annotate(f"g{g}", (x, y), xytext=(3, 4 + 9 * i), textcoords="offset points", fontsize=7,
                            color=colour)  # one model above the other where their points meet
        ax.set_xlabel(label)
        ax.set_ylim(-5, 105)
        ax.grid(alpha=0.3)
        if column == "cum_cost_usd" and not (data[column] > 0).any():
            ax.text(0.5, 0.5, "no cost recorded (USD 0)", transform=ax.transAxes, ha="center", fontsize=9)
    axes[0].set_ylabel(f"{split} success (%)")
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(f"{split} success per generation (gN) against LLM usage so far, mean per run; "
                 "bars: Wilson 95% CI, runs pooled", fontsize=9)
    return save(fig, data, out, name)
