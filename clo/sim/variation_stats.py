"""Count the variation dimensions of a task's cases, without building the simulator.

A case's variation record is its layout's ``meta["variation"]`` (layout family, counter segment,
object categories, fixture variant, hinge side, handle type, where they apply) plus the appearance
dimensions of :func:`clo.sim.appearance.draw_style` (style, texture family, light set-up). The layout comes
from the task's ``KitchenEnv.layout_for(case)``, which samples it from the case seed alone.
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Iterable

from clo.sim.appearance import draw_style
from clo.sim.cases import Case, make_cases
from clo.sim.registry import TASKS, get_task
from clo.sim.spec import Layout


def layout_for(case: Case) -> Layout:
    """The case's Layout from its task's ``KitchenEnv.layout_for`` (no simulator is built)."""
    return get_task(case.task).env_class().layout_for(case)


def case_variation(case: Case, layout: Layout) -> dict:
    """The case's whole variation record: the layout's ``meta["variation"]``, then appearance's."""
    return {**layout.meta["variation"], **draw_style(case).variation()}


def count_variations(records: Iterable[dict]) -> dict[str, dict[str, int]]:
    """{dimension: {value: count}}; a list value (object_category) counts each of its elements.

    Dimensions keep their order of first appearance; values are sorted by name.
    """
    counts: dict[str, Counter] = {}
    for record in records:
        for key, value in record.items():
            values = value if isinstance(value, list) else [value]
            counts.setdefault(key, Counter()).update(str(v) for v in values)
    return {key: dict(sorted(c.items())) for key, c in counts.items()}


def task_stats(task: str, n: int, split: str = "train", start: int = 0) -> dict[str, dict[str, int]]:
    """Variation counts over the task's cases ``start .. start + n - 1`` of ``split``."""
    cases = make_cases(task, split, n, start=start)
    return count_variations(case_variation(c, layout_for(c)) for c in cases)


def stats(tasks: list[str], n: int, split: str = "train", start: int = 0) -> dict:
    """The stats report: the case range and, per task, its variation counts."""
    return {"split": split, "start": start, "cases": n,
            "tasks": {t: task_stats(t, n, split, start) for t in tasks}}


def resolve_tasks(name: str) -> list[str]:
    """``all`` -> every registered task; otherwise the one named task (KeyError if unknown)."""
    if name == "all":
        return list(TASKS)
    get_task(name)
    return [name]
