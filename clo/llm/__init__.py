"""LLM access for coding agents: a thin litellm client with per-session limits, retries, cost
accounting, a transcript written call by call, and an on-disk cache that can replay a session.

Importing this package does not import litellm (that happens at the first call), so the CLI
stays fast and ``model=synth`` runs never load it.
"""
from clo.llm.client import LLMClient
from clo.llm.completion import Completion
from clo.llm.errors import SessionStopped
from clo.llm.options import check_credentials, provider_params

__all__ = ["LLMClient", "Completion", "SessionStopped", "check_credentials", "provider_params"]
