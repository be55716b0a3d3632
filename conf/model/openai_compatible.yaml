# Any OpenAI-compatible server (vLLM, llama.cpp, LM Studio, a gateway): set model.api_base.
# Any OpenAI-compatible chat-completions server: vLLM (`vllm serve MODEL`), llama.cpp
# (`llama-server -m MODEL.gguf --jinja`), LM Studio, a gateway... Point api_base at its /v1 and
# name the served model after `openai/`. No key by default (api_key_env: null); for a server
# that wants one: model.api_key_env=MY_KEY_VAR. Prices unknown to litellm are 0 unless given
# (model.client.input_cost_per_token / output_cost_per_token, USD per token). Tool calls need
# vLLM's --enable-auto-tool-choice --tool-call-parser ...; else agent.tool_calling=false.
defaults:
  - override /agent@_global_.agent: tools
name: openai_compatible
backend: litellm
model: openai/Qwen/Qwen2.5-Coder-32B-Instruct
api_key_env: null
api_base: http://127.0.0.1:8000/v1
params:                    # provider parameters, sent to litellm as they are
  temperature: 0.2
  max_tokens: 8192
client:                    # the client's own options (clo.config.ClientConfig)
  timeout_s: 900
  max_retries: 2
  input_cost_per_token: 0.0
  output_cost_per_token: 0.0
