"""The reset/act calls of :class:`~clo.runtime.policy_process.PolicyProcess`: one request, the
child's ``fetch`` requests answered (each lazy field produced at most once per call, its
rendering time not counted as the policy's), the final reply, and which time limit applies.
"""
from __future__ import annotations

import time
from typing import Any, Optional

import clo.runtime.protocol as protocol
from clo.runtime.policy_messages import CallState, MessageEncoder, field_message
from clo.runtime.sandbox import SandboxConfig


class PolicyCalls:
    """Mixin of ``PolicyProcess``: the request/fetch/reply exchange of one reset/act call.

    Uses the process's ``_send`` / ``_recv`` / ``_fail`` / ``_exception_error`` and updates its
    timing and fetch counters."""

    config: SandboxConfig
    episode_policy_s: float
    total_policy_s: float
    total_fetch_s: float
    calls: int
    last_fetches: dict
    fetch_counts: dict
    _call_id: int
    _messages: MessageEncoder
    _shm: Optional[protocol.ShmWriter]

    def _call(self, op: str, eager, lazy, absent, fetch) -> tuple[dict, dict]:
        """Send one reset/act request, serve the child's fetches, return its final reply."""
        msg = self._messages.call(op, self._call_id + 1, eager, lazy, absent, fetch is not None)
        self._call_id += 1
        budget, limit = self._time_budget(op)
        call = CallState(op, self._call_id, budget, time.monotonic() + limit, set(msg.lazy), fetch)
        t0 = time.monotonic()
        self.last_fetches = {}
        self._send(msg.header, msg.arrays, call.deadline, op)
        self._messages.sent(msg)
        reply, arrays = self._serve(call)
        elapsed = time.monotonic() - t0 - call.fetch_s
        self.episode_policy_s += elapsed
        self.total_policy_s += elapsed
        self.total_fetch_s += call.fetch_s
        self.calls += 1
        if call.pending_exc is not None:
            raise call.pending_exc
        if reply.get("op") == "error":
            raise self._exception_error(reply, op)
        return reply, arrays

    def _time_budget(self, op: str) -> tuple[str, float]:
        """Which limit applies to this call (the step's, or the episode's remainder), and its value."""
        cfg = self.config
        remaining_episode = cfg.episode_timeout_s - self.episode_policy_s
        if remaining_episode <= 0:
            self._fail("timeout", f"the policy used up its per-episode time budget "
                       f"(episode_timeout_s={cfg.episode_timeout_s} s)", op)
        if cfg.step_timeout_s <= remaining_episode:
            return "step_timeout_s", cfg.step_timeout_s
        return "episode_timeout_s", remaining_episode

    def _serve(self, call: CallState) -> tuple[dict, dict]:
        """Answer the child's fetches of ``call`` until its ``done`` / ``error`` reply."""
        while True:
            reply, arrays = self._recv(call.deadline, call.op, call.budget)
            rop = reply.get("op")
            if rop == "fetch" and reply.get("id") == call.id:
                self._answer_fetch(call, reply.get("name"))
                continue
            if rop in ("done", "error") and reply.get("id") == call.id:
                return reply, arrays
            self._fail("protocol", f"unexpected message {str(rop)[:40]!r} from the policy "
                       f"process during {call.op}", call.op)

    def _answer_fetch(self, call: CallState, name: Any) -> None:
        """Send lazy field ``name`` (produced once per call; rendering time is not the policy's)."""
        if not isinstance(name, str) or name not in call.lazy:
            self._fail("protocol", f"the policy process asked for field "
                       f"{str(name)[:80]!r}, which is not a lazy field of this step", call.op)
        msg = call.fetched.get(name)
        if msg is None:
            tf = time.monotonic()
            msg, exc = field_message(name, call.fetch)
            call.pending_exc = call.pending_exc or exc
            call.simulator_time(time.monotonic() - tf)
            call.fetched[name] = msg
            self.fetch_counts[name] = self.fetch_counts.get(name, 0) + 1
        self.last_fetches[name] = self.last_fetches.get(name, 0) + 1
        head, value = msg
        if value is None:
            self._send(head, None, call.deadline, call.op)
            return
        specs = None
        if self._shm is not None and value.nbytes >= protocol.SHM_MIN_BYTES:
            tf = time.monotonic()
            specs = self._shm.put({"value": value})
            call.simulator_time(time.monotonic() - tf)  # the copy into the segment is ours, too
        if specs is None:
            self._send(head, {"value": value}, call.deadline, call.op)
        else:
            self._messages.shm_bytes += value.nbytes
            self._send(dict(head, shm=specs), None, call.deadline, call.op)
