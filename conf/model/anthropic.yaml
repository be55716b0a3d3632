# Anthropic through litellm. Needs ANTHROPIC_API_KEY.
defaults:
  - override /agent@_global_.agent: tools
name: anthropic
backend: litellm
model: anthropic/claude-sonnet-4-5-20250929
api_key_env: ANTHROPIC_API_KEY
api_base: null
params:                    # provider parameters, sent to litellm as they are
  temperature: 0.2
  max_tokens: 16000
client:                    # the client's own options (clo.config.ClientConfig)
  timeout_s: 600
  max_retries: 4
