"""Reuse of archived implementations (ref=initial4|best4) by the offline synthesizer.

The archive holds frozen policy packages of the source tasks, each with its ``params.json``.
Revisions that Validation selected on a source task are recorded there as fix ids
(``params["fixes"]``, see :mod:`clo.agents.synth.revise`). For a new task the synthesizer first
writes its own parameter block from the demos, then inspects every archived implementation
(read-only) and decides, with no source-target mapping given, which to reuse:

* the first implementation (by name) with a phase program of the same structure (the same
  sequence of phase roles and gripper events) as one of the new programs lends its control
  settings: per phase the tolerances, gains, speeds, extensions and contact triggers, and the
  policy-wide stall, rotation-gain and retry settings. Geometry (offsets, orientations, targets)
  always comes from the new task's own demos;
* an implementation whose main structure matches the new one lends all its fixes, applied to the
  corresponding phases; one whose structure differs lends only the fixes that do not depend on the
  phase structure (wider search, a faster or longer last stroke, driving the base to waypoints
  beyond the arm's reach).

``initial4`` (first executable generations) and ``best4`` (Validation-selected ones) therefore
give different packages wherever the archived packages' settings differ. What each implementation
changed is kept in ``params["reused"]`` and the changelog.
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


#: a phase's control settings, as opposed to its geometry (offsets, orientations come from the
#: target's own demos)
CONTROL_KEYS = ("tol", "gain", "max_speed", "extend", "until_contact")
#: settings of the whole policy that an implementation of any structure lends
POLICY_KEYS = ("stall_window", "stall_tol", "rot_gain", "retries")


def programs(params: dict) -> list[dict]:
    """The phase programs of a parameter block: the main one, then its alternatives."""
    return [params] + list(params.get("alternatives", []))


def lend_controls(ref: dict, params: dict) -> list[str]:
    """Copy the control settings of ``ref``'s programs into the programs of ``params`` with the
    same phase structure (phase by phase), and ``ref``'s policy-wide settings; returns what
    changed ("reach_handle.tol 0.012 -> 0.018")."""
    changes = []
    for key in POLICY_KEYS:
        if key in ref and ref[key] != params.get(key):
            changes.append(f"{key} {params.get(key)} -> {ref[key]}")
            params[key] = ref[key]
    for prog in programs(params):
        match = next((r for r in programs(ref) if signature(r) == signature(prog)), None)
        for mine, theirs in zip(prog["phases"], (match or {}).get("phases", [])):
            for key in CONTROL_KEYS:
                if key in theirs and theirs[key] != mine.get(key):
                    changes.append(f"{mine['name']}.{key} {mine.get(key)} -> {theirs[key]}")
                    mine[key] = theirs[key]
    return changes


def reuse(params: dict, archive: Path, log) -> list[str]:
    """Apply archived implementations to ``params`` in place: the control settings of the first
    (by name) whose phase structure matches one of the new programs, and the revisions (fixes)
    each lends; returns the implementations used. ``params["reused"]`` says what each changed."""
    sig = signature(params)
    used, decisions = [], []
    implementations = read_implementations(archive)
    lender = next(((name, ref) for name, ref in implementations
                   if {signature(p) for p in programs(ref)} & {signature(p) for p in programs(params)}), None)
    lent = {lender[0]: lend_controls(lender[1], params)} if lender else {}
    for name, ref in implementations:
        fixes = list(ref.get("fixes", []))
        same = signature(ref) == sig
        lend = fixes if same else [f for f in fixes if f in GENERIC_FIXES]
        applied = []
        for fix in lend:
            mapped = _map_fix(fix, ref, params)
            if mapped is None:
                continue
            text = revise.apply_fix(params, mapped, 1)
            if text:
                applied.append(mapped)
        controls = lent.get(name, [])
        if applied or controls:
            used.append(name)
            params.setdefault("fixes", []).extend(f"{name}:{f}" for f in applied)
            params.setdefault("reused", {})[name] = [f"fix {f}" for f in applied] + controls
        decisions.append({"implementation": name, "same_phase_structure": same, "fixes_in_archive": fixes,
                          "reused": applied, "control_settings": controls,
                          "why": ("no revisions recorded (a first executable generation)" if not fixes else
                                  "same phase structure: all its revisions" if same else
                                  "different phase structure: structure-independent revisions only")})
    log({"step": "inspect_archive", "archive": str(archive), "decisions": decisions, "used": used})
    return used
