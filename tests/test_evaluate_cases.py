"""method=evaluate case_ids=[...]: score just those cases of the split (to debug one case), with
runtime.video=true a video of each; an id that is not in the split is a clear error at start."""
from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from clo.config import ConfigError, job_config
from clo.job.runner import run_job
from clo.job.validate import validate
from clo.sim.cases import family_seed_base, make_case

ZEROS = '''import numpy as np


class Policy:
    def __init__(self, interface):
        pass

    def reset(self, obs):
        pass

    def act(self, obs):
        a = np.zeros(12)
        a[6], a[11] = -1.0, -1.0
        return a
'''


@pytest.fixture
def policy(tmp_path):
    (tmp_path / "policy").mkdir()
    (tmp_path / "policy" / "policy.py").write_text(ZEROS)
    return tmp_path / "policy"


def evaluate(policy, *extra) -> list[str]:
    return ["task=open_drawer", "method=evaluate", f"policy={policy}", "split_name=test", "split.test=5",
            "task.horizon=8", "runtime.progress=false", *extra]


def test_one_case_is_scored_with_its_video(compose, tmp_path, policy):
    cfg = compose(evaluate(policy, "case_ids=[200003]", "runtime.video=true"))
    summary = run_job(cfg, tmp_path / "run", tmp_path)
    assert summary["episodes"] == 1
    df = pd.read_parquet(tmp_path / "run" / "results.parquet")
    case = make_case("OpenDrawer", "test", 3, family_seed_base("dev", 0))      # the split's 4th case
    assert df.case_id.tolist() == [200003] and df.seed.tolist() == [case.seed] and df.steps.tolist() == [8]
    episodes = json.loads((tmp_path / "run" / "test" / "episodes.json").read_text())
    video = Path(episodes[0]["video"])
    assert video.name == "test_200003.mp4" and (tmp_path / "run" / "test" / "videos").resolve() in video.parents
    assert video.stat().st_size > 0
    assert json.loads((tmp_path / "run" / "run.json").read_text())["case_ids"] == [200003]


def test_an_id_not_in_the_split_is_a_clear_error(compose, policy):
    with pytest.raises(ConfigError, match=r"case_ids=\[200009\].*split.test=5 gives case ids 200000-200004"):
        validate(job_config(compose(evaluate(policy, "case_ids=[200009]"))))
    with pytest.raises(ConfigError, match=r"\[3\] not in split_name=test"):
        validate(job_config(compose(evaluate(policy, "case_ids=[3]"))))        # an index, not a case id
    with pytest.raises(ConfigError, match="method=iterative runs its splits whole"):
        validate(job_config(compose(["task=open_drawer", "case_ids=[200003]"])))
