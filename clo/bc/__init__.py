"""BC-Transformer baseline: robomimic's BC-Transformer-GMM trained on the run's Train demos
(:mod:`clo.bc.train`) and run as an ordinary policy package (``clo/bc/policy_package/policy.py``
beside its ``checkpoint.pth``). Needs the ``bc`` extra (torch, robomimic)."""

import sys

# triton (a dependency of torch's CUDA builds, used only by torch.compile's GPU kernels, which
# robomimic never calls) bundles its own LLVM: loaded into a process in which Mesa's llvmpipe has
# already rendered a camera, it crashes the process (segfault). A job of a sweep that rendered
# before this one (one process under Hydra's basic launcher), or a test session, would die on
# ``import torchvision``; with triton marked absent, torch takes its no-triton path.
if "triton" not in sys.modules:
    sys.modules["triton"] = None
