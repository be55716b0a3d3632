# OpenAI through litellm. Needs OPENAI_API_KEY. The paper used a reasoning model at high effort.
# Other models: model=openai model.model=openai/gpt-4.1 (any litellm model string).
defaults:
  - override /agent@_global_.agent: tools
name: openai
backend: litellm
model: openai/gpt-5
api_key_env: OPENAI_API_KEY
api_base: null
params:                    # provider parameters, sent to litellm as they are
  reasoning_effort: high
  max_tokens: 32000        # completion bound per call (also the cost cap's estimate)
client:                    # the client's own options (clo.config.ClientConfig), not sent
  timeout_s: 600           # per request
  max_retries: 4
