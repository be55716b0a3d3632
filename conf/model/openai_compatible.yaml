# Any OpenAI-compatible chat-completions server: vLLM (`vllm serve MODEL`), llama.cpp
# (`llama-server -m MODEL.gguf --jinja`), LM Studio, a gateway... Point api_base at its /v1 and
# name the served model after `openai/`. No key by default (api_key_env: null); for a server
# that wants one: model.api_key_env=MY_KEY_VAR. Prices unknown to litellm are 0 unless given
# (input_cost_per_token / output_cost_per_token, USD per token).
defaults:
  - override /agent@_global_.agent: tools
name: openai_compatible
backend: litellm
model: openai/Qwen/Qwen2.5-Coder-32B-Instruct
api_key_env: null
api_base: http://127.0.0.1:8000/v1
params:
  temperature: 0.2
  max_tokens: 8192
  timeout_s: 900
  max_retries: 2
  tool_calling: true       # vLLM needs --enable-auto-tool-choice --tool-call-parser ...; else false
  input_cost_per_token: 0.0
  output_cost_per_token: 0.0
