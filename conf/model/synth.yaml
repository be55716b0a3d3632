# The embedded offline coding agent: writes policy code from demos, no network, deterministic.
defaults:
  - override /agent@_global_.agent: synth
name: synth
backend: synth
model: null
