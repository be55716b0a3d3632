"""The Test cases of a run's frozen policy as a grid of outcomes (error and last phase of a failure)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from clo.job.records import NO_EXECUTABLE

from .run_data import read_json

TRACEBACK_LINES = 12  # the tail of a traceback shown under a failed case


@dataclass
class TestCase:
    case_id: str
    success: bool
    steps: int
    horizon: int
    error: str = ""
    error_kind: str = ""
    error_step: int | None = None
    last_phase: str = ""         # "" where the episode record has none
    traceback: str = ""


def test_rows(rows: pd.DataFrame) -> tuple[pd.DataFrame, int | None]:
    """The Test rows the tables count for this run (the ``selected`` flag; a run without flagged rows
    counts its generation-0 rows or, failing those, its latest generation's) and their generation."""
    test = rows[rows["split"] == "test"]
    if test.empty:
        return test, None
    flagged = test[test["selected"]]
    if flagged.empty:
        g = 0 if (test["generation"] == 0).any() else int(test["generation"].max())
        flagged = test[test["generation"] == g]
    return flagged, int(flagged["generation"].iloc[0])


def episode_records(run_dir: Path, generation: int | None) -> dict[str, dict[str, Any]]:
    """``test/gNN_episodes.json`` (``test/no_executable_policy_episodes.json`` for generation 0) by case id."""
    if generation is None:
        return {}
    name = f"{NO_EXECUTABLE}_episodes.json" if generation == 0 else f"g{generation:02d}_episodes.json"
    data = read_json(run_dir / "test" / name, [])
    return {str(e.get("case_id")): e for e in data if isinstance(e, dict)} if isinstance(data, list) else {}


def last_phase(record: dict[str, Any]) -> str:
    """The policy's last reported phase: the record's ``last_phase``, else its ``phase_sequence``'s last."""
    if record.get("last_phase"):
        return str(record["last_phase"])
    seq = record.get("phase_sequence") or []
    return str(seq[-1]) if seq else ""


def _tail(text: str) -> str:
    lines = str(text or "").rstrip().splitlines()
    return "\n".join(lines[-TRACEBACK_LINES:])


def _text(x: Any) -> str:
    return "" if x is None or (isinstance(x, float) and pd.isna(x)) else str(x)


def _int_or_none(x: Any) -> int | None:
    try:
        return None if x is None or pd.isna(x) else int(x)
    except (TypeError, ValueError):
        return None


def test_grid(run_dir: Path, rows: pd.DataFrame) -> tuple[list[TestCase], int | None]:
    """One ``TestCase`` per counted Test episode, ordered by case id, and the generation they ran."""
    test, generation = test_rows(rows)
    records = episode_records(run_dir, generation)
    cases = []
    for r in test.sort_values("case_id", key=lambda s: s.map(_case_key)).itertuples():
        rec = records.get(str(r.case_id), {})
        cases.append(TestCase(
            case_id=str(r.case_id), success=bool(r.success), steps=int(getattr(r, "steps", 0) or 0),
            horizon=int(getattr(r, "horizon", 0) or 0),
            error=_text(getattr(r, "error", "")) or _text(rec.get("error")),
            error_kind=_text(getattr(r, "error_kind", "")) or _text(rec.get("error_kind")),
            error_step=_int_or_none(rec.get("error_step")), last_phase=last_phase(rec),
            traceback=_tail(rec.get("traceback", ""))))
    return cases, generation


def _case_key(case_id: object) -> tuple[int, str]:
    text = str(case_id)
    return (int(text), "") if text.isdigit() else (0, text)
