# No reference implementations: the agent starts from the scaffold alone.
name: none
archive: null
