"""``python -m clo.runtime``: show which sandbox backends work on this machine."""
import json

from .sandbox import SandboxConfig, describe

print(json.dumps(describe(SandboxConfig()), indent=2))
