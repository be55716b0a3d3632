"""The method end to end on a tiny real run, failure containment, and what the agent may read."""
import json
import shutil

import h5py
import numpy as np
import pandas as pd
import pytest

from clo.config import job_config
from clo.job.runner import run_job
from clo.job.records import RESULT_COLUMNS, read_results

TINY = ["split.train=1", "split.val=1", "split.test=2", "budget.generations=2", "runtime.progress=false"]


@pytest.fixture(scope="module")
def tiny_run(compose, tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    cfg = compose(TINY + [f"archive_root={root / 'archives'}"])
    summary = run_job(cfg, root / "run", root)
    return root / "run", summary, root


def test_run_directory_has_every_split_for_every_generation(tiny_run):
    run, summary, _ = tiny_run
    df = read_results(run / "results.parquet")
    assert set(RESULT_COLUMNS) <= set(df.columns)
    counts = df.groupby(["generation", "split"]).size().to_dict()
    tested = {summary["first_executable_generation"], summary["selected_generation"]}  # Test: those only
    assert counts == {**{(g, s): 1 for g in (1, 2) for s in ("train", "val")}, **{(g, "test"): 2 for g in tested}}
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "done" and info["selected_generation"] == summary["selected_generation"]
    assert df.loc[df.selected, "generation"].unique().tolist() == [summary["selected_generation"]]
    for g in (1, 2):
        assert (run / "generations" / f"g{g:02d}" / "policy" / "policy.py").exists()
        assert (run / "generations" / f"g{g:02d}" / "transcript.jsonl").stat().st_size > 0
    assert (run / "selected" / "policy" / "policy.py").exists()
    sel = json.loads((run / "selected" / "selection.json").read_text())
    assert sel["generation"] == summary["selected_generation"]


def test_generated_policy_is_plain_code_without_simulator_access(tiny_run):
    run, _, _ = tiny_run
    code = (run / "selected" / "policy" / "policy.py").read_text() + \
        (run / "selected" / "policy" / "perception.py").read_text()
    compile(code, "policy.py", "exec")
    for forbidden in ("mujoco", "robosuite", "sim.data", "clo.", "import os", "subprocess"):
        assert forbidden not in code


def test_archive_exported_with_manifest(tiny_run):
    run, summary, root = tiny_run
    version = root / "archives" / "synth" / "r0"  # synth's replicate-0 archive version
    for kind in ("initial4", "best4"):
        manifest = json.loads((version / kind / "manifest.json").read_text())
        rec = manifest["tasks"]["OpenDrawer"]
        assert rec["run_dir"] == str(run) and rec["digest"]
        assert (version / kind / "OpenDrawer" / "policy" / "policy.py").exists()
    best = json.loads((version / "best4" / "manifest.json").read_text())["tasks"]["OpenDrawer"]
    assert best["generation"] == summary["selected_generation"]


def test_test_outcomes_never_reach_the_workspace(tiny_run):
    """Nothing the agent can read mentions a Test case; Validation feedback is aggregate only."""
    run, _, _ = tiny_run
    ws = run / "workspace"
    test_ids = set(read_results(run / "results.parquet").query("split == 'test'")["case_id"])
    val_ids = set(read_results(run / "results.parquet").query("split == 'val'")["case_id"])
    assert test_ids and val_ids
    for path in ws.rglob("*"):
        if path.is_symlink() or not path.is_file():
            continue
        if path.suffix == ".npz":
            keys = " ".join(np.load(path).files)
            assert not any(f"case_{i}" in keys for i in test_ids | val_ids), path
        elif path.suffix == ".hdf5":
            with h5py.File(path) as f:
                for g in f["data"].values():
                    meta = json.loads(g.attrs["ep_meta"])  # no case (id, split, seed) at all
                    assert set(meta) <= {"task", "instruction"} and "states" not in g, path
        else:
            text = path.read_text()
            assert '"split": "test"' not in text and '"split": "val"' not in text, path
            for i in test_ids:
                assert str(i) not in text, f"{path} mentions Test case {i}"
    for summary in ws.glob("feedback/g*/val_summary.json"):
        assert set(json.loads(summary.read_text())) == {"generation", "successes", "episodes"}


def test_analysis_counts_match_results(tiny_run, tmp_path):
    from multirun_analysis import analyze
    run, summary, _ = tiny_run
    written = analyze([run], tmp_path)
    table = pd.read_csv(written["table1_source.csv"]).set_index("method")
    df = read_results(run / "results.parquet").query("split == 'test'")
    for label, flag in (("Iterative (synth)", "selected"), ("First executable (synth)", "first_executable")):
        assert table.loc[label, "OpenDrawer_successes"] == int(df[df[flag]].success.sum())
        assert table.loc[label, "OpenDrawer_n"] == 2
    md = written["table1_source.md"].read_text()
    assert f"({int(df[df.selected].success.sum())}/2)" in md
    assert (tmp_path / "fig3_train_validation.png").stat().st_size > 1000


RAISES = '''
class Policy:
    def __init__(self, interface): pass
    def reset(self, obs): pass
    def act(self, obs):
        raise ValueError("handle not found in this view")
'''
HANGS = '''
class Policy:
    def __init__(self, interface): pass
    def reset(self, obs): pass
    def act(self, obs):
        while True:
            pass
'''


@pytest.mark.parametrize("code,kind,needle", [(RAISES, "exception", "handle not found"), (HANGS, "timeout", "")])
def test_failing_policy_fails_episodes_and_the_run_goes_on(compose, tmp_path, code, kind, needle):
    policy = tmp_path / "policy"
    policy.mkdir()
    (policy / "policy.py").write_text(code)
    cfg = compose(["method=evaluate", f"policy={policy}", "split_name=val", "split.val=2", "task.horizon=20",
                   "runtime.step_timeout_s=0.5", "runtime.progress=false"])
    summary = run_job(cfg, tmp_path / "run", tmp_path)
    assert summary["episodes"] == 2 and summary["successes"] == 0
    df = read_results(tmp_path / "run" / "results.parquet")
    assert len(df) == 2 and (df.error_kind == kind).all()
    episodes = json.loads((tmp_path / "run" / "val" / "episodes.json").read_text())
    assert all(needle in e["error"] + e["traceback"] for e in episodes)
    if kind == "exception":
        assert all("ValueError" in e["traceback"] and "policy.py" in e["traceback"] for e in episodes)
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["status"] == "done"
    assert info["generations"] is None and info["budget"] is None  # evaluating spends no generation budget


def test_same_seed_gives_byte_identical_code(tiny_run, tmp_path):
    from clo.agents.synth.agent import SynthAgent
    from clo.protocols import Workspace

    run, _, _ = tiny_run
    outputs = []
    for i in range(2):
        ws = Workspace(tmp_path / f"ws{i}")
        shutil.copytree(run / "workspace", ws.root)
        shutil.rmtree(ws.policy_dir)
        SynthAgent(seed=0).initial(ws)
        outputs.append({p.name: p.read_bytes() for p in sorted(ws.policy_dir.iterdir()) if p.is_file()})
    assert outputs[0] == outputs[1]
    g1 = run / "generations" / "g01" / "policy"
    assert outputs[0]["policy.py"] == (g1 / "policy.py").read_bytes()            # what the run wrote


class CountingEvaluator:
    def __init__(self):
        self.calls = []

    def run(self, policy_dir, interface, cases, label, video_dir=None):
        self.calls.append(label)
        return [f"{label}:{c}" for c in cases]


class InfoRecorder:
    def __init__(self):
        self.info = {}

    def write_run_json(self, **updates):
        self.info.update(updates)


@pytest.mark.parametrize("every, tested", [(False, [1, 3]), (True, [1, 3, 4])])
def test_test_evaluates_the_first_executable_and_the_selected_generation(every, tested):
    from clo.method.candidates import Candidate
    from clo.method.iterative import generations_to_test

    cands = [Candidate(g, g != 2, g, 10, g, 10, 1) for g in (1, 2, 3, 4)]  # g2 never ran
    first, selected = cands[0], cands[2]
    assert [c.generation for c in generations_to_test(cands, selected, first, every)] == tested
    assert [c.generation for c in generations_to_test(cands, first, first, False)] == [1]


@pytest.mark.parametrize("reuse", [True, False])
def test_an_unchanged_generation_reuses_its_parents_episodes(compose, tmp_path, reuse):
    from clo.method.setup import RunContext

    cfg = job_config(compose([f"runtime.reuse_identical_evaluations={reuse}"]))
    evaluator, recorder = CountingEvaluator(), InfoRecorder()
    ctx = RunContext(cfg, tmp_path, "r", tmp_path, recorder, None, evaluator, {},
                     {"train": [0, 1], "val": [2]})
    g1, g2, g3 = (tmp_path / f"g{i}" for i in (1, 2, 3))
    for d, code in ((g1, "A = 1\n"), (g2, "A = 1\n"), (g3, "A = 2\n")):
        (d / "__pycache__").mkdir(parents=True)
        (d / "policy.py").write_text(code)
        (d / "__pycache__" / "policy.pyc").write_bytes(d.name.encode())  # caches do not count
    first = ctx.evaluate(g1, "train", "g1 train")
    second = ctx.evaluate(g2, "train", "g2 train")               # same code
    ctx.evaluate(g2, "val", "g2 val")                            # another split is simulated
    ctx.evaluate(g3, "train", "g3 train")                        # changed code is simulated
    if reuse:
        assert second == first and evaluator.calls == ["g1 train", "g2 val", "g3 train"]
        assert recorder.info["reused_evaluations"] == {"g2 train": "g1 train"}
    else:
        assert evaluator.calls == ["g1 train", "g2 train", "g2 val", "g3 train"]
        assert "reused_evaluations" not in recorder.info


def test_a_run_whose_set_up_fails_is_marked_failed(compose, tmp_path, monkeypatch):
    """An error before the loop (no demo could be recorded) leaves run.json 'failed' with the
    error, not 'running'."""
    import clo.job.runner
    from clo.job.records import RunRecorder

    def broken_context(job, run_dir, run_id, digest, cwd):
        RunRecorder(run_dir, {"run_id": run_id}, {"config_digest": digest}, resume=False)
        raise RuntimeError("the scripted expert failed on OpenCabinet case 4 (split train)")

    monkeypatch.setattr(clo.job.runner, "make_context", broken_context)
    with pytest.raises(RuntimeError, match="scripted expert failed"):
        run_job(compose(TINY), tmp_path / "run", tmp_path)
    info = json.loads((tmp_path / "run" / "run.json").read_text())
    assert info["status"] == "failed" and "OpenCabinet case 4" in info["error"]


class TracingEvaluator:
    """Simulates nothing: an episode of case c succeeds when c.index is even; its trace is c's.
    ``stop_after=k``: interrupted (KeyboardInterrupt) after k episodes."""

    def __init__(self, error_kind="", stop_after=None):
        self.calls, self.error_kind, self.stop_after = [], error_kind, stop_after

    def run(self, policy_dir, interface, cases, label, video_dir=None, on_result=None):
        from clo.runtime.episode import EpisodeResult

        self.calls.append((label, [c.index for c in cases]))
        results = []
        for c in cases:
            if self.stop_after is not None and len(results) == self.stop_after:
                raise KeyboardInterrupt  # the run is interrupted mid-evaluation
            results.append(EpisodeResult(case=c, success=c.index % 2 == 0, steps=10 + c.index, horizon=50,
                                         error_kind=self.error_kind, sim_s=0.5,
                                         trace={"eef_pos": np.full((3, 3), float(c.index)),
                                                "phase": ["reach", "grasp", ""]}))
            if on_result is not None:
                on_result(results[-1])
        return results


def test_a_sweep_shares_episodes_of_byte_identical_packages(compose, tmp_path):
    """runtime.episode_cache: a second run (a replicate) evaluating a byte-identical package on the
    same cases simulates nothing and gets the same episodes; changed code, another observation
    setting, or a timed-out episode is simulated again."""
    from clo.method.setup import RunContext
    from clo.runtime.episode_cache import EpisodeCache
    from clo.sim.cases import make_cases

    cfg = job_config(compose([]))
    cases = {"train": make_cases("OpenDrawer", "train", 3)}
    context = {"task": "OpenDrawer", "obs": "full"}

    def run(name, code, context=context, cases=cases, evaluator=None):
        pkg = tmp_path / name / "policy"
        pkg.mkdir(parents=True)
        (pkg / "policy.py").write_text(code)
        evaluator, recorder = evaluator or TracingEvaluator(), InfoRecorder()
        ctx = RunContext(cfg, tmp_path / name, name, tmp_path, recorder, None, evaluator, {}, cases,
                         episode_cache=EpisodeCache(tmp_path / "cache", context))
        return ctx.evaluate(pkg, "train", "g1 train"), evaluator.calls, recorder.info

    first, calls, info = run("r0", "A = 1\n")
    assert calls == [("g1 train", [0, 1, 2])] and "episodes_from_cache" not in info
    again, calls, info = run("r1", "A = 1\n")
    assert calls == [] and info["episodes_from_cache"] == {"g1 train": 3}
    assert [(r.case, r.success, r.steps, r.sim_s) for r in again] == [(r.case, r.success, r.steps, r.sim_s) for r in first]
    assert [r.trace["phase"] for r in again] == [["reach", "grasp", ""]] * 3
    np.testing.assert_array_equal(again[2].trace["eef_pos"], np.full((3, 3), 2.0))
    assert run("r2", "A = 2\n")[1] == [("g1 train", [0, 1, 2])]                      # other code
    assert run("r3", "A = 1\n", context={**context, "obs": "no_geom"})[1] == [("g1 train", [0, 1, 2])]
    more = {"train": make_cases("OpenDrawer", "train", 4)}
    assert run("r4", "A = 1\n", cases=more)[1] == [("g1 train", [3])]                # only the new case
    run("r5", "B = 1\n", evaluator=TracingEvaluator(error_kind="timeout"))
    assert run("r6", "B = 1\n")[1] == [("g1 train", [0, 1, 2])]                      # timeouts not kept


def test_an_interrupted_evaluation_resumes_with_the_episodes_it_had_left(compose, tmp_path):
    """The run's episode journal (run_dir/episodes/): a Test evaluation killed after 2 of its 5
    episodes simulates only the other 3 when the run resumes, and returns all 5 in case order;
    run.json says how many were resumed. A changed package, or the same package in another
    evaluation (another generation), is simulated in full."""
    from clo.method.setup import RunContext
    from clo.runtime.episode_cache import EpisodeCache
    from clo.sim.cases import make_cases

    cfg = job_config(compose([]))
    cases = {"test": make_cases("OpenDrawer", "test", 5)}
    pkg = tmp_path / "run" / "policy"
    pkg.mkdir(parents=True)
    (pkg / "policy.py").write_text("A = 1\n")

    def attempt(evaluator):
        recorder = InfoRecorder()
        journal = EpisodeCache(tmp_path / "run" / "episodes", {"task": "OpenDrawer"}, code_bound=False)
        ctx = RunContext(cfg, tmp_path / "run", "run", tmp_path, recorder, None, evaluator, {}, cases,
                         episode_journal=journal)
        return ctx.evaluate(pkg, "test", "g1 test"), recorder.info

    with pytest.raises(KeyboardInterrupt):
        attempt(TracingEvaluator(stop_after=2))
    resumed = TracingEvaluator()
    results, info = attempt(resumed)
    assert resumed.calls == [("g1 test", [2, 3, 4])] and info["episodes_resumed"] == {"g1 test": 2}
    assert [r.case.index for r in results] == [0, 1, 2, 3, 4]
    assert [r.success for r in results] == [True, False, True, False, True]
    (pkg / "policy.py").write_text("A = 2\n")
    changed = TracingEvaluator()
    attempt(changed)
    assert changed.calls == [("g1 test", [0, 1, 2, 3, 4])]
    # another evaluation of the same code (another generation) is not served by the journal
    cfg.runtime.reuse_identical_evaluations = False
    other = TracingEvaluator()
    recorder = InfoRecorder()
    journal = EpisodeCache(tmp_path / "run" / "episodes", {"task": "OpenDrawer"}, code_bound=False)
    RunContext(cfg, tmp_path / "run", "run", tmp_path, recorder, None, other, {}, cases,
               episode_journal=journal).evaluate(pkg, "test", "g2 test")
    assert other.calls == [("g2 test", [0, 1, 2, 3, 4])] and "episodes_resumed" not in recorder.info
