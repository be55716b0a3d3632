# A local Ollama server (`ollama serve`; `ollama pull qwen2.5-coder:32b`). No key, no cost.
# agent.tool_calling=false for models without tool support (they answer with a ```python block).
defaults:
  - override /agent@_global_.agent: tools
name: ollama
backend: litellm
model: ollama_chat/qwen2.5-coder:32b
api_key_env: null
api_base: http://127.0.0.1:11434
params:                    # provider parameters, sent to litellm as they are
  temperature: 0.2
  max_tokens: 8192
  num_ctx: 32768           # Ollama's context length (its default is small)
client:                    # the client's own options (clo.config.ClientConfig)
  timeout_s: 900
  max_retries: 2
