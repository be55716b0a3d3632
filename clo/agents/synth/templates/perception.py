"""Perception helpers for synthesized policies (numpy only; runs inside the policy sandbox).

A *target spec* says how to find the thing a phase acts on:
  {"mode": "label", "class": "drawer", "part": "handle"}   GT-Geom: pixels whose geom matches
  {"mode": "colour", "rgb": [r, g, b], "tol": 30.0}        colour: pixels near a reference colour
  {"mode": "none"}                                          not perceived (use the prior)
Pixels are searched near a *prior* (where the target is expected, e.g. from the robot base),
lifted to 3D with the point map when Metric 3D is present, else triangulated from two
calibrated views, else intersected with a horizontal plane at the expected height.
"""
import numpy as np

AGENT_CAMERAS = ("robot0_agentview_left", "robot0_agentview_right")
MIN_PIXELS = 4


def quat_to_mat(q):
    """Rotation matrix from a quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_quat(R):
    """Quaternion (x, y, z, w) of a rotation matrix (Shepperd's method: stable near 180 degrees)."""
    R = np.asarray(R, dtype=float)
    t = np.trace(R)
    if t > max(R[0, 0], R[1, 1], R[2, 2]):
        w = np.sqrt(1 + t) / 2
        q = [(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        v = np.zeros(3)
        v[i] = np.sqrt(max(0.0, 1 + R[i, i] - R[j, j] - R[k, k])) / 2
        v[j] = (R[j, i] + R[i, j]) / (4 * v[i])
        v[k] = (R[k, i] + R[i, k]) / (4 * v[i])
        q = [*v, (R[k, j] - R[j, k]) / (4 * v[i])]
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def rotation_to(obs, goal):
    """Axis-angle (controller frame) that turns the end effector to the world-frame rotation
    matrix ``goal``."""
    R = np.asarray(goal) @ quat_to_mat(obs["robot0_eef_quat"]).T
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    if angle < 1e-6:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(angle))
    return world_to_base(obs, axis * angle)


def world_to_base(obs, vec):
    """A world-frame vector expressed in the controller (arm base) frame."""
    return quat_to_mat(obs["robot0_base_quat"]).T @ np.asarray(vec, dtype=float)


def has(obs, name):
    return name in obs.keys()


def camera(obs, cam):
    i = list(obs["camera_names"]).index(cam)
    return np.asarray(obs["camera_intrinsics"][i]), np.asarray(obs["camera_extrinsics"][i])


def project(obs, cam, point):
    """Pixel (u, v) and depth of a world point in a camera, or None when it is behind it."""
    K, T = camera(obs, cam)
    p = T[:3, :3].T @ (np.asarray(point, dtype=float) - T[:3, 3])
    if p[2] <= 1e-3:
        return None
    return K[0, 0] * p[0] / p[2] + K[0, 2] - 0.5, K[1, 1] * p[1] / p[2] + K[1, 2] - 0.5, p[2]


def pixel_ray(obs, cam, u, v):
    """World-frame origin and unit direction of the ray through pixel (u, v) of a camera."""
    K, T = camera(obs, cam)
    d = T[:3, :3] @ np.array([(u + 0.5 - K[0, 2]) / K[0, 0], (v + 0.5 - K[1, 2]) / K[1, 1], 1.0])
    return T[:3, 3], d / np.linalg.norm(d)


def triangulate(rays):
    """Least-squares point closest to all rays [(origin, direction), ...]."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for o, d in rays:
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ o
    return np.linalg.lstsq(A, b, rcond=None)[0]


def phrase_position(phrase, instruction):
    """Where a class name (``bell_pepper``, ``cup``) occurs as whole words in an instruction, or -1."""
    words = " " + " ".join(w.strip(".,!?;:'\"()").lower() for w in str(instruction).split()) + " "
    name = " " + str(phrase).replace("_", " ").lower() + " "
    found = words.find(name)
    if found < 0 and not name.endswith("s "):  # a plural in the instruction ("the cups")
        found = words.find(name[:-1] + "s ")
    return found


def named_class(obs, spec):
    """The ``spec["named"]``-th object class the instruction names ("Pick the bell pepper ..." ->
    bell_pepper), among classes of the scene other than ``spec["exclude"]`` (fixtures)."""
    classes = {row["class"] for row in obs["geom_table"]} - set(spec.get("exclude", ()))
    spans = {c: (p, p + len(c)) for c in classes if (p := phrase_position(c, obs["instruction"])) >= 0}
    # a name inside a longer one ("pepper" in "bell pepper") is that longer name
    named = sorted((a, c) for c, (a, b) in spans.items()
                   if not any(a2 <= a and b <= b2 and (a2, b2) != (a, b) for a2, b2 in spans.values()))
    return named[spec["named"]][1] if len(named) > spec["named"] else None


def label_instances(obs, spec):
    """Geom ids of each scene instance that matches a label spec: {instance: [ids]}."""
    cls = named_class(obs, spec) if "named" in spec else spec["class"]
    rows = [row for row in obs["geom_table"] if row["class"] == cls and spec["part"] in row["part"]]
    if spec.get("qualified"):
        rows = qualified_rows(rows, spec["part"], obs["instruction"])
    out = {}
    for row in rows:
        out.setdefault(row["instance"], []).append(row["id"])
    return out


def qualified_rows(rows, part, instruction):
    """The rows whose part names carry every instruction word that tells the matching parts apart
    ("Turn on the front left burner": of the knob_* parts, those with "front" and "left")."""
    words = {w.strip(".,!?;:").lower() for w in str(instruction).split()}
    own = set(part.split("_"))
    quals = {w for row in rows for w in row["part"].split("_") if w in words and w not in own}
    return [row for row in rows if quals <= set(row["part"].split("_"))]


def target_masks(obs, spec, cameras):
    """Candidate pixel masks per camera: one set per matching instance (labels) or one (colour)."""
    if spec["mode"] == "label":
        return [{cam: np.isin(obs[cam + "_segmentation"], ids) for cam in cameras}
                for ids in label_instances(obs, spec).values()]
    if spec["mode"] == "appearance":
        return [{cam: appearance_mask(obs[cam + "_image"], spec) for cam in cameras}]
    ref = np.asarray(spec["rgb"], dtype=float)
    return [{cam: np.linalg.norm(obs[cam + "_image"].astype(float) - ref, axis=-1) < spec["tol"] for cam in cameras}]


def appearance_mask(image, spec):
    """Pixels whose colour is within ``spec["thresh"]`` (squared Mahalanobis distance) of the
    colour model learned from the demos (``mean``, inverse covariance ``icov``)."""
    d = image.reshape(-1, 3).astype(float) - np.asarray(spec["mean"], dtype=float)
    m = np.einsum("ij,jk,ik->i", d, np.asarray(spec["icov"], dtype=float), d)
    return (m < spec["thresh"]).reshape(image.shape[:2])


def densest(points, prior, scale, r):
    """The centre of the densest patch of ``points`` (radius ``r``), favouring those near ``prior``
    (Gaussian weight of width ``scale``): where a colour blob is, not the mean of every match."""
    pts = np.asarray(points, dtype=float)
    if len(pts) > 400:
        pts = pts[:: int(np.ceil(len(pts) / 400))]
    near = (np.linalg.norm(pts[:, None] - pts[None], axis=-1) < r).sum(axis=1)
    weight = np.exp(-np.sum((pts - prior) ** 2, axis=1) / (2 * scale ** 2)) if prior is not None else 1.0
    centre = pts[int(np.argmax(near * weight))]
    return np.median(pts[np.linalg.norm(pts - centre, axis=1) < r], axis=0)


def near_prior(obs, cam, mask, prior, radius):
    """Keep only mask pixels within ``radius`` metres (at the prior's depth) of the prior."""
    if prior is None:
        return mask
    proj = project(obs, cam, prior)
    if proj is None:
        return np.zeros_like(mask)
    u, v, depth = proj
    K, _ = camera(obs, cam)
    r_px = K[0, 0] * radius / depth
    vs, us = np.mgrid[0:mask.shape[0], 0:mask.shape[1]]
    return mask & ((us - u) ** 2 + (vs - v) ** 2 <= r_px ** 2)


def lift(obs, masks, prior, radius, z_prior, dense=False):
    """3D position of the pixels in ``masks`` (per camera), or None. ``dense``: of the densest
    patch of them near the prior (colour models match more than the target)."""
    points, rays = [], []
    for cam, mask in masks.items():
        mask = near_prior(obs, cam, mask, prior, radius)
        if mask.sum() < MIN_PIXELS:
            continue
        if has(obs, cam + "_points"):
            pts = obs[cam + "_points"][mask]
            if prior is not None:
                pts = pts[np.linalg.norm(pts - prior, axis=1) < radius]
            if len(pts) >= MIN_PIXELS:
                points.append(pts)
        else:
            vs, us = np.nonzero(mask)
            if dense:
                proj = project(obs, cam, prior) if prior is not None else None
                u, v = densest(np.stack([us, vs], axis=1), None if proj is None else np.array(proj[:2]), 30.0, 3.0)
            else:
                u, v = us.mean(), vs.mean()
            rays.append(pixel_ray(obs, cam, u, v))
    if points and dense:
        pts = np.concatenate(points)
        return densest(pts, prior, radius / 2, 0.03), len(pts)
    if points:  # each camera's median, weighted by its pixel count
        w = np.array([len(p) for p in points], dtype=float)
        return np.sum([np.median(p, axis=0) * len(p) for p in points], axis=0) / w.sum(), int(w.sum())
    if len(rays) >= 2:
        return triangulate(rays), 2
    if len(rays) == 1 and z_prior is not None:
        o, d = rays[0]
        if abs(d[2]) > 1e-6:
            return o + d * (z_prior - o[2]) / d[2], 1
    return None


def locate(obs, spec, prior=None, radius=0.25, z_prior=None, cameras=AGENT_CAMERAS, choose_near=None):
    """World-frame position of the target, or None when no camera sees it (near the prior).

    Several matching instances (two cups): the one nearest ``choose_near``, else the biggest.
    """
    if spec.get("mode") not in ("label", "colour", "appearance"):
        return None
    dense = spec["mode"] == "appearance"
    found = [f for f in (lift(obs, m, prior, radius, z_prior, dense) for m in target_masks(obs, spec, cameras)) if f]
    if not found:
        return None
    if choose_near is not None:
        return min(found, key=lambda f: np.linalg.norm(f[0] - choose_near))[0]
    return max(found, key=lambda f: f[1])[0]
