# The embedded offline coding agent: writes policy code from demos, no network, deterministic.
name: synth
backend: synth
model: null
