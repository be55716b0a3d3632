"""agent=mini_swe_agent: mini-swe-agent's DefaultAgent over clo's LLM client and policy sandbox."""
