# The embedded offline coding agent: policy code from the demos, deterministic (model=synth selects it).
# The embedded offline coding agent (clo/agents/synth): writes policy code from the demos, no
# network, deterministic. Works with model=synth, which selects it.
defaults:
  - synth_schema
  - _self_
