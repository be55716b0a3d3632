"""A scripted OpenAI-compatible chat-completions server for tests (stdlib only).

``FakeLLMServer(script)`` listens on 127.0.0.1 (a free port) in a daemon thread and answers
``POST /v1/chat/completions`` with the next entry of ``script``; every request that reaches it is
recorded (path, headers, parsed JSON body) in ``server.requests``, also the ones answered with an
error. A script entry is one of:

``reply(content=..., tool_calls=[...], usage=(prompt, completion))``  a 200 chat completion
``error(status, message, retry_after=None)``  an OpenAI-style error body with that HTTP status
                            (429, 500, 401, ...), and a Retry-After header when given
``hang(seconds)``           accept the request and answer nothing for that long (client timeout)
a callable ``f(body) -> entry``  decided from the request body

Every answer names a ``model`` (``served_model``, else the requested one) and carries
``system_fingerprint`` FINGERPRINT. When the script is exhausted the server answers 500 ``script exhausted`` (so a test that makes more
calls than it scripted fails loudly instead of hanging).

``FakeLLMServer(script, context_window=N)`` enforces a context window as OpenAI-compatible servers
do: a request whose prompt (``prompt_tokens``: about 4 characters a token) plus its ``max_tokens``
exceeds N tokens is answered HTTP 400 ``context_length_exceeded`` without using a script entry,
and recorded with ``"rejected": True``.
"""
from __future__ import annotations

import json
import threading
import time
import uuid
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable, Union

Entry = Union[dict, Callable[[dict], dict]]

#: the API key tests put in the environment (fixture ``key`` in conftest.py), and its variable
SECRET = "sk-test-SECRET-7f3a9c1e5b"
KEY_ENV = "CLO_TEST_LLM_KEY"


def tool_call(name: str, **arguments: Any) -> dict:
    return {"id": "call_" + uuid.uuid4().hex[:12], "type": "function",
            "function": {"name": name, "arguments": json.dumps(arguments)}}


def reply(content: str | None = None, tool_calls: list[dict] | None = None,
          usage: tuple[int, int] | None = None, finish_reason: str | None = None) -> dict:
    return {"kind": "reply", "content": content, "tool_calls": tool_calls or None,
            "usage": usage, "finish_reason": finish_reason}


def error(status: int, message: str = "error", code: str | None = None,
          type_: str = "server_error", retry_after: float | None = None) -> dict:
    return {"kind": "error", "status": status, "message": message, "code": code, "type": type_,
            "retry_after": retry_after}


def hang(seconds: float) -> dict:
    return {"kind": "hang", "seconds": seconds}


def _text(content: Any) -> str:
    if isinstance(content, list):
        return "".join(p.get("text", "") if p.get("type") == "text" else "x" * 340 for p in content)  # ~85 a picture
    return content or ""


def prompt_tokens(body: dict) -> int:
    """The prompt's size as this server counts it: ~4 characters a token, 4 more per message."""
    chars = len(json.dumps(body.get("tools") or []))
    for m in body.get("messages", []):
        chars += len(_text(m.get("content"))) + 16
        chars += sum(len(tc["function"]["name"]) + len(tc["function"].get("arguments") or "")
                     for tc in m.get("tool_calls") or [])
    return chars // 4


def _too_long(body: dict, window: int) -> dict | None:
    """The 400 entry for a request over ``window`` tokens (prompt + max_tokens), or None."""
    prompt, answer = prompt_tokens(body), int(body.get("max_tokens") or body.get("max_completion_tokens") or 0)
    if prompt + answer <= window:
        return None
    return error(400, f"This model's maximum context length is {window} tokens. However, you requested "
                      f"{prompt + answer} tokens ({prompt} in the messages, {answer} in the completion). "
                      "Please reduce the length of the messages or completion.",
                 code="context_length_exceeded", type_="invalid_request_error")


#: the ``system_fingerprint`` every answer carries (as OpenAI's API sends one)
FINGERPRINT = "fp_clo_test"


def _completion(body: dict, entry: dict, served_model: str | None = None) -> dict:
    prompt_tokens, completion_tokens = entry["usage"] or (
        max(1, len(json.dumps(body.get("messages", []))) // 4),
        max(1, len(json.dumps([entry["content"], entry["tool_calls"]])) // 4))
    message: dict = {"role": "assistant", "content": entry["content"]}
    if entry["tool_calls"]:
        message["tool_calls"] = entry["tool_calls"]
    finish = entry["finish_reason"] or ("tool_calls" if entry["tool_calls"] else "stop")
    return {"id": "chatcmpl-" + uuid.uuid4().hex[:16], "object": "chat.completion",
            "created": int(time.time()), "model": served_model or body.get("model", "fake"),
            "system_fingerprint": FINGERPRINT,
            "choices": [{"index": 0, "message": message, "finish_reason": finish}],
            "usage": {"prompt_tokens": prompt_tokens, "completion_tokens": completion_tokens,
                      "total_tokens": prompt_tokens + completion_tokens}}


class FakeLLMServer:
    def __init__(self, script: list[Entry] | None = None, context_window: int | None = None,
                 served_model: str | None = None):
        self.script: list[Entry] = list(script or [])
        self.context_window = context_window
        self.served_model = served_model  # the answers' "model" (a resolved snapshot); None: the one asked
        self.requests: list[dict] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args):  # keep test output quiet
                pass

            def _send(self, status: int, payload: dict, retry_after: float | None = None) -> None:
                data = json.dumps(payload).encode()
                self.send_response(status)
                if retry_after is not None:
                    self.send_header("Retry-After", str(retry_after))
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def do_GET(self):
                self._send(404, {"error": {"message": "not found"}})

            def do_POST(self):
                n = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(n) if n else b""
                try:
                    body = json.loads(raw or b"{}")
                except ValueError:
                    body = {"_raw": raw.decode("utf-8", "replace")}
                rejected = _too_long(body, server.context_window) if server.context_window else None
                with server._lock:
                    server.requests.append({"path": self.path, "headers": dict(self.headers.items()),
                                            "body": body, "raw": raw.decode("utf-8", "replace"),
                                            "rejected": rejected is not None})
                    entry = rejected or (server.script.pop(0) if server.script else error(500, "script exhausted"))
                if callable(entry):
                    entry = entry(body)
                if not self.path.rstrip("/").endswith("/chat/completions"):
                    self._send(404, {"error": {"message": f"no route {self.path}"}})
                    return
                if entry["kind"] == "hang":
                    server._stop.wait(entry["seconds"])
                    try:
                        self._send(200, _completion(body, reply("too late")))
                    except OSError:
                        pass
                    return
                if entry["kind"] == "error":
                    self._send(entry["status"], {"error": {"message": entry["message"], "type": entry["type"],
                                                           "code": entry["code"], "param": None}},
                               entry.get("retry_after"))
                    return
                self._send(200, _completion(body, entry, server.served_model))

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def port(self) -> int:
        return self.httpd.server_address[1]

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}/v1"

    @property
    def chat_requests(self) -> list[dict]:
        return [r for r in self.requests if r["path"].rstrip("/").endswith("/chat/completions")]

    def add(self, *entries: Entry) -> None:
        with self._lock:
            self.script.extend(entries)

    def __enter__(self) -> "FakeLLMServer":
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self.httpd.shutdown()
        self.httpd.server_close()
