"""An observation for a language model: robot state, contacts and visible parts as text; the
camera images as PNG content parts (the online baseline's view of each step)."""
from __future__ import annotations

import base64
import io

import numpy as np

from clo.obs.builder import ObservationBuilder
from clo.obs.geometry import quat_xyzw_to_mat
from clo.sim.spec import POLICY_CAMERAS


def _v(a, nd: int = 3) -> str:
    return "[" + ", ".join(f"{float(x):.{nd}f}" for x in np.ravel(a)) + "]"


def visible_parts(builder: ObservationBuilder, eager: dict, max_parts: int) -> list[str]:
    """Labelled non-robot parts the cameras see: pixels, and (with metric 3D) their mean position
    in the world and the arm-base frame; without metric 3D, pixel centroids per camera."""
    table = eager.get("geom_table")
    if table is None:
        return []
    label = {r["id"]: (r["instance"], r["part"], r["class"]) for r in table}
    skip = {"robot", "floor", "world"}
    has_points = f"{POLICY_CAMERAS[0]}_points" in builder.present
    parts: dict[tuple, dict] = {}
    for cam in POLICY_CAMERAS:
        seg = builder.fetch(f"{cam}_segmentation")
        pts = builder.fetch(f"{cam}_points") if has_points else None
        for gid in np.unique(seg):
            if gid < 0 or label.get(int(gid), ("", "", "robot"))[2] in skip:
                continue
            key = label[int(gid)]
            mask = seg == gid
            p = parts.setdefault(key, {"pixels": 0, "sum": np.zeros(3), "cams": {}})
            n = int(mask.sum())
            p["pixels"] += n
            if pts is not None:
                p["sum"] += pts[mask].astype(float).sum(axis=0)
            else:
                v, u = np.nonzero(mask)
                p["cams"][cam] = (float(u.mean()), float(v.mean()))
    base_pos = eager.get("robot0_base_pos")
    base_rot = quat_xyzw_to_mat(eager["robot0_base_quat"]) if "robot0_base_quat" in eager else None
    lines = []
    for (inst, part, cls), p in sorted(parts.items(), key=lambda kv: -kv[1]["pixels"])[:max_parts]:
        line = f"- {inst} / {part} ({cls}): {p['pixels']} px"
        if has_points:
            world = p["sum"] / p["pixels"]
            line += f", world {_v(world)}"
            if base_pos is not None and base_rot is not None:
                line += f", arm-base frame {_v(base_rot.T @ (world - np.asarray(base_pos)))}"
        else:
            line += ", pixel centroid (u, v) " + "; ".join(f"{c}: ({u:.0f}, {v:.0f})" for c, (u, v) in p["cams"].items())
        lines.append(line)
    if len(parts) > max_parts:
        lines.append(f"- ... {len(parts) - max_parts} smaller parts left out")
    return lines


STATE_FIELDS = ("robot0_eef_pos", "robot0_base_to_eef_pos", "robot0_base_to_eef_quat", "robot0_gripper_qpos",
                "robot0_base_pos", "robot0_torso_qpos", "robot0_mobile_base_qpos")
CONTACT_FIELDS = ("contact_robot", "contact_gripper", "contact_left_finger", "contact_right_finger")


def observation_text(builder: ObservationBuilder, eager: dict, max_parts: int) -> str:
    lines = ["Robot state:"] if "robot0_eef_pos" in eager else []
    lines += [f"- {k}: {_v(eager[k])}" for k in STATE_FIELDS if k in eager]
    if "contact_robot" in eager:
        lines.append("Contacts: " + ", ".join(f"{k[len('contact_'):]}={bool(eager[k])}" for k in CONTACT_FIELDS))
    parts = visible_parts(builder, eager, max_parts)
    if parts:
        lines += ["Visible parts (GT-Geom labels; positions are pixel means of the visible surface):", *parts]
    elif "geom_table" not in eager:
        lines.append("(No part labels under this observation option; use the images.)")
    return "\n".join(lines)


def image_parts(builder: ObservationBuilder) -> list[dict]:
    """The three policy camera images as OpenAI-style ``image_url`` content parts (PNG data URLs)."""
    from PIL import Image

    out = []
    for cam in POLICY_CAMERAS:
        buf = io.BytesIO()
        Image.fromarray(builder.fetch(f"{cam}_image")).save(buf, format="PNG")
        out.append({"type": "text", "text": f"{cam}:"})
        out.append({"type": "image_url", "image_url": {
            "url": "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()}})
    return out
