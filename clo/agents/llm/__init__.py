"""The LLM coding agent (backend ``litellm``): see ``agent.py`` and ``prompts/README.md``."""
from clo.agents.llm.agent import LLMCodingAgent

__all__ = ["LLMCodingAgent"]
