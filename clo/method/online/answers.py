"""The model's answers in the online baseline: JSON action sequences, parsed as numbers only
(no model output is ever executed as code)."""
from __future__ import annotations

import json
import re

import numpy as np


class AnswerError(ValueError):
    """The model's answer is not an executable action sequence (told to the model, not raised)."""


_FENCE = re.compile(r"```(?:json)?\s*\n(.*?)```", re.S)


def parse_actions(text: str, max_actions: int) -> np.ndarray:
    """``{"actions": [[12 numbers], ...]}`` (or a bare list of rows) -> a (k, 12) array in [-1, 1]."""
    candidates = [m.group(1) for m in _FENCE.finditer(text or "")][::-1] + [text or ""]
    data, err = None, "no JSON found"
    for chunk in candidates:
        chunk = chunk.strip()
        start = min([i for i in (chunk.find("{"), chunk.find("[")) if i >= 0], default=-1)
        if start < 0:
            continue
        try:
            data, _ = json.JSONDecoder().raw_decode(chunk[start:])
            break
        except ValueError as exc:
            err = f"invalid JSON ({exc})"
    if data is None:
        raise AnswerError(f"{err}; answer with {{\"actions\": [[12 numbers], ...]}}")
    rows = data.get("actions") if isinstance(data, dict) else data
    if not isinstance(rows, list) or not rows:
        raise AnswerError('"actions" must be a non-empty list of 12-number lists')
    if rows and all(isinstance(x, (int, float)) for x in rows):
        rows = [rows]  # a single action given flat
    try:
        arr = np.asarray(rows, dtype=float)
    except (TypeError, ValueError):
        raise AnswerError("every action must be a list of 12 numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 12:
        raise AnswerError(f"actions must have shape (k, 12); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise AnswerError("actions must be finite numbers")
    if len(arr) > max_actions:
        raise AnswerError(f"{len(arr)} actions; at most {max_actions} per answer")
    return np.clip(arr, -1.0, 1.0)
