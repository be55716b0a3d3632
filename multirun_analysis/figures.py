"""Fig. 3: Train and Validation success per generation, one panel per task (one pair of lines per
model and agent when several ran), each line with a band: the Wilson 95% interval of its rate pooled
over the runs."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .catalog import agent_label, source_first
from .selection import source_candidates, without_probes
from .stats import wilson

SPLITS: dict[str, str] = {"train": "Train", "val": "Validation"}
KEYS: list[str] = ["model", "agent", "model_label", "task", "split", "generation"]


def train_validation(df: pd.DataFrame) -> pd.DataFrame:
    """Per model and agent (``model``: model_id; ``model_label`` names both), task, split
    (train/val) and generation: successes, n, pct pooled over runs, its Wilson interval (``ci_lo``,
    ``ci_hi``, percent) and the number of runs."""
    rows = without_probes(source_candidates(df, "iterative"))
    rows = rows[rows["split"].isin(list(SPLITS))].assign(model=lambda d: d["model_id"])
    if rows.empty:
        return pd.DataFrame(columns=[*KEYS, "successes", "n", "pct", "ci_lo", "ci_hi", "runs"])
    g = rows.groupby(KEYS, as_index=False).agg(successes=("success", "sum"), n=("success", "size"),
                                                runs=("run_dir", "nunique"))
    g["successes"] = g["successes"].astype(int)
    g["pct"] = 100.0 * g["successes"] / g["n"]
    g[["ci_lo", "ci_hi"]] = [wilson(s, n) for s, n in zip(g["successes"], g["n"])]
    return g[[*KEYS, "successes", "n", "pct", "ci_lo", "ci_hi", "runs"]]


def fig3(df: pd.DataFrame, out: Path, name: str = "fig3_train_validation") -> dict[str, Path]:
    """Write NAME.png, NAME.pdf and NAME.csv (the plotted numbers); {} when there is no data."""
    data = train_validation(df)
    if data.empty:
        return {}
    tasks = source_first(set(data["task"]))
    labels = sorted(set(data["model_label"]))
    ncols = min(4, len(tasks))
    nrows = math.ceil(len(tasks) / ncols)
    fig = Figure(figsize=(3.2 * ncols, 2.6 * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False, sharey=True)
    for ax, task in zip(axes.flat, tasks):
        sub = data[data["task"] == task]
        for model in labels:
            for split, label in SPLITS.items():
                line = sub[(sub["split"] == split) & (sub["model_label"] == model)].sort_values("generation")
                if not line.empty:
                    legend = label if len(labels) == 1 else f"{label}, {agent_label('selected', model)}"
                    drawn, = ax.plot(line["generation"], line["pct"], marker="o", label=legend)
                    ax.fill_between(line["generation"], line["ci_lo"], line["ci_hi"], color=drawn.get_color(),
                                    alpha=0.15, linewidth=0)
        runs = int(sub.groupby(["model_label", "split", "generation"])["runs"].max().max())
        ax.set_title(f"{task} ({runs} run{'' if runs == 1 else 's'})", fontsize=9)
        ax.set_xlabel("Generation")
        ax.set_ylim(-5, 105)
        gens = sorted(sub["generation"].unique())
        ax.set_xticks(gens)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("Success (%)")
    for ax in list(axes.flat)[len(tasks):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="best")
    fig.suptitle("Bands: Wilson 95% CI, runs pooled", fontsize=8)
    return save(fig, data, out, name)


def save(fig: Figure, data: pd.DataFrame | None, out: Path, name: str) -> dict[str, Path]:
    """Write NAME.png, NAME.pdf and (when ``data`` is given) NAME.csv, the plotted numbers."""
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=150)
        written[p.name] = p
    if data is not None:
        p = out / f"{name}.csv"
        data.to_csv(p, index=False, float_format="%.4f")
        written[p.name] = p
    return written
