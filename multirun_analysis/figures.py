"""Fig. 3: Train and Validation success per generation, one panel per task (one pair of lines per
model and agent when several ran)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .catalog import agent_label, source_first
from .selection import source_candidates, without_probes

SPLITS: dict[str, str] = {"train": "Train", "val": "Validation"}
KEYS: list[str] = ["model", "agent", "model_label", "task", "split", "generation"]


def train_validation(df: pd.DataFrame) -> pd.DataFrame:
    """Per model and agent (``model``: model_id; ``model_label`` names both), task, split
    (train/val) and generation: successes, n, pct pooled over runs."""
    rows = without_probes(source_candidates(df, "iterative"))
    rows = rows[rows["split"].isin(list(SPLITS))].assign(model=lambda d: d["model_id"])
    if rows.empty:
        return pd.DataFrame(columns=[*KEYS, "successes", "n", "pct"])
    g = rows.groupby(KEYS, as_index=False).agg(successes=("success", "sum"), n=("success", "size"))
    g["successes"] = g["successes"].astype(int)
    g["pct"] = 100.0 * g["successes"] / g["n"]
    return g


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
                    ax.plot(line["generation"], line["pct"], marker="o", label=legend)
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("Generation")
        ax.set_ylim(-5, 105)
        gens = sorted(sub["generation"].unique())
        ax.set_xticks(gens)
        ax.grid(alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel("Success (%)")
    for ax in list(axes.flat)[len(tasks):]:
        ax.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="lower right")
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=150)
        written[p.name] = p
    p = out / f"{name}.csv"
    data.to_csv(p, index=False, float_format="%.4f")
    written[p.name] = p
    return written
