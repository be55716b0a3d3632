"""Workspaces, configs and scripted sessions shared by the LLM tests (test_llm, test_llm_limits,
test_llm_tools_config)."""
from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from llm_server import KEY_ENV, FakeLLMServer, reply, tool_call  # noqa: E402

from clo.config import BudgetConfig, ClientConfig, ModelConfig  # noqa: E402
from clo.protocols import Workspace  # noqa: E402
from clo.obs.schema import interface_dict, interface_markdown  # noqa: E402

os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")  # as clo.llm.backend does: never fetch it
pytest.importorskip("litellm")


MODEL = "openai/clo-fake-model"

POLICY = '''import numpy as np


class Policy:
    def __init__(self, interface):
        self.dim = int(interface.get("action_dim", 12))

    def reset(self, obs):
        self.phase = "approach"

    def act(self, obs):
        a = np.zeros(self.dim)
        a[6] = -1.0
        a[11] = -1.0
        return a
'''


# ------------------------------------------------------------------------------ helpers

def make_ws(root: Path, n_demos: int = 3) -> Workspace:
    ws = Workspace(root)
    args = ("full", "OpenDrawer", "Open the left drawer.", 750, 64, 64)
    ws.init(interface_dict(*args), interface_markdown(*args))
    ws.demos.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    with h5py.File(ws.demos, "w") as f:
        data = f.create_group("data")
        for i in range(n_demos):
            T = 20 + i
            g = data.create_group(f"demo_{i}")
            g.attrs["ep_meta"] = json.dumps({"instruction": "Open the left drawer."})
            g.attrs["num_samples"] = T
            act = np.clip(rng.normal(size=(T, 12)), -1, 1)
            act[:, 6] = np.where(np.arange(T) < T // 2, -1.0, 1.0)
            g.create_dataset("actions", data=act)
            g.create_dataset("states", data=rng.normal(size=(T, 8)))
            obs = g.create_group("obs")
            obs.create_dataset("robot0_eef_pos", data=rng.normal(size=(T, 3)))
            obs.create_dataset("robot0_base_to_eef_pos", data=rng.normal(size=(T, 3)))
            obs.create_dataset("contact_gripper", data=np.arange(T) > T - 5)
            obs.create_dataset("robot0_agentview_left_image", data=np.zeros((1, 8, 8, 3), np.uint8))
    return ws


def model_cfg(server: FakeLLMServer | None, **options) -> ModelConfig:
    """A litellm model at ``server``; ``options`` go to ``ModelConfig``, ``ClientConfig`` or params."""
    client = {"timeout_s": 10, "max_retries": 2, "retry_base_s": 0.01, "retry_max_s": 0.05}
    params, fields = {"max_tokens": 256}, {}
    for k, v in options.items():
        where = fields if k in ("replay", "cache_dir") else client if k in ClientConfig.__dataclass_fields__ else params
        where[k] = v
    return ModelConfig(name="fake", backend="litellm", model=MODEL, api_key_env=KEY_ENV,
                       api_base=server.base_url if server else "http://127.0.0.1:9/v1", params=params,
                       client=ClientConfig(**client), **fields)


def budget(**kw) -> BudgetConfig:
    b = dict(name="test", generations=1, wall_clock_s=120.0, api_calls=20, cost_usd=5.0)
    b.update(kw)
    return BudgetConfig(**b)


def calls_file(ws: Workspace) -> Path:
    return ws.root.parent / "llm" / "calls.jsonl"


def records(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def tool_script() -> list:
    return [
        reply("Let me look around.", [tool_call("list_files", path=".")]),
        reply(None, [tool_call("run_python", code="import h5py\nf = h5py.File('demos/demos.hdf5')\n"
                                                   "print(sorted(f['data'].keys()), f['data/demo_0/actions'].shape)")]),
        reply(None, [tool_call("write_file", path="policy/policy.py", content=POLICY)]),
        reply(None, [tool_call("submit", notes="first version")]),
    ]


def load_policy(path: Path):
    spec = importlib.util.spec_from_file_location("written_policy", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
