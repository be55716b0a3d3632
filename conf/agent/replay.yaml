# The difficulty probe's agent: writes one open-loop nearest-demo replay (model=replay selects it).
# The difficulty probe's agent (clo/agents/replay): writes an open-loop nearest-demo replay
# package once. Works with model=replay, which selects it.
defaults:
  - replay_schema
  - _self_
