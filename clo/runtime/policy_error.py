"""How a policy fails: :class:`PolicyError`, the episode-ending error of a policy package."""
from __future__ import annotations

import os
import re
import sysconfig
from typing import Mapping, Optional

import numpy as np

from clo.protocols import ControllerError

ERROR_KINDS = ("exception", "timeout", "crash", "bad_action", "protocol")


class PolicyError(ControllerError):
    """The policy failed; ends the episode as a failure, never the run.

    ``kind``: ``exception`` (raised in ``__init__``/``reset``/``act``, incl. MemoryError at the
    memory limit), ``timeout`` (step or episode budget; the process is killed), ``crash`` (the
    process died: segfault, ``os._exit``, CPU/memory kill; or it could not start),
    ``bad_action`` (not a finite float array of the action shape), ``protocol`` (the child sent
    something malformed; killed). ``message`` is one line for humans, ``traceback`` is the
    policy's traceback text (``exception``) or the tail of its stderr (other kinds).
    ``where`` is ``"__init__"``, ``"reset"`` or ``"act"``.
    """

    def __init__(self, kind: str, message: str, traceback: str = "", *,
                 where: Optional[str] = None, exc_type: Optional[str] = None,
                 stderr_tail: str = ""):
        if kind not in ERROR_KINDS:
            raise ValueError(f"unknown PolicyError kind {kind!r}")
        super().__init__(kind, message, details=traceback or stderr_tail)
        self.traceback = traceback
        self.where = where
        self.exc_type = exc_type
        self.stderr_tail = stderr_tail

    def hide_host_paths(self, places: Mapping[str, str]) -> PolicyError:
        """The same error with ``places``' absolute paths named by their labels (``host_paths_hidden``)."""
        self.message = host_paths_hidden(self.message, places)
        self.traceback = host_paths_hidden(self.traceback, places)
        self.stderr_tail = host_paths_hidden(self.stderr_tail, places)
        self.details = host_paths_hidden(self.details, places)
        return self

    def to_dict(self) -> dict:
        """JSON-able record for episode files / feedback."""
        return {"kind": self.kind, "message": self.message, "where": self.where,
                "exc_type": self.exc_type, "traceback": self.traceback,
                "stderr_tail": self.stderr_tail}


def python_places() -> dict[str, str]:
    """The Python installation's library directories, named ``<stdlib>`` and ``<site-packages>``."""
    paths = sysconfig.get_paths()
    return {**{paths[k]: "<stdlib>" for k in ("stdlib", "platstdlib")},
            **{paths[k]: "<site-packages>" for k in ("purelib", "platlib")}}


def host_paths_hidden(text: str, places: Mapping[str, str]) -> str:
    """``text`` (a traceback, a message, a command's output) with each absolute path of ``places``
    (its real path too) replaced by its label, longest first, so that what reaches a prompt names
    files as the agent knows them and no host directory (prompts stay replayable elsewhere). The
    label ``.`` names a working directory: ``<dir>/policy/policy.py`` becomes ``policy/policy.py``."""
    table = {}
    for path, label in places.items():
        for p in {os.path.abspath(path), os.path.realpath(path)}:
            if p != os.sep:
                table[p] = label
    for path in sorted(table, key=len, reverse=True):
        label = table[path]
        text = re.sub(re.escape(path) + r"(/|(?![\w.-]))",
                      lambda m, lb=label: ("" if lb == "." else lb + m.group(1)) if m.group(1) else lb, text)
    return text


def exception_error(header: dict, where: str, memory_mb: int, stderr_tail: str) -> PolicyError:
    """The ``exception`` error of the child's ``error`` reply ``header`` to a ``where`` call."""
    where = str(header.get("where") or where)
    etype = str(header.get("exc_type") or "Exception")
    msg = str(header.get("message") or "")
    if where != "__init__":
        label = f"Policy.{where}()"
    elif header.get("phase") == "import":
        label = "loading policy.py"
    else:
        label = "Policy.__init__"
    text = f"{label} raised {etype}: {msg}" if msg else f"{label} raised {etype}"
    if etype == "MemoryError":
        text += f" (memory limit {memory_mb} MiB)"
    return PolicyError("exception", text, str(header.get("traceback") or ""), where=where,
                       exc_type=etype, stderr_tail=stderr_tail)


def validated_action(reply: dict, arrays: dict, dim: int, stderr_tail: str) -> np.ndarray:
    """The action of an ``act`` reply: float64, shape (dim,), clipped to [-1, 1]; else a
    ``bad_action`` PolicyError."""
    want = f"a finite float array of shape ({dim},)"
    arr = arrays.get("action")
    if arr is None:
        what = str(reply.get("action_type") or "?")[:80]
        detail = reply.get("action_error")
        shown = str(reply.get("action_repr") or "")[:200]
        msg = f"act() must return {want}; it returned {what}"
        if detail:
            msg += f" ({str(detail)[:200]})"
        if shown:
            msg += f": {shown}"
        raise PolicyError("bad_action", msg, where="act", stderr_tail=stderr_tail)
    if arr.dtype.kind == "b":
        raise PolicyError("bad_action", f"act() must return {want}; it returned a bool "
                          "array", where="act", stderr_tail=stderr_tail)
    if arr.shape != (dim,):
        raise PolicyError("bad_action", f"act() must return {want}; it returned shape "
                          f"{tuple(arr.shape)}", where="act", stderr_tail=stderr_tail)
    action = arr.astype(np.float64)  # a fresh, writeable copy
    bad = ~np.isfinite(action)
    if bad.any():
        idx = np.flatnonzero(bad).tolist()
        raise PolicyError("bad_action", f"act() returned non-finite values "
                          f"{action[idx].tolist()} at indices {idx}", where="act",
                          stderr_tail=stderr_tail)
    np.clip(action, -1.0, 1.0, out=action)
    return action
