# mini-swe-agent: the LLM works in the workspace with bash only (needs an LLM model=).
# mini-swe-agent (clo/agents/mini_swe; `pip install -e '.[agents]'`): its own DefaultAgent class in the
# workspace, bash only. Every model call goes through clo's LLM client (session limits, cost cap,
# retries, response cache, model.replay, llm/calls.jsonl); every bash command runs in the policy
# sandbox (workspace as working directory, archive/ read-only, no network, no API keys). Pick it
# with an LLM model=: `clo agent=mini_swe_agent model=openai_compatible`. Its options and their
# defaults: clo.agents.config.MiniSweAgentConfig (agent.tool_calling=false: the text protocol;
# agent.train_images=false for a text-only model).
defaults:
  - mini_swe_agent_schema
  - _self_
