"""Demo analysis: keyframes, gripper events, anchors, and which perceived target explains them.

Each demo is cut into *anchors*: waypoints the end effector passes (before a grasp or release,
at it, the highest point of a carry, the end). Every anchor belongs to a *slot*: the target it
is relative to (the thing grasped, then the place it is released). For each slot the
synthesizer looks for the scene element (a GT-Geom label, else a colour) relative to which the
slot's anchors are most consistent across demos; the policy then moves relative to that
element as it perceives it in a new case.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from clo.agents.synth.demos import Demo
from clo.agents.synth.templates import perception

EXCLUDED_CLASSES = {"robot", "floor", "world"}


@dataclass
class Anchor:
    role: str                # pre | at | via | final
    t: int                   # demo step
    slot: int                # index of the target this waypoint is relative to
    gripper: float           # gripper command while moving to it
    event: str | None = None # close | open on arrival
    dwell: int = 0           # steps the demo waited after the event


def rdp(points: np.ndarray, tol: float) -> list[int]:
    """Ramer-Douglas-Peucker simplification; returns kept indices (first and last included)."""
    def rec(i: int, j: int) -> list[int]:
        if j <= i + 1:
            return [i]
        a, b = points[i], points[j]
        ab = b - a
        n = np.linalg.norm(ab)
        seg = points[i + 1:j]
        d = np.linalg.norm(seg - a, axis=1) if n < 1e-9 else np.linalg.norm(np.cross(seg - a, ab / n), axis=1)
        k = int(np.argmax(d))
        if d[k] > tol:
            return rec(i, i + 1 + k) + rec(i + 1 + k, j)
        return [i]
    return rec(0, len(points) - 1) + [len(points) - 1]


def gripper_events(cmd: np.ndarray) -> list[tuple[int, str]]:
    closed = cmd > 0
    return [(t, "close" if closed[t] else "open") for t in range(1, len(cmd)) if closed[t] != closed[t - 1]]


def interaction_index(demo: Demo, keyframes: list[int]) -> tuple[int, str]:
    """Without gripper events: the keyframe where the robot starts acting on something.

    A long final straight motion (a pull or push, > 10 cm) starts at the interaction; else, with
    contact sensing, the first keyframe at (or just before) the first gripper contact; else the
    start of a shorter final straight motion, else the lowest keyframe.
    """
    final_len = np.linalg.norm(demo.eef[keyframes[-1]] - demo.eef[keyframes[-2]])
    if len(keyframes) >= 3 and final_len > 0.10:
        return len(keyframes) - 2, f"start of the final straight motion ({final_len:.2f} m)"
    if demo.contact is not None and demo.contact.any():
        t = int(np.argmax(demo.contact))
        k = next((i for i in range(1, len(keyframes)) if keyframes[i] >= t - 2), len(keyframes) - 1)
        return (min(k, len(keyframes) - 2) if len(keyframes) > 2 else k), "first gripper contact"
    if len(keyframes) >= 3 and final_len > 0.05:
        return len(keyframes) - 2, f"start of the final straight motion ({final_len:.2f} m)"
    t, why = int(keyframes[int(np.argmin(demo.eef[keyframes, 2]))]), "lowest keyframe"
    return min(range(1, len(keyframes)), key=lambda i: abs(keyframes[i] - t)), why


def dwell_after(demo: Demo, t: int, moved: float = 0.01) -> int:
    d = np.linalg.norm(demo.eef[t:] - demo.eef[t], axis=1)
    far = np.nonzero(d > moved)[0]
    return int(far[0]) if len(far) else len(d)


def demo_anchors(demo: Demo) -> tuple[list[Anchor], str]:
    """Anchors of one demo and a short description of how they were found."""
    kf = rdp(demo.eef, tol=0.01)
    events = gripper_events(demo.gripper_cmd)
    grip = 1.0 if demo.gripper_cmd[0] > 0 else -1.0
    end = len(demo.eef) - 1
    if not events:
        k, why = interaction_index(demo, kf)
        pre = kf[k - 1] if k > 1 else max(0, kf[k] - 10)
        return [Anchor("pre", pre, 0, grip), Anchor("at", kf[k], 0, grip), Anchor("final", end, 0, grip)], why
    anchors, prev = [], 0
    for i, (t, kind) in enumerate(events):
        before = [x for x in kf if prev < x < t - 2]
        if i > 0:
            stop = before[-1] if before else t
            if stop > prev + 1:
                via = prev + int(np.argmax(demo.eef[prev:stop, 2]))
                anchors.append(Anchor("via", via, i, grip))
        anchors.append(Anchor("pre", before[-1] if before else max(prev, t - 10), i, grip))
        anchors.append(Anchor("at", t, i, grip, kind, dwell_after(demo, t)))
        grip = 1.0 if kind == "close" else -1.0
        prev = t
    anchors.append(Anchor("final", end, len(events) - 1, grip))
    return anchors, "gripper events: " + ", ".join(k for _, k in events)


def signature(anchors: list[Anchor]) -> tuple:
    return tuple((a.role, a.slot, a.event) for a in anchors)


def demo_clusters(demos: list[Demo]) -> list[tuple[list[Demo], list[list[Anchor]], list[str]]]:
    """The demos grouped by anchor structure (a knob turned by a grasp, a lever pushed), the
    largest group first; each group becomes a phase program of its own."""
    found = [demo_anchors(d) for d in demos]
    order = Counter(signature(a) for a, _ in found).most_common()
    return [([demos[i] for i, (a, _) in enumerate(found) if signature(a) == sig],
             [a for a, _ in found if signature(a) == sig],
             [why for a, why in found if signature(a) == sig]) for sig, _ in order]


def label_candidates(demos: list[Demo]) -> list[dict]:
    seen: set[tuple] = set()
    for d in demos:
        table = {r["id"]: r for r in d.obs0["geom_table"]}
        for cam in perception.AGENT_CAMERAS:
            for gid in np.unique(d.obs0[cam + "_segmentation"]):
                row = table.get(int(gid))
                if row and row["class"] not in EXCLUDED_CLASSES:
                    seen.add((row["class"], row["part"]))
    # a part's role is a word of its name: "handle" covers handle_bar, handle_knob and handle_lip,
    # so a target is found across the variants the demos show (bar, knob or recessed handles)
    seen |= {(c, w) for c, p in seen for w in p.split("_") if w.isalpha() and len(w) > 2 and w != p}
    candidates = [{"mode": "label", "class": c, "part": p} for (c, p) in sorted(seen)]
    # the instruction may say which of several such parts ("the front left burner"): a candidate that
    # keeps the parts whose names carry the instruction's distinguishing words
    said = {w.strip(".,!?;:").lower() for d in demos for w in d.instruction.split()}
    parts_of = {c: {w for c2, p in seen if c2 == c for w in p.split("_")} for c, _ in seen}
    for c, p in sorted(seen):
        if "_" in p or not (parts_of[c] - {p}) & said:
            continue
        candidates.append({"mode": "label", "class": c, "part": p, "qualified": True})
        if all(instruction_picks(d, c, p) for d in demos):  # "knob" alone would mean every knob at once
            candidates.remove({"mode": "label", "class": c, "part": p})
    # Objects that change from case to case are found by the name the instruction gives them;
    # fixture words in it ("from the counter") are skipped: fixtures are the classes that span
    # more than FIXTURE_EXTENT in the first frame (without a point map: those in every demo).
    fixtures = large_classes(demos)
    if fixtures is None:
        fixtures = set.intersection(*[{r["class"] for r in d.obs0["geom_table"]} for d in demos])
    candidates += [{"mode": "label", "named": k, "exclude": sorted(fixtures), "part": ""} for k in (0, 1)]
    return candidates


def instruction_picks(demo: Demo, cls: str, part: str) -> bool:
    """Whether the demo's instruction picks some, not all, of the class's parts named ``part``."""
    rows = [r for r in demo.obs0["geom_table"] if r["class"] == cls and part in r["part"]]
    picked = perception.qualified_rows(rows, part, demo.instruction)
    return 0 < len(picked) < len(rows)


SEARCH_RADII = (0.3, 0.6)  # m: how far from a demo's waypoint its target may be (tried in order)
FIXTURE_EXTENT = 0.25  # m: graspable objects are well below, counters, sinks and cabinets above


def large_classes(demos: list[Demo], min_extent: float = FIXTURE_EXTENT) -> set[str] | None:
    """Classes with an instance whose visible points span more than ``min_extent`` in some demo's
    first frame."""
    big: set[str] = set()
    for d in demos:
        table = {r["id"]: (r["class"], r["instance"]) for r in d.obs0["geom_table"]}
        points: dict[tuple, list] = {}
        for cam in perception.AGENT_CAMERAS:
            if cam + "_points" not in d.obs0:
                return None
            seg, pts = d.obs0[cam + "_segmentation"], d.obs0[cam + "_points"]
            for gid in np.unique(seg):
                if int(gid) in table:
                    points.setdefault(table[int(gid)], []).append(pts[seg == gid])
        big |= {c for (c, _), p in points.items() if np.ptp(np.concatenate(p), axis=0).max() > min_extent}
    return big


def colour_candidates(demos: list[Demo], points: list[np.ndarray], k: int, seed: int, window: int = 5) -> list[dict]:
    """Colours seen around where each demo's anchor projects into the images (k-means)."""
    pix = []
    for d, p in zip(demos, points):
        for cam in perception.AGENT_CAMERAS:
            proj = perception.project(d.obs0, cam, p)
            if proj is None:
                continue
            img = d.obs0[cam + "_image"]
            u, v = int(round(proj[0])), int(round(proj[1]))
            if 0 <= u < img.shape[1] and 0 <= v < img.shape[0]:
                pix.append(img[max(0, v - window):v + window + 1, max(0, u - window):u + window + 1].reshape(-1, 3))
    if not pix:
        return []
    pix = np.concatenate(pix).astype(float)
    rng = np.random.default_rng(seed)
    centres = pix[rng.choice(len(pix), size=min(k, len(pix)), replace=False)]
    for _ in range(15):  # plain k-means
        lab = np.argmin(((pix[:, None] - centres[None]) ** 2).sum(-1), axis=1)
        centres = np.array([pix[lab == j].mean(0) if (lab == j).any() else centres[j] for j in range(len(centres))])
    return [{"mode": "colour", "rgb": [round(float(x), 1) for x in c], "tol": 20.0} for c in centres]


def base_rotations(demos: list[Demo]) -> list[np.ndarray]:
    """Each demo's arm-base rotation at step 0: the frame every synthesized offset is written in,
    so that a policy works at any heading of the kitchen (the robot faces its fixture)."""
    return [perception.quat_to_mat(d.base_quat) for d in demos]


def appearance_candidate(demos: list[Demo], points: list[np.ndarray], near: float = 0.04, window: int = 2) -> list[dict]:
    """A colour model of what the cameras saw, at step 0, where each demo later acted: the pixels
    whose points lie within ``near`` of the demo's interaction point (with Metric 3D), else a small
    window around its projection. Mean and regularised inverse covariance (RGB), pooled over demos."""
    pix = []
    for d, p in zip(demos, points):
        for cam in perception.AGENT_CAMERAS:
            img = d.obs0[cam + "_image"]
            if cam + "_points" in d.obs0:
                close = np.linalg.norm(d.obs0[cam + "_points"] - p, axis=-1) < near
                pix.append(img[close].reshape(-1, 3))
                continue
            proj = perception.project(d.obs0, cam, p)
            if proj is not None and 0 <= proj[0] < img.shape[1] and 0 <= proj[1] < img.shape[0]:
                u, v = int(round(proj[0])), int(round(proj[1]))
                pix.append(img[max(0, v - window):v + window + 1, max(0, u - window):u + window + 1].reshape(-1, 3))
    pix = np.concatenate(pix).astype(float) if pix else np.zeros((0, 3))
    if len(pix) < 10:
        return []
    cov = np.cov(pix.T) + 25.0 * np.eye(3)  # a 5-level floor: lighting noise, flat colours
    return [{"mode": "appearance", "mean": [round(float(x), 2) for x in pix.mean(axis=0)],
             "icov": [[round(float(x), 6) for x in row] for row in np.linalg.inv(cov)], "thresh": 11.3}]


def score_target(spec: dict, demos: list[Demo], anchor_pos: list[np.ndarray], ref: int,
                 radius: float = 0.3) -> tuple[float, list]:
    """Spread across demos of the anchors' offsets from this target, in each demo's base frame
    (lower is better).

    ``anchor_pos[d]`` is (n_anchors, 3) for demo d; ``ref`` is the anchor the target must be near.
    """
    located = []
    for d, pos in zip(demos, anchor_pos):
        near = None if spec["mode"] == "label" else pos[ref]
        obs = dict(d.obs0, instruction=d.instruction)
        p = perception.locate(obs, spec, prior=near, radius=radius, z_prior=pos[ref][2], choose_near=pos[ref])
        if p is None or np.linalg.norm(p - pos[ref]) > radius:
            return float("inf"), []
        located.append(p)
    return spread_of(anchor_pos, located, ref, base_rotations(demos)), located


def in_base(rot: np.ndarray, vectors) -> np.ndarray:
    """World-frame vectors (rows) expressed in a base frame with rotation ``rot``."""
    return np.asarray(vectors, dtype=float) @ rot


def spread_of(anchor_pos: list[np.ndarray], located: list[np.ndarray], ref: int, rots: list[np.ndarray]) -> float:
    """How much the anchors' offsets from the located targets, in each demo's base frame, vary
    across demos (m)."""
    offsets = np.array([in_base(R, pos - np.asarray(p)) for pos, p, R in zip(anchor_pos, located, rots)])
    spread = offsets.std(axis=0).sum(axis=-1)  # per anchor
    return float(spread[ref] + 0.25 * spread.mean())


def segment_speed(demo: Demo, t0: int, t1: int) -> float:
    if t1 <= t0:
        return 0.0
    v = np.linalg.norm(np.diff(demo.eef[t0:t1 + 1], axis=0), axis=1)
    return float(np.quantile(v, 0.9)) if len(v) else 0.0


def quat_in_base(base_quat: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """A world-frame orientation (x, y, z, w) relative to the arm base's orientation."""
    return perception.mat_to_quat(perception.quat_to_mat(base_quat).T @ perception.quat_to_mat(quat))


def mean_quat(quats: list[np.ndarray]) -> np.ndarray:
    """Average of nearby unit quaternions (signs aligned to the first)."""
    q = np.array(quats, dtype=float)
    q[(q @ q[0]) < 0] *= -1
    m = q.mean(axis=0)
    return m / np.linalg.norm(m)


def instruction_overlap(spec: dict, instruction: str) -> int:
    """How many words of a label (class and part) the instruction uses ("start button")."""
    words = {w.strip(".,").lower() for w in instruction.split()}
    if "named" in spec:  # the instruction's own words: always grounded
        return 2
    names = set(f"{spec.get('class', '')}_{spec.get('part', '')}".lower().split("_")) - {""}
    # a qualified part is narrowed by the instruction's own words, like a named object
    return len(names & words) + (2 if spec.get("qualified") else 0)


def rank_targets(scored: list[tuple], instructions: list[str], slack: float = 0.01) -> list[tuple]:
    """Sort (spread, located, spec) by spread; among near-ties (within ``slack`` m of the best),
    prefer the target the demos' instructions name (the mean over demos: a part name that only
    one demo's instruction says is not what the instructions name)."""
    scored = sorted(scored, key=lambda x: x[0])
    if not scored or not np.isfinite(scored[0][0]):
        return scored
    best = scored[0][0]
    ties = [s for s in scored if s[0] <= best + slack]
    rest = [s for s in scored if s[0] > best + slack]
    def named(spec: dict) -> float:
        return float(np.mean([instruction_overlap(spec, i) for i in instructions]))
    return sorted(ties, key=lambda s: (-named(s[2]), s[0])) + rest


def base_motion(demos: list[Demo]) -> dict:
    """What the demos show about driving the mobile base: how far from the arm base the end
    effector reached (horizontally), how far forward the base went, and the base speed command
    they used. A policy drives only when a waypoint lies beyond that reach."""
    reach = max(float(np.linalg.norm((d.eef - d.base_path)[:, :2], axis=1).max()) for d in demos)
    forward = 0.0
    for d in demos:
        fwd_axis = perception.quat_to_mat(d.base_quat)[:, 0]
        forward = max(forward, float(((d.base_path - d.base_path[0]) @ fwd_axis).max()))
    cmds = np.abs(np.concatenate([d.base_cmd for d in demos]).ravel())
    cmds = cmds[cmds > 1e-3]
    return {"reach": round(reach, 3), "forward_max": round(forward, 3),
            "speed": round(float(np.median(cmds)), 3) if len(cmds) else 0.5,
            "demos_driving": sum(int(np.linalg.norm(d.base_path[-1] - d.base_path[0]) > 0.02) for d in demos)}
