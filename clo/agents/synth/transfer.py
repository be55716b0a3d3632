"""Reuse of archived implementations (ref=initial4|best4) by the offline synthesizer.

The archive holds frozen policy packages of the source tasks, each with its ``params.json``.
Revisions that Validation selected on a source task are recorded there as fix ids
(``params["fixes"]``, see :mod:`clo.agents.synth.revise`). For a new task the synthesizer first
writes its own parameter block from the demos, then inspects every archived implementation
(read-only) and decides, with no source-target mapping given, which to reuse:

* an implementation whose phase structure matches the new one (the same sequence of phase roles
  and gripper events) lends all its fixes, applied to the corresponding phases;
* one whose structure differs lends only the fixes that do not depend on the phase structure
  (wider search, a faster or longer last stroke, driving the base to waypoints beyond the arm's
  reach).

An implementation without fixes (every initial4 entry: a first executable generation) has
nothing to lend beyond what synthesis derives from the demos, and is recorded as inspected only.
"""
from __future__ import annotations

import json
from pathlib import Path

from clo.agents.synth import revise
from clo.archive import policy_path

#: fixes that mean the same whatever the phase structure
GENERIC_FIXES = ("widen_search", "faster_final", "extend_final", "drive_base")


def signature(params: dict) -> tuple:
    """Phase roles and gripper events, without target names: ``(("approach", -1, False), ...)``."""
    return tuple((p["name"].split("_", 1)[0], 1 if p["gripper"] > 0 else -1, bool(p["hold"]))
                 for p in params["phases"])


def read_implementations(archive: Path) -> list[tuple[str, dict]]:
    out = []
    for impl in sorted(Path(archive).iterdir()):
        p = policy_path(archive, impl.name) / "params.json"
        if impl.is_dir() and p.is_file():
            try:
                out.append((impl.name, json.loads(p.read_text())))
            except ValueError:
                continue
    return out


def _map_fix(fix: str, ref: dict, params: dict) -> str | None:
    """A fix of ``ref`` in terms of ``params`` (``loosen:<phase>`` goes to the phase at the same index)."""
    if not fix.startswith("loosen:"):
        return fix
    names = [p["name"] for p in ref["phases"]]
    name = fix.split(":", 1)[1]
    if name not in names or names.index(name) >= len(params["phases"]):
        return None
    return "loosen:" + params["phases"][names.index(name)]["name"]


def reuse(params: dict, archive: Path, log) -> list[str]:
    """Apply archived fixes to ``params`` in place; returns the implementations used."""
    sig = signature(params)
    used, decisions = [], []
    for name, ref in read_implementations(archive):
        fixes = list(ref.get("fixes", []))
        same = signature(ref) == sig
        lend = fixes if same else [f for f in fixes if f in GENERIC_FIXES]
        applied = []
        for fix in lend:
            mapped = _map_fix(fix, ref, params)
            if mapped is None:
                continue
            text = (revise.fix_loosen(params, 1, mapped.split(":", 1)[1]) if mapped.startswith("loosen:")
                    else revise.FIXES[mapped](params, 1))
            if text:
                applied.append(mapped)
        if applied:
            used.append(name)
            params.setdefault("fixes", []).extend(f"{name}:{f}" for f in applied)
        decisions.append({"implementation": name, "same_phase_structure": same, "fixes_in_archive": fixes,
                          "reused": applied,
                          "why": ("no revisions recorded (a first executable generation)" if not fixes else
                                  "same phase structure: all its revisions" if same else
                                  "different phase structure: structure-independent revisions only")})
    log({"step": "inspect_archive", "archive": str(archive), "decisions": decisions, "used": used})
    return used
