"""agent=mini_swe_agent (``conf/agent/mini_swe_agent.yaml``): mini-swe-agent's own ``DefaultAgent``
in the workspace.

Each of ``initial`` / ``improve`` / ``repair`` is one session: a fresh DefaultAgent with
mini-swe-agent's system template (and its observation / format-error templates) and clo's
instance message (``prompts/``, the same facts the tool loop gets). Its model is
:class:`~clo.agents.mini_swe.model.ClientModel` (every request through clo's ``LLMClient``) and its
environment :class:`~clo.agents.mini_swe.environment.SandboxEnvironment` (every bash command in the
policy sandbox). The session ends when the agent submits a policy that loads, at ``max_steps``,
after repeated format errors, when a command fails the same way a fourth time (a loop), or when
the client stops it (limits, provider errors; fatal stops are re-raised so the run fails with that
message); whatever ``policy/`` then holds is the candidate. A history that would overflow the
model's context window is condensed before the request, as in the tool loop.

Files: mini-swe-agent's trajectory, saved after every step to
``<run_dir>/llm/mini_swe_agent/<session>.traj.json`` and kept in the generation's directory
(``AgentTurn.artifacts``); ``llm/calls.jsonl`` and ``llm/cache/`` as for the tool loop.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Optional

from clo.agents.tools import context
from clo.agents.tools.agent import MAX_PROMPT_FRAMES, _DefaultBudget
from clo.agents.tools.loops import LoopWatch
from clo.agents.config import MiniSweAgentConfig
from clo.llm import LLMClient, SessionStopped
from clo.protocols import AgentTurn, Usage, Workspace

PROMPTS = Path(__file__).resolve().parent / "prompts"
_OPTIONS = MiniSweAgentConfig  # the defaults of the agent=mini_swe_agent options have their home there
IMAGE = "<MSWEA_MULTIMODAL_CONTENT><CONTENT_TYPE>image_url</CONTENT_TYPE>{}</MSWEA_MULTIMODAL_CONTENT>"


def import_mini_swe_agent():
    """mini-swe-agent's modules, quietly, or a clear error naming the extra to install."""
    os.environ.setdefault("MSWEA_SILENT_STARTUP", "1")
    try:
        import minisweagent
        from minisweagent.agents.default import DefaultAgent
    except ImportError as exc:
        raise SessionStopped(f"agent=mini_swe_agent needs mini-swe-agent ({exc}): pip install -e '.[agents]' "
                             "in clo's checkout",
                             "credentials") from None
    return minisweagent, DefaultAgent


def render(name: str, **values: Any) -> str:
    text = re.sub(r"<!--.*?-->\n?", "", (PROMPTS / f"{name}.md").read_text(), flags=re.DOTALL)
    for key, value in values.items():
        text = text.replace("{{" + key + "}}", str(value))
    return text.strip() + "\n"


def mini_templates(tool_calling: bool) -> dict:
    """mini-swe-agent's own system, observation and format-error templates."""
    import yaml

    minisweagent, _ = import_mini_swe_agent()
    name = "mini.yaml" if tool_calling else "mini_textbased.yaml"
    cfg = yaml.safe_load((Path(minisweagent.package_dir) / "config" / name).read_text())
    return {"system": cfg["agent"]["system_template"], "observation": cfg["model"]["observation_template"],
            "format_error": cfg["model"]["format_error_template"]}


class MiniSweAgent:
    """agent=mini_swe_agent: an LLM ``model=`` drives mini-swe-agent's DefaultAgent."""

    name = "mini_swe_agent"

    def __init__(self, model: Any, seed: int = 0, budget: Any = None, *, sandbox: str = "auto",
                 tool_calling: bool = _OPTIONS.tool_calling, max_steps: int = _OPTIONS.max_steps,
                 command_timeout_s: float = _OPTIONS.command_timeout_s,
                 max_output_chars: int = _OPTIONS.max_output_chars, train_images: bool = _OPTIONS.train_images,
                 cache_dir: Optional[Path] = None, replay: Optional[bool] = None):
        import_mini_swe_agent()  # fail at start, not in the first session
        self.cfg, self.seed, self.budget, self.sandbox = model, seed, budget, sandbox
        self.tool_calling, self.max_steps = bool(tool_calling), int(max_steps)
        self.command_timeout_s, self.max_output_chars = float(command_timeout_s), int(max_output_chars)
        self.train_images, self.cache_dir, self.replay = bool(train_images), cache_dir, replay
        self.sessions = 0

    def initial(self, ws: Workspace) -> AgentTurn:
        return self._session(ws, "initial")

    def improve(self, ws: Workspace) -> AgentTurn:
        return self._session(ws, "improve")

    def repair(self, ws: Workspace) -> AgentTurn:
        return self._session(ws, "repair")

    # ------------------------------------------------------------------ prompts
    def instance(self, ws: Workspace, kind: str) -> str:
        """The session's task message, from the workspace."""
        iface = _read(ws.interface)
        instruction = iface.get("instruction") or iface.get("instruction_example") or \
            f"task {iface.get('task', '?')} (see interface.md)"
        g = context.feedback_generation(ws, kind)
        cur = _read(ws.current) if kind != "initial" else {}
        nn = f"{g:02d}" if g is not None else "NN"
        session = render(kind, generation=cur.get("generation", "?"), parent=g if g is not None else "?",
                         parent_nn=nn)
        feedback = ""
        if kind != "initial":
            feedback = render("feedback", history=context.history_summary(ws), val_summary=context.val_summary(ws, g),
                              parent=g if g is not None else "?", train_feedback=context.train_feedback(ws, g),
                              frames=self._frames(ws, g))
        b = self.budget
        budget = (f"at most {min(self.max_steps, int(getattr(b, 'api_calls', self.max_steps)))} model calls and "
                  f"{float(getattr(b, 'wall_clock_s', 1800)) / 60:.0f} minutes")
        frames_note = "; `gNN/frames/`: key frames of Train episodes (PNG)" if self.train_images else ""
        return render("instance", instruction=instruction, session=session.strip(), frames_note=frames_note,
                      timeout_s=f"{self.command_timeout_s:g}", budget=budget,
                      interface_md=ws.interface_md.read_text() if ws.interface_md.exists() else "(missing)",
                      demo_summary=context.demo_summary(ws), feedback=feedback)

    def _frames(self, ws: Workspace, g: Optional[int]) -> str:
        """Train key frames as mini-swe-agent multimodal content (none for a text-only model)."""
        if not self.train_images or g is None:
            return ""
        parts = [f"{f['caption']}:\n" + IMAGE.format(context.png_data_url(f["path"]))
                 for f in context.train_frames(ws, g, limit=MAX_PROMPT_FRAMES)]
        return "\n# Key frames of Train episodes\n\n" + "\n".join(parts) if parts else ""

    # ------------------------------------------------------------------ the session
    def _session(self, ws: Workspace, kind: str) -> AgentTurn:
        from clo.agents.mini_swe.environment import SandboxEnvironment
        from clo.agents.mini_swe.model import ClientModel

        _, DefaultAgent = import_mini_swe_agent()
        self.sessions += 1
        session = f"{self.sessions:02d}-{kind}"
        client = self._client(ws, session)
        turn = AgentTurn()
        ev = turn.transcript.append

        def log(record: dict) -> None:
            ev(record)
            client.log_event(record)

        templates = mini_templates(self.tool_calling)
        model = ClientModel(client, tool_calling=self.tool_calling, observation_template=templates["observation"],
                            format_error_template=templates["format_error"], multimodal=self.train_images,
                            policy_file=ws.policy_dir / "policy.py", log=log)
        env = SandboxEnvironment(ws, backend=self.sandbox, timeout_s=self.command_timeout_s,
                                 max_output_chars=self.max_output_chars, watch=LoopWatch(log))
        traj = Path(ws.root).resolve().parent / "llm" / "mini_swe_agent" / f"{session}.traj.json"
        agent = DefaultAgent(model, env, system_template=templates["system"], instance_template="{{task}}",
                             step_limit=self.max_steps, cost_limit=0.0, output_path=traj)
        ev({"event": "session_start", "session": session, "kind": kind, "agent": self.name, "model": client.model,
            "tool_calling": self.tool_calling, "trajectory": traj.name, "calls_file": str(client.transcript_path)})
        client.log_event({"event": "session_start", "kind": kind, "model": client.model, "replay": client.replay,
                          "agent": self.name})
        stop: Optional[SessionStopped] = None
        exit_status = ""
        try:
            exit_status = agent.run(self.instance(ws, kind)).get("exit_status", "")
        except SessionStopped as exc:
            stop = exc
            ev({"event": "session_stopped", "kind": exc.kind, "reason": exc.reason, "fatal": exc.fatal})
            if exc.fatal:
                raise
        finally:
            env.close()
            u = client.usage
            turn.usage = Usage(u.calls, u.prompt_tokens, u.completion_tokens, u.cost_usd)
            if traj.exists():
                turn.artifacts[f"mini_swe_agent_{session}.traj.json"] = traj.read_text()
            end = {"event": "session_end", "session": session, "kind": kind, "submitted": env.submitted,
                   "exit_status": exit_status or (stop.kind if stop else ""), "commands": env.commands,
                   "stopped": stop.kind if stop else (None if env.submitted else exit_status or "no_submit"),
                   "totals": client.totals(), "elapsed_s": round(client.elapsed_s, 3)}
            ev(end)
            client.log_event(end)
        return turn

    def _client(self, ws: Workspace, session: str) -> LLMClient:
        run_dir = Path(ws.root).resolve().parent
        return LLMClient(self.cfg, self.budget or _DefaultBudget(), transcript_path=run_dir / "llm" / "calls.jsonl",
                         cache_dir=self.cache_dir or self.cfg.cache_dir or run_dir / "llm" / "cache",
                         replay=self.replay, seed=self.seed, session=session)


def _read(reader) -> dict:
    try:
        return reader()
    except (OSError, ValueError):
        return {}
