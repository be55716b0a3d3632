"""The scripted experts record a demo on every Train case the paper's protocols use (Train cases
are the demos): a case the expert fails is replaced by the next unused Train case at set-up
(run.json ``replaced_cases``), so the protocol's own cases should not need it. Source tasks use
the source split (the ablation split's Train cases are its first ones), target tasks the
transfer split."""
import pytest

from clo.demos.experts import make_expert
from clo.sim.cases import family_seed_base, make_cases
from clo.sim.registry import TASKS, make_env

PROTOCOL_SPLIT = {"source": "source", "target": "transfer"}


@pytest.mark.slow
@pytest.mark.parametrize("task", [t.name for t in TASKS.values() if t.role in PROTOCOL_SPLIT])
def test_expert_succeeds_on_every_protocol_train_case(compose, task):
    split = compose([f"split={PROTOCOL_SPLIT[TASKS[task].role]}"]).split
    # the dev family's replicate 0 (the test suite never draws report-family cases)
    cases = make_cases(task, "train", split.train, seed_base=family_seed_base(split.family, 0))
    assert split.family == "dev"
    env, failed = make_env(task, cases[0]), []
    for case in cases:
        env.reset_to_case(case)
        expert = make_expert(env)
        if not any(env.step_action(expert.act()) for _ in range(TASKS[task].horizon)):
            failed.append(case.index)
    assert not failed, f"{task}: the scripted expert fails on {split.name} Train cases {failed}"
