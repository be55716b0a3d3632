"""A small table model written as Markdown, LaTeX (booktabs) and CSV."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from .stats import fmt_interval, wilson

CHECK = "\u2713"

_LATEX_ESCAPES = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
}
_LATEX_SYMBOLS = {
    CHECK: r"$\checkmark$", "\u00b1": r"$\pm$", "\u0394": r"$\Delta$", "\u2192": r"$\to$", "\u2212": r"$-$",
}
_COUNT = re.compile(r" \((\d+/\d+)\)")


@dataclass(frozen=True)
class CellSource:
    """Where one table cell's number comes from: the runs and the results rows counted."""

    row: str
    column: str
    run_ids: tuple[str, ...]
    rows: int


def cell_source(row: str, column: str, runs: pd.DataFrame) -> CellSource:
    """The provenance of a cell computed from ``runs`` (per-run counts: ``run_id`` and ``n``)."""
    ids = tuple(sorted({str(r) for r in runs["run_id"]})) if len(runs) else ()
    return CellSource(row, column, ids, int(runs["n"].sum()) if len(runs) else 0)


@dataclass
class Table:
    """Display cells (strings) for .md/.tex plus a numeric frame for .csv."""

    name: str                 # file stem, e.g. "table1_source"
    caption: str
    header: list[str]
    rows: list[list[str]]
    data: pd.DataFrame        # written as CSV
    align: str = ""           # one of l/c/r per column; default: first l, rest r
    rules_before: set[int] = field(default_factory=set)  # \midrule before these rows
    notes: list[str] = field(default_factory=list)
    extra_csv: dict[str, pd.DataFrame] = field(default_factory=dict)  # stem -> frame
    number: str = ""          # "I", "II", ...: Markdown title "Table I: caption"
    cells: list[CellSource] = field(default_factory=list)  # provenance of the cells (cells.csv)
    companions: list[Table] = field(default_factory=list)  # small tables written beside this one
    row_keys: list[str] = field(default_factory=list)  # each row's name in ``cells`` (default: found from its cells)

    def alignment(self) -> str:
        return self.align or "l" + "r" * (len(self.header) - 1)


def pct(successes: float, n: float) -> float:
    return 100.0 * successes / n if n else math.nan


def fmt_pct(value: float) -> str:
    return "" if value is None or math.isnan(value) else f"{value:.1f}"


def fmt_count(successes: int, n: int) -> str:
    return f"{int(successes)}/{int(n)}"


def fmt_pct_count(successes: int, n: int) -> str:
    """``"56.7 (17/30)"``."""
    return f"{fmt_pct(pct(successes, n))} ({fmt_count(successes, n)})"


def with_interval(text: str, successes: int, n: int) -> str:
    """``text`` followed by the Wilson 95% interval of ``successes``/``n``: ``"... [39, 73]"``."""
    ci = fmt_interval(*wilson(successes, n))
    return f"{text} {ci}" if ci and text else text


def fmt_pct_count_ci(successes: int, n: int) -> str:
    """``"56.7 (17/30) [39, 73]"``."""
    return with_interval(fmt_pct_count(successes, n), successes, n)


def fmt_delta(value: float) -> str:
    if value is None or math.isnan(value):
        return ""
    text = f"{value:+.1f}"
    return "0.0" if text in ("+0.0", "-0.0") else text


def latex_escape(text: str) -> str:
    out = "".join(_LATEX_ESCAPES.get(ch, ch) for ch in text)
    for sym, tex in _LATEX_SYMBOLS.items():
        out = out.replace(sym, tex)
    return out


def to_markdown(t: Table) -> str:
    def cell(x: str) -> str:
        return x.replace("|", "\\|")

    marks = {"l": ":---", "c": ":---:", "r": "---:"}
    title = f"Table {t.number}: {t.caption}" if t.number else t.caption
    lines = [f"**{title}**", ""]
    lines.append("| " + " | ".join(cell(h) for h in t.header) + " |")
    lines.append("|" + "|".join(marks.get(a, "---") for a in t.alignment()) + "|")
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in t.rows]
    if t.notes:
        for n in t.notes:
            lines += ["", n]
    return "\n".join(lines) + "\n"


def to_latex(t: Table) -> str:
    def line(cells: list[str]) -> str:
        return " & ".join(_COUNT.sub(r"~(\1)", latex_escape(c)) for c in cells) + r" \\"

    out = [
        "% written by multirun_analysis; needs \\usepackage{booktabs} and amssymb (\\checkmark)",
        r"\begin{table*}[tp]",
        r"\centering",
        rf"\caption{{{latex_escape(t.caption)}}}",
        rf"\label{{tab:{t.name}}}",
        r"\footnotesize",
        rf"\begin{{tabular}}{{@{{}}{t.alignment()}@{{}}}}",
        r"\toprule",
        line(t.header),
        r"\midrule",
    ]
    for i, row in enumerate(t.rows):
        if i in t.rules_before and i > 0:
            out.append(r"\midrule")
        out.append(line(row))
    out += [r"\bottomrule", r"\end{tabular}"]
    if t.notes:
        out.append(r"\par\smallskip")
        out.append(r"{\footnotesize " + " ".join(latex_escape(n) for n in t.notes) + "}")
    out.append(r"\end{table*}")
    return "\n".join(out) + "\n"


def write_table(t: Table, out: Path) -> dict[str, Path]:
    """Write ``NAME.md``, ``NAME.tex``, ``NAME.csv`` (and extra CSVs); return name -> path."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {ext: out / f"{t.name}.{ext}" for ext in ("md", "tex", "csv")}
    paths["md"].write_text(to_markdown(t), encoding="utf-8")
    paths["tex"].write_text(to_latex(t), encoding="utf-8")
    t.data.to_csv(paths["csv"], index=False, float_format="%.4f")
    written = {p.name: p for p in paths.values()}
    for stem, frame in t.extra_csv.items():
        p = out / f"{stem}.csv"
        frame.to_csv(p, index=False, float_format="%.4f")
        written[p.name] = p
    for companion in t.companions:
        written.update(write_table(companion, out))
    return written


def cells_frame(tables: list[Table]) -> pd.DataFrame:
    """cells.csv: one row per table cell with the run ids (sorted, ``;``-joined) and the count of
    results rows behind it; companions included."""
    records = []
    for t in tables:
        for c in t.cells:
            records.append({"table": t.name, "row": c.row, "column": c.column, "run_ids": ";".join(c.run_ids),
                            "runs": len(c.run_ids), "rows": c.rows})
        if t.companions:
            records += cells_frame(t.companions).to_dict("records")
    return pd.DataFrame(records, columns=["table", "row", "column", "run_ids", "runs", "rows"])
