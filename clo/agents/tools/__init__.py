"""The tool-loop coding agent (``agent=tools``, any LLM ``model=``): see ``agent.py`` and
``prompts/README.md``."""
