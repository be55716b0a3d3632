# The paper's online baseline: the LLM acts during each Test episode (needs an LLM model=).
# clo method=online model=openai   -> Table I's "Online (ours)" row with calls per episode
# Schema and implementation: clo.config.OnlineMethodConfig (its _target_ runs it).
defaults:
  - online_schema
  - _self_

max_actions_per_call: 20
calls_per_episode: 200
history_turns: 2
max_bad_answers: 3
max_parts: 30
images: false
