"""The sweep table as a figure: one row per cell, its Test success with the Wilson 95% interval."""

from __future__ import annotations

from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .figures import save
from .render import Table
from .sweep_table import ALL_RUNS


def factor_columns(t: Table) -> list[str]:
    """The sweep table's factors: its CSV columns before ``runs``."""
    cols = list(t.data.columns)
    return cols[:cols.index("runs")]


def sweep_figure(t: Table, out: Path) -> dict[str, Path]:
    """Write NAME.png and NAME.pdf beside the sweep table ``t``; {} when it has no cells."""
    data = t.data
    if data.empty:
        return {}
    keys = factor_columns(t)
    colour_by = keys[0] if keys else None
    palette = {v: f"C{i % 10}" for i, v in enumerate(dict.fromkeys(data[colour_by]))} if colour_by else {}
    records = data.to_dict("records")
    labels = [", ".join(f"{k}={r[k]}" for k in keys) or ALL_RUNS for r in records]
    width = 4.8 + 0.07 * max(len(label) for label in labels)  # the labels sit beside the axes
    fig = Figure(figsize=(width, 1.2 + 0.42 * len(data)), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for y, r in enumerate(records):
        pct, lo, hi = r["test_pct"], r["test_ci_lo"], r["test_ci_hi"]
        colour = palette.get(r[colour_by], "C0") if colour_by else "C0"
        # max(0, ...): at 0/N or N/N the Wilson bound equals the rate up to rounding
        ax.errorbar([pct], [y], xerr=[[max(0.0, pct - lo)], [max(0.0, hi - pct)]], fmt="o", color=colour, capsize=3)
        ax.annotate(f"{r['test_successes']}/{r['test_n']} ({r['runs']} run{'' if r['runs'] == 1 else 's'})",
                    (hi, y), xytext=(6, 0), textcoords="offset points", va="center", fontsize=8)
    ax.set_yticks(range(len(data)), labels, fontsize=8)
    ax.set_ylim(len(data) - 0.5, -0.5)
    ax.set_xlim(-2, 125)
    ax.set_xticks(range(0, 101, 20))
    ax.set_xlabel("Test success (%), Wilson 95% interval")
    ax.grid(axis="x", alpha=0.3)
    fig.suptitle(t.caption, fontsize=9)
    return save(fig, None, out, t.name)
