"""BC-Transformer baseline: robomimic's BC-Transformer-GMM trained on the run's Train demos
(:mod:`clo.bc.train`) and run as an ordinary policy package (``clo/bc/policy_package/policy.py``
beside its ``checkpoint.pth``). Needs the ``bc`` extra (torch, robomimic)."""
