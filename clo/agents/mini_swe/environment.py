"""mini-swe-agent's ``Environment`` protocol: each bash command in clo's policy sandbox.

The workspace is the working directory and is writable but for the entries the method writes
(interface, demos, feedback) and the archive, which stay read-only; no network; a cleared
environment without API keys; numpy and h5py importable, the simulator stack not; a per-command
timeout and output limit. ``echo COMPLETE_TASK_AND_SUBMIT_FINAL_OUTPUT`` submits once
``policy/policy.py`` loads and ``Policy(interface)`` constructs; until then the agent is told why not.
A command that fails the same way a third time is pointed out to the agent (Python source run as
bash: how to write a file with a heredoc), a fourth time ends the session
(``clo/agents/tools/loops.py``).
"""
from __future__ import annotations

import re
import shutil
import tempfile
from pathlib import Path
from typing import Any

from minisweagent.exceptions import Submitted

from clo.agents.tools.loops import LoopWatch
from clo.agents.tools.pysandbox import own_workspace, run_bash, session_uid
from clo.agents.tools.workspace_tools import WorkspaceTools
from clo.protocols import Workspace

SUBMIT = "COMPLETE_TASK_AND_SUBMIT_FINAL_OUTPUT"
#: bash's answer to Python source run as a command
PYTHON_IN_BASH = re.compile(r"\b(?:import|from|class|def|return): command not found")
HEREDOC_HINT = ("Every command runs in bash, and that command is Python source: bash answered "
                "`import: command not found`. To write the policy, put the source in a heredoc:\n"
                "cat > policy/policy.py <<'EOF'\n<the complete Python source>\nEOF\n"
                "and to run Python, use: python - <<'EOF'\n<code>\nEOF")
COMMAND_HINT = ("Read the output above and change the command (to write a file: "
                "cat > policy/policy.py <<'EOF' ... EOF).")


class SandboxEnvironment:
    def __init__(self, ws: Workspace, *, backend: str, timeout_s: float, max_output_chars: int, watch: LoopWatch):
        self.ws, self.backend, self.watch = ws, backend, watch
        self.timeout_s, self.max_output_chars = float(timeout_s), int(max_output_chars)
        self.config = {"backend": backend, "timeout_s": self.timeout_s, "max_output_chars": self.max_output_chars}
        self.home = Path(tempfile.mkdtemp(prefix="clo-mswea-home-"))
        self.uid = session_uid(backend)
        if self.uid is not None:
            own_workspace(ws.root, self.uid)
        self.commands = 0
        self.submitted = False

    def execute(self, action: dict, cwd: str = "", *, timeout: int | None = None) -> dict[str, Any]:
        self.commands += 1
        r = run_bash(str(action.get("command", "")), self.ws.root, self.home, timeout_s=self.timeout_s,
                     backend=self.backend, uid=self.uid)
        output = {"output": self._cut(r.output), "returncode": r.returncode,
                  "exception_info": f"the command timed out after {self.timeout_s:g} s and was killed"
                  if r.timed_out else ""}
        lines = r.output.lstrip().splitlines()
        if lines and lines[0].strip() == SUBMIT and r.returncode == 0:
            self._submit("\n".join(lines[1:]), output)
        if output["returncode"] != 0 or r.timed_out:
            output["output"] += self._failed(str(action.get("command", "")), output["output"])
        return output

    def _failed(self, command: str, output: str) -> str:
        """What to add to a failed command's output (the same failure again is a loop)."""
        if PYTHON_IN_BASH.search(output):
            return self.watch.failed("Python source as a bash command", "bash: import: command not found",
                                     "a command holding Python source", HEREDOC_HINT)
        return self.watch.failed(command, output, "the same command", COMMAND_HINT)

    def _submit(self, notes: str, output: dict) -> None:
        ok, why = WorkspaceTools(self.ws, sandbox=self.backend).check_policy()
        if not ok:
            output["output"] = f"not submitted: {why}\nFix policy/policy.py and submit again."
            output["returncode"] = 1
            return
        self.submitted = True
        raise Submitted({"role": "exit", "content": notes,
                         "extra": {"exit_status": "Submitted", "submission": notes}})

    def _cut(self, text: str) -> str:
        n = self.max_output_chars
        if len(text) <= n:
            return text
        return (text[: n // 2] + f"\n[... {len(text) - n} characters elided; print less, or write to a file and "
                "read parts of it ...]\n" + text[-n // 2:])

    def close(self) -> None:
        shutil.rmtree(self.home, ignore_errors=True)

    def get_template_vars(self, **kwargs: Any) -> dict[str, Any]:
        return {"cwd": ".", "timeout_s": self.timeout_s}  # the workspace; no host path in a prompt

    def serialize(self) -> dict:
        return {"info": {"config": {"environment": dict(self.config, uid=self.uid),
                                    "environment_type": f"{__name__}.{type(self).__name__}"}}}
