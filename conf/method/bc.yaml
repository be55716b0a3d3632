# A learned baseline: robomimic's BC-Transformer trained on the Train demos, evaluated on Test.
# robomimic's BC-Transformer trained on the Train demos (three RGB views + proprioception, RoboCasa's
# recipe), then its last checkpoint evaluated on Test in the policy sandbox: Table I's measured
# "BC-Transformer-10" row. Needs the extra: pip install -e '.[bc]'.
#   clo method=bc task=open_drawer split=source     -> one task, 10 demos, 30 Test cases
# The values below are the reduced schedule for a 2-core CPU; method=bc_robocasa is RoboCasa's
# full schedule (a GPU). Schema and implementation: clo.config.BCMethodConfig (clo/method/bc.py).
defaults:
  - bc_schema
  - _self_

schedule: cpu
