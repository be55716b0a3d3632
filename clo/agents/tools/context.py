"""Text the prompts are filled with, built from the workspace only (never from Test).

``demo_summary``     demos/demos.hdf5: layout, per-demo length, instruction, gripper switches,
                     first contact, a short subsampled trace of end-effector position and actions
``policy_code``      the files of policy/ (the candidate being revised)
``history_summary``  feedback/history.json: Train and Validation rates per earlier generation
``train_feedback``   feedback/gNN/train_episodes.json + train_traces.npz: outcomes, errors,
                     tracebacks, phases, short traces
``train_frames``     feedback/gNN/frames/*.png: Train key frames (path + caption), failures first;
                     ``frame_content`` turns them into OpenAI-style image content parts
``val_summary``      feedback/gNN/val_summary.json: aggregate success count only
``archive_listing``  archive/ (read-only references), when present
"""
from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from clo.protocols import Workspace


def _fmt(v, nd: int = 3) -> str:
    a = np.asarray(v, dtype=float).ravel()
    return "[" + ", ".join(f"{x:.{nd}f}" for x in a) + "]"


def _cut(text: str, n: int) -> str:
    return text if len(text) <= n else text[:n] + f" ... [{len(text) - n} more characters]"


def _switches(g: np.ndarray) -> list[tuple[int, str]]:
    s = np.sign(g)
    return [(int(i), "close" if s[i] > 0 else "open") for i in range(1, len(s)) if s[i] != s[i - 1] and s[i] != 0]


def demo_summary(ws: Workspace, samples: int = 8, max_demos: int = 10, tools: bool = True) -> str:
    """``tools=False``: for a reader without ``run_python`` (the online baseline)."""
    import h5py

    path = ws.demos
    if not path.exists():
        return "(no demonstrations in this workspace)"
    with h5py.File(path, "r") as f:
        data = f["data"]
        names = sorted(data.keys(), key=lambda k: int(k.split("_")[-1]) if k.split("_")[-1].isdigit() else 0)
        lines = [f"File `demos/demos.hdf5` (robomimic layout): {len(names)} successful demonstrations "
                 f"`data/demo_0` ... `data/demo_{len(names) - 1}`."]
        if not names:
            return "\n".join(lines)
        lines += _demo_layout(names[0], data[names[0]], tools)
        lines.append("")
        for name in names[:max_demos]:
            lines += _demo_trace(name, data[name], samples)
        if len(names) > max_demos:
            lines.append(f"(... {len(names) - max_demos} more demos, same layout)")
    return "\n".join(lines)


def _demo_layout(name: str, d0, tools: bool) -> list[str]:
    """The datasets and attributes of the first demo, and the scene instances it labels."""
    import h5py

    lines = [f"Datasets of `{name}` (per step unless the first dimension is 1 = step 0 only):"]
    for k in sorted(d0.keys()):
        if isinstance(d0[k], h5py.Dataset):
            lines.append(f"- `{k}` {d0[k].shape} {d0[k].dtype}")
    if "obs" in d0:
        lines.append("- `obs/<field>`: " + ", ".join(f"`{k}` {d0['obs'][k].shape}" for k in sorted(d0["obs"].keys())))
    attrs = [k for k in d0.attrs.keys()]
    if attrs:
        lines.append("Attributes per demo: " + ", ".join(f"`{k}`" for k in attrs)
                     + (" (`ep_meta` and `geom_table` are JSON; read them with run_python)." if tools else "."))
    if "geom_table" in d0.attrs:
        try:
            table = json.loads(d0.attrs["geom_table"])
            inst = sorted({f"{r.get('instance')} ({r.get('class')})" for r in table if isinstance(r, dict)})
            lines.append(_cut(f"Scene instances in `{name}` geom_table ({len(table)} geoms): " + ", ".join(inst), 1500))
        except (ValueError, TypeError):
            pass
    return lines


def _demo_trace(name: str, d, samples: int) -> list[str]:
    """One demo: length, instruction, gripper switches, first contact, a subsampled trace."""
    acts = np.asarray(d["actions"]) if "actions" in d else np.zeros((0, 12))
    T = len(acts)
    obs = d["obs"] if "obs" in d else {}
    meta = {}
    try:
        meta = json.loads(d.attrs.get("ep_meta", "{}"))
    except (ValueError, TypeError):
        pass
    head = f"### {name}: {T} steps"
    if meta.get("instruction"):
        head += f", instruction: {meta['instruction']!r}"
    lines = [head]
    if T == 0:
        return lines
    sw = _switches(acts[:, 6]) if acts.shape[1] > 6 else []
    if sw:
        lines.append("gripper command switches: " + ", ".join(f"{w} at step {i}" for i, w in sw))
    if "contact_gripper" in obs:
        c = np.flatnonzero(np.asarray(obs["contact_gripper"]))
        lines.append(f"gripper contact: {'first at step ' + str(int(c[0])) + f', {len(c)} steps in total' if len(c) else 'never'}")
    eef = np.asarray(obs["robot0_eef_pos"]) if "robot0_eef_pos" in obs else None
    rel = np.asarray(obs["robot0_base_to_eef_pos"]) if "robot0_base_to_eef_pos" in obs else None
    idx = sorted(set(np.linspace(0, T - 1, samples).round().astype(int).tolist()) | {i for i, _ in sw})
    lines.append("step | eef_pos (world) | base_to_eef_pos | action[0:3] | action[6]")
    for i in idx:
        lines.append(f"{i} | {_fmt(eef[i]) if eef is not None and i < len(eef) else '-'} | "
                     f"{_fmt(rel[i]) if rel is not None and i < len(rel) else '-'} | "
                     f"{_fmt(acts[i, :3], 2)} | {acts[i, 6]:+.0f}")
    return lines


def policy_code(ws: Workspace, max_chars: int = 40000) -> str:
    out, total = [], 0
    files = sorted(p for p in ws.policy_dir.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    for p in files:
        rel = p.relative_to(ws.root)
        try:
            text = p.read_text()
        except UnicodeDecodeError:
            out.append(f"--- {rel} (binary, {p.stat().st_size} bytes)")
            continue
        if total + len(text) > max_chars:
            out.append(f"--- {rel} ({len(text)} characters; not shown: read it with read_file)")
            continue
        total += len(text)
        lang = "python" if p.suffix == ".py" else ""
        out.append(f"--- {rel}\n```{lang}\n{text.rstrip()}\n```")
    return "\n".join(out) if out else "(policy/ is empty)"


def history_summary(ws: Workspace) -> str:
    rows = ws.history()
    if not rows:
        return "(no earlier generations)"
    lines = ["generation | executable | Train | Validation"]
    for r in rows:
        lines.append(f"{r.get('generation')} | {r.get('executable')} | {r.get('train_successes')}/{r.get('train_episodes')}"
                     f" | {r.get('val_successes')}/{r.get('val_episodes')}")
    return "\n".join(lines)


def feedback_generation(ws: Workspace, kind: str) -> int | None:
    """Which feedback/gNN the session reads: the parent for improve, the current one for repair."""
    try:
        cur = ws.current()
    except (OSError, ValueError):
        cur = {}
    g = cur.get("revise_from") if kind == "improve" else cur.get("generation", cur.get("revise_from"))
    if g is None:
        gens = sorted(int(p.name[1:]) for p in ws.feedback_dir.glob("g[0-9]*") if p.name[1:].isdigit())
        g = gens[-1] if gens else None
    return int(g) if g is not None else None


def train_feedback(ws: Workspace, generation: int | None, samples: int = 10, tb_chars: int = 2500) -> str:
    if generation is None:
        return "(no Train feedback yet)"
    d = ws.feedback(generation)
    p = d / "train_episodes.json"
    if not p.exists():
        return f"(no Train feedback in feedback/g{generation:02d})"
    episodes = json.loads(p.read_text())
    n_ok = sum(bool(e.get("success")) for e in episodes)
    lines = [f"Train, generation {generation}: {n_ok}/{len(episodes)} episodes succeeded "
             f"(files: feedback/g{generation:02d}/train_episodes.json, train_traces.npz)."]
    n_frames = sum(len(e.get("frames") or []) for e in episodes)
    if n_frames:
        lines.append(f"Key frames: {n_frames} PNGs in feedback/g{generation:02d}/frames/ (first step, first gripper "
                     "contact or phase changes, last step; the cameras side by side), listed per episode under "
                     "`frames` in train_episodes.json.")
    shown_tb: set[str] = set()
    for e in episodes:
        s = (f"- case {e.get('case_id')}: {'SUCCESS' if e.get('success') else 'failure'}, "
             f"{e.get('steps')}/{e.get('horizon')} steps")
        if e.get("error_kind") or e.get("error"):
            s += f", error [{e.get('error_kind')}] at step {e.get('error_step')}: {_cut(str(e.get('error')), 300)}"
        if e.get("phase_sequence"):
            s += f"; phases: {' -> '.join(map(str, e['phase_sequence']))} (last: {e.get('last_phase')})"
        lines.append(s)
        tb = (e.get("traceback") or "").strip()
        if tb and tb not in shown_tb and len(shown_tb) < 3:
            shown_tb.add(tb)
            lines.append("  traceback:\n```\n" + (tb if len(tb) <= tb_chars else "..." + tb[-tb_chars:]) + "\n```")
    traces = d / "train_traces.npz"
    if traces.exists():
        lines.append("")
        lines.append("Short traces (subsampled; the npz holds every step as case_<id>_<name>):")
        with np.load(traces, allow_pickle=False) as z:
            for e in episodes:
                cid = e.get("case_id")
                get = lambda n: z[f"case_{cid}_{n}"] if f"case_{cid}_{n}" in z.files else None  # noqa: E731
                acts, eef, grip, cont, phase = (get(n) for n in ("actions", "eef_pos", "gripper_qpos",
                                                                  "contact_gripper", "phase"))
                T = len(acts) if acts is not None else 0
                if T == 0:
                    continue
                lines.append(f"case {cid} ({'success' if e.get('success') else 'failure'}): "
                             "step | phase | eef_pos | gripper_qpos | contact | action[0:3] | action[6]")
                for i in sorted(set(np.linspace(0, T - 1, samples).round().astype(int).tolist())):
                    lines.append(f"  {i} | {phase[i] if phase is not None and i < len(phase) else ''} | "
                                 f"{_fmt(eef[i]) if eef is not None and i < len(eef) else '-'} | "
                                 f"{_fmt(grip[i]) if grip is not None and i < len(grip) else '-'} | "
                                 f"{int(cont[i]) if cont is not None and i < len(cont) else '-'} | "
                                 f"{_fmt(acts[i, :3], 2)} | {acts[i, 6]:+.2f}")
    return "\n".join(lines)


def train_frames(ws: Workspace, generation: int | None, limit: int | None = None) -> list[dict]:
    """The Train key frames of feedback/gNN (``train_episodes.json``'s ``frames`` index): dicts
    with ``path`` (absolute), ``file`` (relative to the workspace), ``caption``, ``case_id``,
    ``kind``, ``step``, ``camera``, ``success``. Failed episodes first, each episode's frames in
    step order; at most ``limit``. Empty when the generation has none (text-only agent option,
    an obs option without RGB, or no Train feedback)."""
    if generation is None:
        return []
    d = ws.feedback(generation)
    try:
        episodes = json.loads((d / "train_episodes.json").read_text())
    except (OSError, ValueError):
        return []
    out = []
    for e in sorted(episodes, key=lambda e: bool(e.get("success"))):  # stable: case order kept
        for f in e.get("frames") or []:
            path = d / str(f.get("file", ""))
            if not path.is_file():
                continue
            outcome = "success" if e.get("success") else "failure"
            caption = (f"case {e.get('case_id')} ({outcome}), {f.get('kind')} frame, step {f.get('step')}; "
                       f"cameras left to right: {str(f.get('camera', '')).replace('+', ', ')} "
                       f"(feedback/g{generation:02d}/{f.get('file')})")
            out.append({"path": path, "file": str(path.relative_to(ws.root)), "caption": caption,
                        "case_id": e.get("case_id"), "kind": f.get("kind"), "step": f.get("step"),
                        "camera": f.get("camera"), "success": bool(e.get("success"))})
    return out if limit is None else out[:limit]


def png_data_url(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode()


def frame_content(frames: list[dict]) -> list[dict]:
    """OpenAI-style content parts for ``frames`` (``train_frames``): per frame a text caption and
    the PNG as an ``image_url`` data URL."""
    parts: list[dict] = []
    for f in frames:
        parts.append({"type": "text", "text": f["caption"]})
        parts.append({"type": "image_url", "image_url": {"url": png_data_url(f["path"])}})
    return parts


def val_summary(ws: Workspace, generation: int | None) -> str:
    """Validation reaches the agent as an aggregate only."""
    if generation is None:
        return "(no Validation result yet)"
    p = ws.feedback(generation) / "val_summary.json"
    if not p.exists():
        return f"(no Validation result for generation {generation})"
    v = json.loads(p.read_text())
    if not v.get("episodes"):
        return f"generation {generation}: no Validation episodes (not executed, or this protocol has none)"
    return f"generation {generation}: {v.get('successes')}/{v.get('episodes')} Validation episodes succeeded (aggregate only)"


def archive_listing(ws: Workspace, max_entries: int = 80, with_code: bool = False,
                    max_code_chars: int = 30000) -> str:
    """Files of archive/; ``with_code`` also inlines the .py files (text protocol: no read_file)."""
    if not ws.archive.exists():
        return ""
    entries, code, total = [], [], 0
    for p in sorted(ws.archive.rglob("*")):
        if "__pycache__" in p.parts or not p.is_file():
            continue
        rel = f"archive/{p.relative_to(ws.archive)}"
        entries.append(f"- {rel} ({p.stat().st_size} bytes)")
        if with_code and p.suffix == ".py" and total < max_code_chars:
            text = p.read_text(errors="replace")[: max_code_chars - total]
            total += len(text)
            code.append(f"--- {rel}\n```python\n{text.rstrip()}\n```")
        if len(entries) >= max_entries:
            entries.append("- ...")
            break
    if not entries:
        return "(the archive is empty)"
    return "\n".join(entries + ([""] + code if code else []))
