# Google Gemini (AI Studio) through litellm. Needs GEMINI_API_KEY.
defaults:
  - override /agent@_global_.agent: tools
name: gemini
backend: litellm
model: gemini/gemini-2.5-pro
api_key_env: GEMINI_API_KEY
api_base: null
params:                    # provider parameters, sent to litellm as they are
  temperature: 0.2
  max_tokens: 32000
client:                    # the client's own options (clo.config.ClientConfig)
  timeout_s: 600
  max_retries: 4
