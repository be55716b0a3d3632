"""Cases are seeded: the same case id gives the same initial state anywhere; splits are disjoint."""
import subprocess
import sys

import numpy as np
import pytest

from clo.sim.cases import SPLITS, case_seed, make_case, make_cases


def test_seed_is_a_pure_function_of_task_and_case():
    assert case_seed("OpenDrawer", 3, 0) == case_seed("OpenDrawer", 3, 0) == make_case("OpenDrawer", "train", 3).seed
    assert case_seed("OpenDrawer", 3, 0) != case_seed("OpenDrawer", 3, 1)
    assert case_seed("OpenDrawer", 3, 0) != case_seed("CloseDrawer", 3, 0)
    # a fixed value: the same on every machine and Python version (sha256 based)
    assert make_case("OpenDrawer", "train", 0).seed == 5383879089186786050


def test_splits_are_disjoint_by_construction():
    cases = {s: make_cases("OpenDrawer", s, 500) for s in SPLITS}
    ids = {s: {c.case_id for c in cs} for s, cs in cases.items()}
    seeds = {s: {c.seed for c in cs} for s, cs in cases.items()}
    for a in SPLITS:
        for b in SPLITS:
            if a < b:
                assert not ids[a] & ids[b] and not seeds[a] & seeds[b]


def initial_state(env, split, index):
    env.reset_to_case(make_case("OpenDrawer", split, index))
    return np.array(env.sim.get_state().flatten()), env.ep_meta


def test_same_case_same_initial_state_different_cases_differ(drawer_env):
    s1, m1 = initial_state(drawer_env, "val", 4)
    s2, _ = initial_state(drawer_env, "test", 4)
    s3, m3 = initial_state(drawer_env, "val", 4)
    assert np.array_equal(s1, s3) and m1 == m3
    assert s1.shape != s2.shape or not np.allclose(s1, s2)


def test_cases_vary_what_the_spec_randomises(drawer_env):
    metas = [initial_state(drawer_env, "train", i)[1] for i in range(8)]
    assert len({m["drawer_side"] for m in metas}) == 2
    assert len({round(m["robot_base_pos"][0], 4) for m in metas}) == 8
    n_distractors = {sum(o["name"].startswith("distr") for o in m["object_cfgs"]) for m in metas}
    assert n_distractors <= {1, 2, 3} and len(n_distractors) >= 2
    assert all(sum(o["name"].startswith("obj_") for o in m["object_cfgs"]) == 1 for m in metas)


def test_initial_state_is_the_same_in_a_fresh_process(drawer_env, tmp_path):
    state, _ = initial_state(drawer_env, "test", 7)
    code = ("import json, sys, numpy as np\n"
            "from clo.sim.cases import make_case\nfrom clo.sim.tasks.open_drawer import OpenDrawer\n"
            "c = make_case('OpenDrawer', 'test', 7); e = OpenDrawer(c); e.reset_to_case(c)\n"
            "np.save(sys.argv[1], e.sim.get_state().flatten())\n")
    out = tmp_path / "state.npy"
    subprocess.run([sys.executable, "-c", code, str(out)], check=True, timeout=120)
    assert np.array_equal(np.load(out), state)


def test_case_families_are_disjoint_and_replicates_draw_their_own_cases():
    from clo.sim.cases import FAMILY_BASES, MAX_REPLICATES, family_seed_base
    dev = {family_seed_base("dev", r) for r in range(50)}
    report = {family_seed_base("report", r) for r in range(50)}
    assert not dev & report and family_seed_base("dev", 0) == 0
    assert min(FAMILY_BASES["report"] - b for b in dev) > 0
    assert max(FAMILY_BASES.values()) - min(FAMILY_BASES.values()) >= MAX_REPLICATES
    seeds = {fam: {c.seed for r in range(3) for s in SPLITS
                   for c in make_cases("OpenDrawer", s, 30, seed_base=family_seed_base(fam, r))}
             for fam in FAMILY_BASES}
    assert not seeds["dev"] & seeds["report"] and all(len(v) == 3 * 3 * 30 for v in seeds.values())
    with pytest.raises(ValueError, match="unknown case family 'test'"):
        family_seed_base("test", 0)
