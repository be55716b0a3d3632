"""The parent's side of one reset/act call's messages: the observation it sends, the fields it
answers the child's fetches with.

Constant JSON fields (instruction, geom table, camera names, ...) equal to what the child already
holds are not sent again (``keep``: the child reuses its frozen copy), nor are an unchanged lazy
list or absent dict. Arrays of at least ``protocol.SHM_MIN_BYTES`` travel through the shared-memory
segment when there is one (the pipe then carries only their headers).
"""
from __future__ import annotations

import copy
import json
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Optional

import numpy as np

import clo.runtime.protocol as protocol

_MISSING = object()


def coerce_array(name: str, value: np.ndarray) -> np.ndarray:
    dt = value.dtype
    if dt.kind == "b":
        return value
    if dt.kind == "u" and dt.itemsize == 1:
        return value
    if dt.kind in "iu":
        return value if dt in (np.int32, np.int64) and dt.isnative else value.astype(np.int64)
    if dt.kind == "f":
        if dt.itemsize <= 4:
            return value if dt == np.float32 and dt.isnative else value.astype(np.float32)
        return value if dt == np.float64 and dt.isnative else value.astype(np.float64)
    raise TypeError(f"observation field {name!r}: arrays of dtype {dt} cannot be sent to the "
                    "policy (allowed: bool, uint8, int32, int64, float32, float64)")


@dataclass
class CallMessage:
    """One reset/act request: ``header`` and ``arrays`` go through the pipe."""

    header: dict
    arrays: dict
    lazy: list[str]
    absent: dict[str, str]
    #: JSON fields sent this time, and private copies of the mutable ones (what the child holds)
    sent_json: dict = field(default_factory=dict)
    copies: dict = field(default_factory=dict)


class MessageEncoder:
    """Builds the call messages of one policy process; remembers what its child holds."""

    def __init__(self, shm: Optional[protocol.ShmWriter] = None):
        self.shm = shm
        #: bytes of observation arrays sent through shared memory
        self.shm_bytes = 0
        self._sent_json: dict[str, Any] = {}
        self._sent_lazy: Optional[list] = None
        self._sent_absent: Optional[dict] = None

    def call(self, op: str, call_id: int, eager: Mapping[str, Any], lazy: Iterable[str],
             absent: Optional[Mapping[str, str]], has_fetch: bool) -> CallMessage:
        """The request of call ``call_id``; raises ValueError for an inconsistent observation."""
        json_part, arrays, big = self._split(eager)
        lazy = [str(n) for n in lazy]
        absent = {str(k): str(v) for k, v in (absent or {}).items()}
        if lazy and not has_fetch:
            raise ValueError("lazy fields given without a fetch callback")
        lazy_set = set(lazy)
        overlap = (lazy_set & set(eager)) | (set(absent) & (lazy_set | set(eager)))
        if overlap:
            raise ValueError(f"observation fields listed twice (eager/lazy/absent): "
                             f"{sorted(overlap)}")
        keep = self._drop_held(json_part)
        try:
            copies = {k: copy.deepcopy(v) for k, v in json_part.items()
                      if not isinstance(v, (int, float, str, bool, type(None)))}
        except Exception:  # not copyable (the send will say why it is not JSON either)
            copies = {}
        header: dict[str, Any] = {"op": op, "id": call_id, "eager": json_part}
        if keep:
            header["keep"] = keep
        if big:
            specs = self.shm.put(big)
            if specs is None:  # does not fit the segment: inline
                arrays.update(big)
            else:
                header["shm"] = specs
                self.shm_bytes += sum(a.nbytes for a in big.values())
        if lazy and lazy == self._sent_lazy:
            header["keep_lazy"] = True
        elif lazy:
            header["lazy"] = lazy
        if absent and absent == self._sent_absent:
            header["keep_absent"] = True
        elif absent:
            header["absent"] = absent
        return CallMessage(header, arrays, lazy, absent, json_part, copies)

    def sent(self, msg: CallMessage) -> None:
        """The child has ``msg`` now (a failed send kills the child, so both sides stay in step)."""
        for k, v in msg.sent_json.items():
            self._sent_json[k] = msg.copies.get(k, v)
        self._sent_lazy, self._sent_absent = msg.lazy, msg.absent

    def _split(self, eager: Mapping[str, Any]) -> tuple[dict, dict, dict]:
        """``eager`` -> JSON values, pipe arrays, shared-memory arrays."""
        json_part: dict[str, Any] = {}
        arrays: dict[str, np.ndarray] = {}
        big: dict[str, np.ndarray] = {}
        for k, v in eager.items():
            if isinstance(v, np.ndarray):
                v = coerce_array(k, v)
                if self.shm is not None and v.nbytes >= protocol.SHM_MIN_BYTES:
                    big[k] = v
                else:
                    arrays[k] = v
            elif isinstance(v, np.generic):
                json_part[k] = v.item()
            else:
                json_part[k] = v
        return json_part, arrays, big

    def _drop_held(self, json_part: dict) -> list[str]:
        """Remove the JSON values the child already holds from ``json_part``; their names."""
        keep = []
        for k in list(json_part):
            v = json_part[k]
            prev = self._sent_json.get(k, _MISSING)
            try:
                same = prev is not _MISSING and type(prev) is type(v) and bool(prev == v)
            except Exception:  # e.g. arrays inside a list: not JSON anyway, send() says so
                same = False
            if same:
                keep.append(k)
                del json_part[k]
        return keep


def field_message(name: str, fetch) -> tuple[tuple[dict, Any], Optional[BaseException]]:
    """The answer to the child's fetch of ``name``: ``(header, array or None)``, and the
    parent's own error if ``fetch`` raised (the child is told; the caller re-raises it later)."""
    try:
        value = fetch(name)
        if isinstance(value, np.ndarray):
            return ({"op": "field", "name": name}, coerce_array(name, value)), None
        if isinstance(value, np.generic):
            value = value.item()
        msg = ({"op": "field", "name": name, "value": value}, None)
        json.dumps(value)
        return msg, None
    except Exception as exc:
        return ({"op": "fetch_error", "name": name,
                 "message": f"{type(exc).__name__}: {exc}"[:1000]}, None), exc


@dataclass
class CallState:
    """One reset/act call in flight: its deadline, the lazy fields it may fetch, what it fetched."""

    op: str
    id: int
    budget: str                 # the SandboxConfig field whose limit the deadline comes from
    deadline: float
    lazy: set
    fetch: Optional[Callable[[str], Any]]
    fetch_s: float = 0.0
    fetched: dict = field(default_factory=dict)
    pending_exc: Optional[BaseException] = None

    def simulator_time(self, dt: float) -> None:
        """``dt`` seconds were the simulator's (rendering, copying): not the policy's budget."""
        self.fetch_s += dt
        self.deadline += dt
