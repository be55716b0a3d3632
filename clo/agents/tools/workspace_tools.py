"""The agent's tools over one workspace: list, read, write (policy/ only), sandboxed Python, submit.

Paths are relative to the workspace root (an absolute path is accepted only inside it). ``..``
that leaves the workspace, and symlinks that lead out of it, are refused; the archive (a link to
read-only references) is readable and never writable; writes go under ``policy/`` only, the
package that is snapshotted and executed.
"""
from __future__ import annotations

import ast
import json
import os
import re
from pathlib import Path

from clo.agents.tools.pysandbox import run_python
from clo.protocols import Workspace

MAX_WRITE_CHARS = 256 * 1024

SPECS = [
    {"type": "function", "function": {
        "name": "list_files", "description": "List files and folders under a workspace path (3 levels).",
        "parameters": {"type": "object", "properties": {
            "path": {"type": "string", "description": "folder relative to the workspace root, e.g. '.' or 'feedback'"}},
            "required": []}}},
    {"type": "function", "function": {
        "name": "read_file", "description": "Read a text file of the workspace (long files come in pages).",
        "parameters": {"type": "object", "properties": {
            "path": {"type": "string"}, "offset": {"type": "integer", "description": "character offset"}},
            "required": ["path"]}}},
    {"type": "function", "function": {
        "name": "write_file", "description": "Create or overwrite a file under policy/ with the given content.",
        "parameters": {"type": "object", "properties": {
            "path": {"type": "string", "description": "e.g. policy/policy.py"},
            "content": {"type": "string", "description": "the complete file content"}},
            "required": ["path", "content"]}}},
    {"type": "function", "function": {
        "name": "run_python", "description": (
            "Run Python code in a sandbox (workspace as read-only working directory, numpy and h5py, "
            "no simulator, no network) and return its printed output."),
        "parameters": {"type": "object", "properties": {"code": {"type": "string"}}, "required": ["code"]}}},
    {"type": "function", "function": {
        "name": "submit", "description": "Finish the session with the current policy/ package (it is checked first).",
        "parameters": {"type": "object", "properties": {
            "notes": {"type": "string", "description": "one or two sentences on what changed"}}, "required": []}}},
]

CHECK_CODE = r'''
import json, sys
sys.path.insert(0, "policy")
import policy as _m
P = getattr(_m, "Policy", None)
assert P is not None, "policy/policy.py defines no class Policy"
for name in ("reset", "act"):
    assert callable(getattr(P, name, None)), f"Policy has no method {name}()"
iface = json.load(open("interface.json")) if __import__("os").path.exists("interface.json") else {}
P(iface)
print("POLICY_CHECK_OK")
'''

_FENCE = re.compile(r"```[ \t]*(?:python|py|python3)?[ \t]*\n(.*?)```", re.DOTALL | re.IGNORECASE)


def extract_policy(text: str) -> str | None:
    """The last fenced Python block that defines ``class Policy`` (text protocol), or None."""
    blocks = [b for b in _FENCE.findall(text or "") if re.search(r"^class\s+Policy\b", b, re.MULTILINE)]
    return blocks[-1].strip() + "\n" if blocks else None


def _within(p: Path, root: Path) -> bool:
    return p == root or root in p.parents


class WorkspaceTools:
    def __init__(self, ws: Workspace, *, python_timeout_s: float = 60.0, sandbox: str = "auto",
                 max_output_chars: int = 12000):
        self.root = Path(os.path.abspath(ws.root))
        self.ws = Workspace(self.root)
        self.policy = self.root / "policy"
        self.archive = self.root / "archive"
        self.python_timeout_s, self.sandbox, self.max_output = python_timeout_s, sandbox, max_output_chars
        self.submitted = False
        self.notes = ""
        self.written: list[str] = []
        self.references: list[str] = []

    # ------------------------------------------------------------------ paths
    def _resolve(self, path: str | None, write: bool = False) -> Path:
        raw = str(path or ".").strip() or "."
        cand = Path(os.path.normpath(raw if os.path.isabs(raw) else self.root / raw))
        if not _within(cand, self.root):
            raise PermissionError(f"{raw!r} is outside the workspace; use paths relative to the workspace root")
        real = Path(os.path.realpath(cand))
        if write:
            if _within(cand, self.archive):
                raise PermissionError("archive/ is read-only")
            if not _within(cand, self.policy) or cand == self.policy:
                raise PermissionError(f"{raw!r}: files can only be written under policy/ (the package that runs)")
            if not _within(real, Path(os.path.realpath(self.policy))):
                raise PermissionError(f"{raw!r} leads out of policy/ through a link")
            return cand
        allowed = [Path(os.path.realpath(self.root))]
        if self.archive.exists():
            allowed.append(Path(os.path.realpath(self.archive)))
        if not any(_within(real, a) for a in allowed):
            raise PermissionError(f"{raw!r} leads out of the workspace through a link")
        return cand

    def _rel(self, p: Path) -> str:
        return str(p.relative_to(self.root)) if p != self.root else "."

    # ------------------------------------------------------------------ tools
    def list_files(self, path: str = ".") -> str:
        base = self._resolve(path)
        if not base.exists():
            return f"error: {path!r} does not exist"
        if base.is_file():
            return f"{self._rel(base)} ({base.stat().st_size} bytes)"
        out: list[str] = []

        def walk(d: Path, depth: int) -> None:
            for p in sorted(d.iterdir()):
                if p.name == "__pycache__" or len(out) >= 300:
                    continue
                if p.is_dir():
                    out.append(f"{self._rel(p)}/" + (" (read-only)" if p == self.archive else ""))
                    if depth < 3:
                        walk(p, depth + 1)
                else:
                    out.append(f"{self._rel(p)} ({p.stat().st_size} bytes)")

        walk(base, 1)
        return "\n".join(out) if out else "(empty)"

    def read_file(self, path: str, offset: int = 0) -> str:
        p = self._resolve(path)
        if not p.is_file():
            return f"error: {path!r} is not a file" + (" (it is a folder: use list_files)" if p.is_dir() else "")
        data = p.read_bytes()
        if b"\0" in data[:8192]:
            return (f"{self._rel(p)} is a binary file ({len(data)} bytes): inspect it with run_python "
                    "(h5py for .hdf5, numpy.load for .npz/.npy)")
        if _within(p, self.archive) and self._rel(p) not in self.references:
            self.references.append(self._rel(p))
        text = data.decode("utf-8", "replace")
        offset = max(0, int(offset or 0))
        chunk = text[offset: offset + self.max_output]
        more = len(text) - offset - len(chunk)
        tail = f"\n[... {more} more characters: read_file({self._rel(p)!r}, offset={offset + len(chunk)})]" if more > 0 else ""
        return chunk + tail

    def write_file(self, path: str, content: str) -> str:
        p = self._resolve(path, write=True)
        if not isinstance(content, str):
            return "error: content must be a string"
        if len(content) > MAX_WRITE_CHARS:
            return f"error: content too long ({len(content)} > {MAX_WRITE_CHARS} characters)"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(content)
        self.written.append(self._rel(p))
        note = ""
        if p.suffix == ".py":
            try:
                ast.parse(content, filename=self._rel(p))
            except SyntaxError as exc:
                note = f"\nwarning: {self._rel(p)} does not parse: {exc.msg} (line {exc.lineno})"
        return f"wrote {self._rel(p)} ({len(content)} characters){note}"

    def run_python(self, code: str) -> str:
        r = run_python(str(code), self.root, timeout_s=self.python_timeout_s, backend=self.sandbox)
        return r.text(self.max_output)

    def check_policy(self) -> tuple[bool, str]:
        p = self.policy / "policy.py"
        if not p.is_file():
            return False, "policy/policy.py does not exist: write it with write_file first"
        try:
            tree = ast.parse(p.read_text(), filename="policy/policy.py")
        except SyntaxError as exc:
            return False, f"policy/policy.py does not parse: {exc.msg} (line {exc.lineno}): {exc.text!r}"
        if not any(isinstance(n, ast.ClassDef) and n.name == "Policy" for n in tree.body):
            return False, "policy/policy.py defines no top-level class Policy"
        r = run_python(CHECK_CODE, self.root, timeout_s=min(60.0, self.python_timeout_s + 20), backend=self.sandbox)
        if "POLICY_CHECK_OK" not in r.output or r.returncode != 0:
            return False, "the policy does not load: importing policy/policy.py and constructing " \
                          "Policy(interface) failed:\n" + r.text(self.max_output)
        return True, "ok"

    def submit(self, notes: str = "") -> str:
        ok, msg = self.check_policy()
        if not ok:
            return f"not submitted: {msg}"
        self.submitted, self.notes = True, str(notes or "")
        return "submitted: policy/policy.py loads and Policy(interface) constructs"

    def submit_code(self, code: str) -> str:
        """Text protocol: write the answer's code block to policy/policy.py, then submit."""
        self.write_file("policy/policy.py", code)
        return self.submit("text protocol: policy.py from a fenced code block")

    # ------------------------------------------------------------------ dispatch
    def call(self, name: str, arguments: str | dict | None) -> str:
        try:
            args = arguments if isinstance(arguments, dict) else json.loads(arguments or "{}")
            if not isinstance(args, dict):
                raise ValueError("arguments must be a JSON object")
        except ValueError as exc:
            return f"error: the arguments of {name} are not a JSON object: {exc}"
        fn = {"list_files": self.list_files, "read_file": self.read_file, "write_file": self.write_file,
              "run_python": self.run_python, "submit": self.submit}.get(name)
        if fn is None:
            return f"error: unknown tool {name!r}; tools: list_files, read_file, write_file, run_python, submit"
        try:
            return fn(**args)
        except PermissionError as exc:
            return f"refused: {exc}"
        except TypeError as exc:
            return f"error: bad arguments for {name}: {exc}"
        except Exception as exc:  # noqa: BLE001 - a tool failure is feedback for the model
            return f"error: {name} failed: {type(exc).__name__}: {exc}"
