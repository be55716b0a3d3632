# The tool-loop coding agent: an LLM lists and reads files, writes policy/, runs Python, submits.
# The tool-loop coding agent (clo/agents/tools): an LLM model= lists files, reads them, writes
# policy/, runs sandboxed Python and submits. Every LLM model= selects it. Its options and their
# defaults: clo.agents.config.ToolLoopAgentConfig (e.g. agent.tool_calling=false for a model without
# tool support, which then answers with a ```python block; agent.max_turns=N).
defaults:
  - tools_schema
  - _self_
