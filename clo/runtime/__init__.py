"""The simulator-side runtime of policy packages: the episode loop and the sandboxed policy.

- ``episode``: ``run_episode(env, controller, ...)``, the one episode loop, and its result.
- ``package``: a policy package in its sandboxed process as a controller of that loop.
- ``policy_process`` / ``child`` / ``protocol``: the parent and child ends of the sandbox and
  their message codec; ``sandbox`` (limits, command line) and ``backends`` (what isolates here).
- ``evaluator``: many episodes of one package, serially or in a worker pool.

Importing ``policy_process``, ``sandbox`` or ``protocol`` is cheap (stdlib + numpy) and never
imports the simulator.
"""
