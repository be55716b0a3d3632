"""Demo analysis: keyframes, the interaction point, and which perceived target explains the motion.

The synthesizer looks for the scene element relative to which the demonstrated waypoints are
most consistent across demos; that element becomes the policy's target, and the waypoints are
stored as offsets from it, so the policy reacts to where the target is in a new case.
"""
from __future__ import annotations

import numpy as np

from clo.agents.synth.demos import Demo
from clo.agents.synth.templates import perception

EXCLUDED_CLASSES = {"robot", "floor", "world"}


def rdp(points: np.ndarray, tol: float) -> list[int]:
    """Ramer-Douglas-Peucker simplification; returns kept indices (first and last included)."""
    def rec(i: int, j: int) -> list[int]:
        if j <= i + 1:
            return [i]
        a, b = points[i], points[j]
        ab = b - a
        n = np.linalg.norm(ab)
        seg = points[i + 1:j]
        if n < 1e-9:
            d = np.linalg.norm(seg - a, axis=1)
        else:
            d = np.linalg.norm(np.cross(seg - a, ab / n), axis=1)
        k = int(np.argmax(d))
        if d[k] > tol:
            return rec(i, i + 1 + k) + rec(i + 1 + k, j)
        return [i]
    return rec(0, len(points) - 1) + [len(points) - 1]


def interaction_index(demo: Demo, keyframes: list[int]) -> tuple[int, str]:
    """Keyframe where the robot starts acting on something: grasp, else contact, else lowest point."""
    cmd = demo.gripper_cmd
    closes = np.nonzero((cmd[1:] > 0) & (cmd[:-1] <= 0))[0]
    final_len = np.linalg.norm(demo.eef[keyframes[-1]] - demo.eef[keyframes[-2]])
    if len(closes):
        t, why = int(closes[0]) + 1, "gripper closes"
    elif len(keyframes) >= 3 and final_len > 0.05:
        return len(keyframes) - 2, f"start of the final straight motion ({final_len:.2f} m)"
    elif demo.contact is not None and demo.contact.any():
        c = demo.contact
        # onset of the contact that lasts to the end, else of the first contact
        run_start = (len(c) - int(np.argmax(~c[::-1])) if (~c).any() else 0) if c[-1] else int(np.argmax(c))
        t, why = int(run_start), "onset of the last gripper contact"
    else:
        t, why = int(keyframes[int(np.argmin(demo.eef[keyframes, 2]))]), "lowest keyframe"
    k = min(range(1, len(keyframes)), key=lambda i: abs(keyframes[i] - t))
    return k, why


def label_candidates(demos: list[Demo]) -> list[dict]:
    seen: dict[tuple, int] = {}
    for d in demos:
        table = {r["id"]: r for r in d.obs0["geom_table"]}
        for cam in perception.AGENT_CAMERAS:
            ids, counts = np.unique(d.obs0[cam + "_segmentation"], return_counts=True)
            for gid, n in zip(ids, counts):
                row = table.get(int(gid))
                if row and row["class"] not in EXCLUDED_CLASSES:
                    key = (row["class"], row["part"])
                    seen[key] = seen.get(key, 0) + int(n)
    return [{"mode": "label", "class": c, "part": p} for (c, p) in sorted(seen)]


def colour_candidates(demos: list[Demo], k: int, seed: int) -> list[dict]:
    pix = np.concatenate([d.obs0[cam + "_image"].reshape(-1, 3) for d in demos for cam in perception.AGENT_CAMERAS])
    rng = np.random.default_rng(seed)
    pix = pix[rng.choice(len(pix), size=min(len(pix), 20000), replace=False)].astype(float)
    centres = pix[rng.choice(len(pix), size=k, replace=False)]
    for _ in range(15):  # plain k-means
        lab = np.argmin(((pix[:, None] - centres[None]) ** 2).sum(-1), axis=1)
        centres = np.array([pix[lab == j].mean(0) if (lab == j).any() else centres[j] for j in range(k)])
    return [{"mode": "colour", "rgb": [round(float(x), 1) for x in c], "tol": 22.0} for c in centres]


def score_target(spec: dict, demos: list[Demo], waypoints: list[np.ndarray], z_prior: float,
                 locality: float = 0.35) -> tuple[float, list]:
    """Spread across demos of the waypoint offsets from this target (lower is better)."""
    located = []
    for d, wps in zip(demos, waypoints):
        p = perception.locate(d.obs0, spec, z_prior=z_prior)
        if p is None or np.linalg.norm(p - wps[1]) > locality:
            return float("inf"), []
        located.append(p)
    offsets = np.array([wps - p for wps, p in zip(waypoints, located)])  # (demos, waypoints, 3)
    return float(offsets.std(axis=0).sum(axis=-1).mean()), located


def segment_speed(demo: Demo, t0: int, t1: int) -> float:
    if t1 <= t0:
        return 0.0
    v = np.linalg.norm(np.diff(demo.eef[t0:t1 + 1], axis=0), axis=1)
    return float(np.quantile(v, 0.9)) if len(v) else 0.0
