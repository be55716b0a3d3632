"""A run's last words for a person, read from its records (run.json, results.parquet, the
generations' candidates and packages): per generation its Train and Validation successes and what
changed, Test x/N with its Wilson interval for the first executable and the selected generation,
the run directory and the commands that come next. run.json keeps the summary itself."""
from __future__ import annotations

import difflib
import json
from pathlib import Path

from clo.job.records import NO_EXECUTABLE, read_results, read_run_json
from clo.method.candidates import Candidate, improvement_parent


def last_words(run_dir: Path) -> str:
    run_dir = Path(run_dir)
    info = read_run_json(run_dir) or {}
    path = run_dir / "results.parquet"
    rows = read_results(path).to_dict("records") if path.exists() else []
    lines = [headline(info)]
    lines += generation_table(run_dir, rows)
    lines += test_lines(info, rows)
    lines += [f"Run directory: {run_dir}",
              f"Next: python -m multirun_analysis {run_dir} --html    (tables and a report of this run)",
              f"      python -m multirun_analysis.videos {run_dir}    (its Test episodes as videos)"]
    return "\n".join(lines)


def headline(info: dict) -> str:
    what = ", ".join(f"{k}={info[k]}" for k in ("method", "obs", "ref", "model", "replicate") if info.get(k) is not None)
    outcome = str(info.get("outcome") or info.get("status") or "unknown").replace("_", " ")
    return f"{info.get('task', '?')} ({what}): {outcome}"


def count(rows: list[dict], generation: int, split: str) -> tuple[int, int]:
    chosen = [r for r in rows if r["generation"] == generation and r["split"] == split]
    return sum(bool(r["success"]) for r in chosen), len(chosen)


def generation_table(run_dir: Path, rows: list[dict]) -> list[str]:
    """One line per generation that ran on Train or Validation."""
    generations = sorted({int(r["generation"]) for r in rows if r["split"] in ("train", "val")})
    if not generations:
        return []
    changes = what_changed(run_dir, generations)
    out = [f"  {'gen':>3}  {'Train':>7}  {'Validation':>10}  what changed"]
    for g in generations:
        train, val = count(rows, g, "train"), count(rows, g, "val")
        out.append(f"  {g:>3}  {fraction(*train):>7}  {fraction(*val) if val[1] else '-':>10}  {changes.get(g, '')}")
    return out


def fraction(successes: int, n: int) -> str:
    return f"{successes}/{n}"


def test_lines(info: dict, rows: list[dict]) -> list[str]:
    """Test x/N with its 95% Wilson interval, for the first executable and the selected generation."""
    from multirun_analysis.stats import fmt_interval, wilson

    if info.get("outcome") == NO_EXECUTABLE:
        s, n = count(rows, 0, "test")
        return [f"  Test: {s}/{n} (no executable policy within the budget; the tables count it so)"]
    first, selected = info.get("first_executable_generation"), info.get("selected_generation")
    labels = {first: "first executable", selected: "selected"} if first != selected else \
        {selected: "first executable and selected"}
    out = []
    for g, label in labels.items():
        s, n = count(rows, g, "test") if g is not None else (0, 0)
        if n:
            out.append(f"  Test, {label} (generation {g}): {s}/{n}, 95% Wilson interval {fmt_interval(*wilson(s, n))}%")
    return out


def what_changed(run_dir: Path, generations: list[int]) -> dict[int, str]:
    """Per generation: where its package came from (the method's improvement parent, from the
    earlier candidates) and the lines that changed against it; attempts beyond the first."""
    out, candidates = {}, []
    for g in generations:
        gen_dir = run_dir / "generations" / f"g{g:02d}"
        parent = improvement_parent(candidates) if candidates else None
        text = (f"from generation {parent.generation}: "
                + diff_summary(run_dir / "generations" / f"g{parent.generation:02d}" / "policy", gen_dir / "policy")
                if parent else "first policy" if g == 1 else "written anew (nothing had executed)")
        path = gen_dir / "candidate.json"
        if not path.exists():
            break
        cand = Candidate(**json.loads(path.read_text()))
        candidates.append(cand)
        out[g] = text + (f"; {cand.attempts} attempts" if cand.attempts > 1 else "") + \
            ("" if cand.executable else "; not executable")
    return out


def diff_summary(old: Path, new: Path) -> str:
    """``policy.py +3 -1`` (one file), ``2 files, +5 -2``, or ``unchanged``."""
    names = sorted({p.relative_to(d).as_posix() for d in (old, new) if d.is_dir() for p in d.rglob("*")
                    if p.is_file() and "__pycache__" not in p.parts})
    changed, added, removed = [], 0, 0
    for name in names:
        a, b = (_lines(d / name) for d in (old, new))
        if a != b:
            diff = list(difflib.unified_diff(a, b, lineterm="", n=0))
            changed.append(name)
            added += sum(1 for d in diff if d.startswith("+") and not d.startswith("+++"))
            removed += sum(1 for d in diff if d.startswith("-") and not d.startswith("---"))
    if not changed:
        return "unchanged"
    return f"{changed[0] if len(changed) == 1 else f'{len(changed)} files'}, +{added} -{removed}"


def _lines(path: Path) -> list[str]:
    try:
        return path.read_text().splitlines() if path.exists() else []
    except UnicodeDecodeError:
        return [path.read_bytes().hex()]
