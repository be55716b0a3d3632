# The difficulty probe: replays the nearest demo's actions open-loop (a baseline, not a model).
# The difficulty probe: replays, open-loop, the actions of the demo whose initial robot state is
# nearest (clo/agents/replay). An engineered offline baseline, not a model: no network,
# deterministic, no perception; its package is written once and never revised or archived.
defaults:
  - override /agent@_global_.agent: replay
name: replay
backend: replay
model: null
