"""What a set of runs varied: each run's keys (identity, ``budget``/``split`` and every key of its
``.hydra/overrides.yaml``, valued from its ``config.json``) and the factors of the sweep table."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

from clo.job.records import CONFIG_FILE

from .catalog import OBS_ORDER, REF_ORDER, ordered, task_order
from .load import HYDRA_DIR

OVERRIDES = "overrides.yaml"
# Shown whenever they vary: a run's identity (model: the model id, e.g. openai/gpt-4.1 or synth).
ALWAYS: tuple[str, ...] = ("task", "obs", "ref", "model", "method")
# Shown when they vary and the keys before them (and the replicate) do not already imply them
# (agent=synth follows from model=synth; experiment=smoke's smoke_job from task, obs, ref, replicate).
OPTIONAL: tuple[str, ...] = ("agent", "budget", "split", "experiment")
# Pooled within a cell (the units that paired differences pair over), never factors.
POOLED: tuple[str, ...] = ("replicate", "seed")
# Override keys that change how a run executes or where it is launched, not what it computes.
NOT_FACTORS: tuple[str, ...] = ("hydra", "runtime", "resume")
BASELINES: dict[str, str] = {"ref": "none", "obs": "full"}
LEVEL_ORDERS: dict[str, tuple[str, ...]] = {"obs": OBS_ORDER, "ref": REF_ORDER}


def read_overrides(run_dir: Path) -> dict[str, str]:
    """``key -> value`` of a Hydra job's ``.hydra/overrides.yaml`` (``+``/``++`` dropped, deletions
    skipped); {} where it has none."""
    import yaml

    try:
        items = yaml.safe_load((run_dir / HYDRA_DIR / OVERRIDES).read_text(encoding="utf-8")) or []
    except (OSError, yaml.YAMLError):
        return {}
    out: dict[str, str] = {}
    for item in items if isinstance(items, list) else []:
        key, sep, value = str(item).partition("=")
        if sep and not key.startswith("~"):
            out[key.lstrip("+")] = value
    return out


def read_config(run_dir: Path) -> dict[str, object]:
    """The run's resolved config (``config.json``, written by clo) as dotted keys; {} where absent."""
    try:
        data = json.loads((run_dir / CONFIG_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return pd.json_normalize(data, sep=".").iloc[0].to_dict() if isinstance(data, dict) else {}


def _text(value: object) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


def _value(key: str, config: dict[str, object], overrides: dict[str, str]) -> str:
    """A key's value in one run: a config group's option name (``budget`` -> ``budget.name``), a
    dotted key's resolved value, else the override as typed."""
    for name in (f"{key}.name", f"{key}.option", key):
        if name in config:
            return _text(config[name])
    return overrides.get(key, "")


def _is_factor_key(key: str) -> bool:
    return key not in POOLED and key.split(".")[0].split("/")[0] not in NOT_FACTORS


def run_keys(df: pd.DataFrame) -> tuple[pd.DataFrame, list[str]]:
    """One row per run (``run_dir``) with every candidate key's value, and the candidate keys in
    the order the table shows them (``ALWAYS``, ``OPTIONAL``, then the other override keys sorted)."""
    runs = df.groupby("run_dir", sort=False).first().reset_index()
    records, swept = [], set()
    for r in runs.to_dict("records"):
        overrides, config = read_overrides(Path(r["run_dir"])), read_config(Path(r["run_dir"]))
        swept |= {k for k in overrides if _is_factor_key(k)}
        rec = {"run_dir": r["run_dir"], "model": str(r["model_id"]), "replicate": str(r["replicate"])}
        rec.update({k: str(r[k]) for k in (*ALWAYS, "agent", "experiment") if k != "model"})
        records.append((rec, config, overrides))
    extra = sorted(swept - set(ALWAYS) - set(OPTIONAL))
    keys = [*ALWAYS, *OPTIONAL, *extra]
    rows = []
    for rec, config, overrides in records:
        for key in ["budget", "split", *extra, "seed"]:
            rec[key] = _value(key, config, overrides)
        rows.append(rec)
    return pd.DataFrame(rows, columns=["run_dir", *keys, *POOLED]), keys


def _implied(runs: pd.DataFrame, key: str, by: list[str]) -> bool:
    """Whether ``key`` has one value per combination of ``by`` (it says nothing they do not)."""
    return bool((runs.groupby(by)[key].nunique() <= 1).all())


def factors(runs: pd.DataFrame, keys: list[str]) -> list[str]:
    """The keys that vary across ``runs``; an optional or override key only where the factors
    before it and the pooled keys do not imply it."""
    out: list[str] = []
    for key in keys:
        if runs[key].nunique() < 2:
            continue
        if key in ALWAYS or not _implied(runs, key, [*out, *POOLED]):
            out.append(key)
    return out


def _natural(value: str) -> tuple[int, float, str]:
    try:
        return 0, float(value), value
    except ValueError:
        return 1, 0.0, value


def levels(key: str, values: pd.Series) -> list[str]:
    """A factor's levels, its baseline first (``BASELINES``, else the first level): obs and ref in
    the paper's order, tasks source first, numbers by value, the rest alphabetically."""
    present = {str(v) for v in values}
    if key == "task":
        order = task_order(present)
    elif key in LEVEL_ORDERS:
        order = ordered(present, LEVEL_ORDERS[key])
    else:
        order = sorted(present, key=_natural)
    base = BASELINES.get(key, order[0])
    return [base, *[v for v in order if v != base]] if base in present else order


def constant_keys(runs: pd.DataFrame, keys: list[str]) -> dict[str, str]:
    """The identity keys every run shares (the table's note names them)."""
    return {k: str(runs[k].iloc[0]) for k in ALWAYS if k in keys and runs[k].nunique() == 1 and len(runs)}


SAFE = re.compile(r"[^A-Za-z0-9_.]+")


def column_name(key: str) -> str:
    """A key as part of a CSV column name (``hydra/launcher`` -> ``hydra_launcher``)."""
    return SAFE.sub("_", key)
