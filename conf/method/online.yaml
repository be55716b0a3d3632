# The paper's online baseline: the LLM acts during each Test episode (needs an LLM model=).
# clo method=online model=openai   -> Table I's "Online (ours)" row with calls per episode
name: online
evaluate_all_generations_on_test: false
max_actions_per_call: 20
calls_per_episode: 200
history_turns: 2
max_bad_answers: 3
max_parts: 30
images: false
