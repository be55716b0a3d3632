"""The LLM coding agent: a small tool-using loop (mini-swe-agent style) over the workspace.

Each of ``initial`` / ``improve`` / ``repair`` is one *session*: a fresh conversation (system
prompt + one task message filled from the workspace, see ``prompts/``) under the per-session
budget (``LLMClient``). Every model turn either calls tools (``list_files``, ``read_file``,
``write_file`` under policy/, sandboxed ``run_python``, ``submit``) or, for models without tool
calling (or that answer in text anyway), holds the complete ``policy.py`` in a fenced python
block, which is written to policy/policy.py and checked like ``submit``. The session ends at a
successful submit, at ``max_turns``, or when the client stops it (limits, provider errors);
whatever policy/ then holds is the candidate. A history that would overflow the model's context
window is condensed before the request (``window.py``); an action that fails the same way a third
time is pointed out to the model, and a fourth time ends the session (``loops.py``). With
``train_images`` (on by default), an improve/repair session whose Train feedback has key
frames (``feedback/gNN/frames/``) sends its first user message as text plus captioned PNG images
(OpenAI-style content parts; failed episodes first, at most ``MAX_PROMPT_FRAMES``); off for
text-only models. Fatal stops (bad key,
unknown model, replay miss) are re-raised so the run fails with that message.

Files: ``<run_dir>/llm/calls.jsonl`` (every request, appended as it returns) and
``<run_dir>/llm/cache/`` (responses, for ``replay``), where run_dir is the workspace's parent;
both can be set with ``transcript_path`` / ``cache_dir``.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, Optional

from clo.agents.tools import context
from clo.agents.tools.loops import LoopWatch
from clo.agents.tools.window import Window
from clo.agents.tools.workspace_tools import SPECS, WorkspaceTools, extract_policy
from clo.agents.config import ToolLoopAgentConfig
from clo.llm import LLMClient, SessionStopped
from clo.protocols import AgentTurn, Usage, Workspace

PROMPTS = Path(__file__).resolve().parent / "prompts"
NUDGE_TOOLS = ("Continue with the tools: write the policy with write_file('policy/policy.py', ...) and call "
               "submit(), or answer with the complete policy.py in one ```python block.")
NUDGE_TEXT = "Answer with the complete policy/policy.py in one ```python fenced block."
#: most Train key frames one session's first message shows (failed episodes first)
MAX_PROMPT_FRAMES = 24
NUDGE_CUT = ("Your answer was cut off (length limit). Write the policy in smaller pieces or more "
             "compactly, and finish it.")
#: what a model that repeats a failing action is told (clo/agents/tools/loops.py)
TOOL_HINT = ("Read the error above and change the call (other arguments or another tool), or write "
             "policy/policy.py with write_file and call submit().")
NO_CODE_HINT = ("An answer counts only when it holds the complete policy/policy.py, with class Policy, in one "
                "```python fenced block (or, with tools, a write_file call).")


def load_prompt(name: str) -> str:
    return re.sub(r"<!--.*?-->\n?", "", (PROMPTS / f"{name}.md").read_text(), flags=re.DOTALL).strip() + "\n"


def render(name: str, **values: str) -> str:
    text = load_prompt(name)
    for key, value in values.items():
        text = text.replace("{{" + key + "}}", str(value))
    return text


class _DefaultBudget:
    wall_clock_s, api_calls, cost_usd = 1800.0, 80, 20.0


_OPTIONS = ToolLoopAgentConfig  # the defaults of the agent=tools options have their home there


class ToolLoopAgent:
    """agent=tools (``conf/agent/tools.yaml``): an LLM ``model=`` drives the tool loop."""

    name = "tools"

    def __init__(self, model: Any, seed: int = 0, budget: Any = None, *, sandbox: str = "auto",
                 tool_calling: bool = _OPTIONS.tool_calling, max_turns: int = _OPTIONS.max_turns,
                 python_timeout_s: float = _OPTIONS.python_timeout_s,
                 max_tool_output_chars: int = _OPTIONS.max_tool_output_chars,
                 train_images: bool = _OPTIONS.train_images,
                 transcript_path: Optional[Path] = None, cache_dir: Optional[Path] = None,
                 replay: Optional[bool] = None):
        self.cfg, self.seed, self.budget = model, seed, budget or _DefaultBudget()
        self.sandbox = sandbox
        self.transcript_path, self.cache_dir, self.replay = transcript_path, cache_dir, replay
        self.tool_calling, self.max_turns = bool(tool_calling), int(max_turns)
        self.python_timeout_s, self.max_tool_output_chars = float(python_timeout_s), int(max_tool_output_chars)
        self.train_images = bool(train_images)
        self.sessions = 0

    # ------------------------------------------------------------------ CodingAgent
    def initial(self, ws: Workspace) -> AgentTurn:
        return self._session(ws, "initial")

    def improve(self, ws: Workspace) -> AgentTurn:
        return self._session(ws, "improve")

    def repair(self, ws: Workspace) -> AgentTurn:
        return self._session(ws, "repair")

    # ------------------------------------------------------------------ prompts
    def prompts(self, ws: Workspace, kind: str) -> tuple[str, str]:
        b = self.budget
        budget = (f"at most {int(getattr(b, 'api_calls', 80))} model calls and "
                  f"{float(getattr(b, 'wall_clock_s', 1800)) / 60:.0f} minutes")
        system = render("system", protocol=load_prompt("protocol_tools" if self.tool_calling else "protocol_text"),
                        budget=budget)
        iface = {}
        try:
            iface = ws.interface()
        except (OSError, ValueError):
            pass
        instruction = iface.get("instruction") or iface.get("instruction_example") or \
            f"task {iface.get('task', '?')} (see interface.md)"
        archive = ""
        if ws.archive.exists():
            archive = render("archive", archive_listing=context.archive_listing(ws, with_code=not self.tool_calling))
        g = context.feedback_generation(ws, kind)
        values = dict(instruction=instruction, archive=archive,
                      interface_md=ws.interface_md.read_text() if ws.interface_md.exists() else "(missing)",
                      demo_summary=context.demo_summary(ws))
        if kind != "initial":
            cur = {}
            try:
                cur = ws.current()
            except (OSError, ValueError):
                pass
            values.update(generation=cur.get("generation", "?"), parent=g if g is not None else "?",
                          policy_code=context.policy_code(ws), history=context.history_summary(ws),
                          train_feedback=context.train_feedback(ws, g), val_summary=context.val_summary(ws, g))
        return system, render(kind, **values)

    def frames(self, ws: Workspace, kind: str) -> list[dict]:
        """The Train key frames an improve/repair session shows (none with ``train_images`` off)."""
        if not self.train_images or kind == "initial":
            return []
        return context.train_frames(ws, context.feedback_generation(ws, kind), limit=MAX_PROMPT_FRAMES)

    # ------------------------------------------------------------------ the loop
    def _session(self, ws: Workspace, kind: str) -> AgentTurn:
        self.sessions += 1
        session = f"{self.sessions:02d}-{kind}"
        client = self._client(ws, session)
        tools = WorkspaceTools(ws, python_timeout_s=self.python_timeout_s, sandbox=self.sandbox,
                               max_output_chars=self.max_tool_output_chars)
        system, user = self.prompts(ws, kind)
        frames = self.frames(ws, kind)
        content = [{"type": "text", "text": user}, *context.frame_content(frames)] if frames else user
        turn = AgentTurn()
        ev = turn.transcript.append
        ev({"event": "session_start", "session": session, "kind": kind, "model": client.model,
            "tool_calling": self.tool_calling, "system": system, "user": user,
            "images": [f["file"] for f in frames],
            "calls_file": str(client.transcript_path)})
        client.log_event({"event": "session_start", "kind": kind, "model": client.model, "replay": client.replay})
        stop: Optional[SessionStopped] = None
        try:
            self._converse(client, tools, [{"role": "system", "content": system},
                                           {"role": "user", "content": content}], ev)
        except SessionStopped as exc:
            stop = exc
            ev({"event": "session_stopped", "kind": exc.kind, "reason": exc.reason, "fatal": exc.fatal})
            if exc.fatal:
                raise
        finally:
            u = client.usage
            turn.usage = Usage(u.calls, u.prompt_tokens, u.completion_tokens, u.cost_usd)
            turn.references_used = list(tools.references)
            end = {"event": "session_end", "session": session, "kind": kind, "submitted": tools.submitted,
                   "notes": tools.notes, "files_written": sorted(set(tools.written)),
                   "stopped": stop.kind if stop else ("max_turns" if not tools.submitted else None),
                   "totals": client.totals(), "elapsed_s": round(client.elapsed_s, 3)}
            ev(end)
            client.log_event(end)
        return turn

    def _client(self, ws: Workspace, session: str) -> LLMClient:
        """One session's client; its call log and response cache sit beside the workspace."""
        run_dir = Path(ws.root).resolve().parent
        return LLMClient(self.cfg, self.budget,
                         transcript_path=self.transcript_path or run_dir / "llm" / "calls.jsonl",
                         cache_dir=self.cache_dir or self.cfg.cache_dir or run_dir / "llm" / "cache",
                         replay=self.replay, seed=self.seed, session=session)

    def _converse(self, client: LLMClient, tools: WorkspaceTools, messages: list[dict], ev) -> None:
        """Model turns until a successful submit or ``max_turns``; a limit raises SessionStopped."""
        def log(record: dict) -> None:
            ev(record)
            client.log_event(record)

        window = Window(client, tools.policy / "policy.py", SPECS if self.tool_calling else None)
        watch = LoopWatch(log)
        for _ in range(self.max_turns):
            comp = window.send(messages, lambda sent: client.complete(sent, tools=window.tools), log)
            messages.append({k: v for k, v in comp.message.items() if k in ("role", "content", "tool_calls")})
            ev({"event": "assistant", "content": comp.content, "tool_calls": comp.tool_calls,
                "finish_reason": comp.finish_reason, "prompt_tokens": comp.prompt_tokens,
                "completion_tokens": comp.completion_tokens, "cost_usd": comp.cost_usd, "cached": comp.cached})
            if comp.tool_calls:
                self._call_tools(comp.tool_calls, tools, messages, ev, watch)
                if tools.submitted:
                    return
                continue
            code = extract_policy(comp.content)
            if code is not None:
                result = tools.submit_code(code)
                ev({"event": "text_submission", "result": result})
                if tools.submitted:
                    return
                note = watch.failed(code, result, "submitting this code", "Read the error and change the code.")
                messages.append({"role": "user", "content": result + "\nFix it and answer again." + note})
                continue
            nudge = NUDGE_CUT if comp.finish_reason == "length" else (NUDGE_TOOLS if self.tool_calling else NUDGE_TEXT)
            messages.append({"role": "user", "content": nudge + watch.failed(comp.content, nudge, "the same answer",
                                                                             NO_CODE_HINT)})

    @staticmethod
    def _call_tools(calls: list[dict], tools: WorkspaceTools, messages: list[dict], ev, watch: LoopWatch) -> None:
        """Run the answer's tool calls; the same call failing the same way again is a loop."""
        for tc in calls:
            name, args = tc["function"]["name"], tc["function"].get("arguments")
            result = tools.call(name, args)
            ev({"event": "tool", "name": name, "arguments": _short(args, 4000), "result": _short(result, 4000)})
            if _failed(name, result):
                result += watch.failed(f"{name}({_canonical(args)})", result, f"the call {name}(...)", TOOL_HINT)
            messages.append({"role": "tool", "tool_call_id": tc["id"], "content": result})


def _failed(tool: str, result: str) -> bool:
    """Whether a tool's result reports a failure (run_python: a nonzero exit or a timeout)."""
    return result.startswith(("error:", "refused:", "not submitted:")) or \
        (tool == "run_python" and not result.startswith("[exit status 0"))


def _canonical(arguments: Any) -> str:
    try:
        return json.dumps(arguments if isinstance(arguments, dict) else json.loads(arguments or "{}"), sort_keys=True)
    except (TypeError, ValueError):
        return str(arguments)


def _short(value: Any, n: int) -> Any:
    text = value if isinstance(value, str) else json.dumps(value, default=str)
    return text if len(text) <= n else text[:n] + f"... [{len(text) - n} more characters]"
