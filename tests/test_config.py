"""Every option of every config group composes, and bad input fails with a message that names it."""
from pathlib import Path

import pytest

GROUPS = ["task", "obs", "split", "budget", "ref", "model", "method", "experiment"]


def options(conf_dir: Path, group: str) -> list[str]:
    return sorted(p.stem for p in (conf_dir / group).glob("*.yaml"))


def test_every_group_has_options(conf_dir):
    for group in GROUPS:
        assert options(conf_dir, group), f"conf/{group}/ has no options"


@pytest.mark.parametrize("group", GROUPS)
def test_every_option_composes(compose, conf_dir, group):
    for option in options(conf_dir, group):
        cfg = compose([f"{group}={option}"])
        if group == "obs":
            assert cfg.obs.option == option
        if group == "ref":
            assert cfg.ref.name == option
        if group == "split":
            assert cfg.split.name == option and cfg.split.train >= 0


def test_defaults_are_the_offline_quick_run(compose):
    cfg = compose()
    assert (cfg.model.backend, cfg.method.name, cfg.task.name, cfg.obs.option, cfg.ref.name) == \
        ("synth", "iterative", "OpenDrawer", "full", "none")


def test_paper_protocols(compose):
    src = compose(["split=source", "budget=source"])
    assert (src.split.train, src.split.val, src.split.test, src.budget.generations) == (10, 10, 30, 5)
    abl = compose(["split=ablation", "budget=ablation"])
    assert (abl.split.train, abl.split.val, abl.split.test, abl.budget.generations) == (5, 5, 10, 3)
    tr = compose(["split=transfer", "budget=transfer"])
    assert (tr.split.train, tr.split.val, tr.split.test) == (5, 0, 10)


def test_misspelt_key_names_it(compose):
    with pytest.raises(Exception) as info:
        compose(["task.horizn=3"])
    assert "horizn" in str(info.value)


def test_wrong_type_names_the_key(compose):
    with pytest.raises(Exception) as info:
        compose(["split.train=abc"])
    assert "split.train" in str(info.value.__cause__ or info.value)


def test_validate_rejects_unknown_task(compose):
    from clo.config import ConfigError, job_config
    from clo.job.validate import validate
    cfg = compose(["task.name=OpenTheFridge"])
    with pytest.raises(ConfigError, match=r"known: .*OpenDrawer \(task=open_drawer\)"):
        validate(job_config(cfg))


def test_evaluate_needs_a_policy(compose, tmp_path):
    from clo.config import ConfigError, job_config
    from clo.job.validate import validate
    with pytest.raises(ConfigError, match="policy=DIR"):
        validate(job_config(compose(["method=evaluate"])))
    with pytest.raises(ConfigError, match="no policy.py"):
        validate(job_config(compose(["method=evaluate", f"policy={tmp_path}"])))


def test_the_users_sweep_line_composes(compose):
    """`clo -m obs=rgb_only,full ref=none,initial4,best4`: each job's config composes."""
    for obs in ("rgb_only", "full"):
        for ref in ("none", "initial4", "best4"):
            cfg = compose([f"obs={obs}", f"ref={ref}"])
            assert cfg.obs.option == obs and cfg.ref.name == ref
            if ref != "none":
                assert cfg.ref.archive.endswith(f"archives/synth/r0/{ref}")


def test_the_archive_version_and_the_cases_follow_the_replicate(compose):
    """Transfer replicate r reads the archive source replicate r exports, and draws its own cases."""
    from clo.config import job_config
    from clo.sim.cases import family_seed_base
    jobs = [job_config(compose([f"replicate={r}", "ref=best4"])) for r in (0, 1, 2)]
    assert [j.ref.archive for j in jobs] == [f"outputs/archives/synth/r{r}/best4" for r in (0, 1, 2)]
    assert [j.archive_dir for j in jobs] == [f"outputs/archives/synth/r{r}" for r in (0, 1, 2)]
    assert len({j.seed_base for j in jobs}) == 3
    assert jobs[0].seed_base == family_seed_base("dev", 0) == 0  # today's dev cases
    # the conditions of one replicate share its cases (paired comparisons)
    conditions = [["obs=rgb_only"], ["ref=initial4"], ["ref=best4", "obs=no_geom"], ["model=replay"]]
    assert {job_config(compose([*c, "replicate=1"])).seed_base for c in conditions} == {jobs[1].seed_base}


@pytest.mark.parametrize("preset", ["table1_source", "table2_ablation", "table3_transfer"])
def test_the_report_presets_run_on_the_report_family(compose, preset):
    from clo.sim.cases import FAMILY_BASES, family_seed_base
    cfg = compose([f"experiment={preset}"])
    assert cfg.split.family == "report"
    assert family_seed_base(cfg.split.family, cfg.replicate) == FAMILY_BASES["report"]
    assert compose(["experiment=smoke"]).split.family == "dev"  # the test suite's preset stays dev


def test_an_unknown_family_or_replicate_is_refused(compose):
    from clo.config import ConfigError, job_config
    from clo.job.validate import validate
    with pytest.raises(ConfigError, match="split.family='holdout' is unknown; choose one of dev, report"):
        job_config(compose(["split.family=holdout"]))
    with pytest.raises(ConfigError, match="replicate=-1 is out of range"):
        validate(job_config(compose(["replicate=-1"])))


def test_sweep_callback_reads_swept_refs():
    from omegaconf import OmegaConf

    from clo.archive.sweep_callback import swept_values
    cfg = OmegaConf.create({"hydra": {"overrides": {"task": ["obs=rgb_only,full", "ref=none,initial4,best4"]},
                                      "sweeper": {"params": {"ref": "choice(none,best4)"}}}})
    assert swept_values(cfg, "ref") == {"none", "initial4", "best4"}
    assert swept_values(cfg, "obs") == {"rgb_only", "full"}


def test_task_options_match_the_registry(conf_dir, compose):
    from clo.sim.registry import TASKS, config_name
    options = {p.stem for p in (conf_dir / "task").glob("*.yaml")}
    assert options == {config_name(n) for n in TASKS}, "every registered task needs conf/task/<name>.yaml"
    for name, info in TASKS.items():
        cfg = compose([f"task={config_name(name)}"])
        assert (cfg.task.name, cfg.task.role, cfg.task.horizon) == (info.name, info.role, info.horizon)


@pytest.mark.parametrize("preset, key, under", [("smoke", "archive_root", "archives"),
                                                ("table3_transfer", "runtime.episode_cache", "episode_cache")])
def test_preset_paths_follow_a_moved_sweep(conf_dir, tmp_path, preset, key, under):
    """`clo -m experiment=smoke hydra.sweep.dir=ELSEWHERE` keeps the archives it builds (and Table III
    its episode cache) inside ELSEWHERE, not in ./outputs of the current directory."""
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.hydra_config import HydraConfig
    from omegaconf import OmegaConf

    from clo.config import register_configs

    register_configs()
    GlobalHydra.instance().clear()
    moved = tmp_path / "elsewhere"
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        cfg = hydra_compose(config_name="config", return_hydra_config=True,
                            overrides=[f"experiment={preset}", f"hydra.sweep.dir={moved}", "ref=best4"])
    HydraConfig.instance().set_config(cfg)
    assert OmegaConf.select(cfg, key) == f"{moved}/{under}"
    if preset == "smoke":
        assert cfg.ref.archive == f"{moved}/archives/synth/r0/best4"


def test_each_method_option_has_its_own_typed_schema(compose):
    """method=iterative has no online fields; a misspelt or out-of-range method option fails at start."""
    from clo.config import ConfigError, IterativeMethodConfig, OnlineMethodConfig, job_config

    it = job_config(compose(["method=iterative"])).method
    assert isinstance(it, IterativeMethodConfig) and not hasattr(it, "calls_per_episode")
    assert it._target_ == "clo.method.iterative.run_iterative"
    online = job_config(compose(["method=online", "method.images=true"])).method
    assert isinstance(online, OnlineMethodConfig) and online.images
    with pytest.raises(Exception, match="images"):
        compose(["method=iterative", "method.images=true"])
    with pytest.raises(ConfigError, match="calls_per_episode"):
        job_config(compose(["method=online", "method.calls_per_episode=0"]))


def test_each_model_and_agent_gets_its_own_archive_version(compose, tmp_path):
    """Source runs of two models (or one model under two agents) never export into one archive
    version; an archive_dir pointed at another writer's version is refused at export, naming both."""
    from clo import archive
    from clo.config import job_config
    dirs = {o: job_config(compose(list(o))).archive_dir for o in
            [(), ("model=openai",), ("model=openai", "agent=mini_swe_agent"), ("model=openai", "model.model=openai/gpt-4.1"),
             ("model=anthropic",)]}
    assert dirs[()] == "outputs/archives/synth/r0"
    assert dirs[("model=openai", "model.model=openai/gpt-4.1")] == "outputs/archives/openai-gpt-4.1_tools/r0"
    assert len(set(dirs.values())) == len(dirs)
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "policy.py").write_text("A = 1\n")
    synth = {"model": "synth", "model_string": None, "agent": "synth"}
    archive.export(tmp_path / "best4", "OpenDrawer", pkg, {"run_id": "a", **synth})
    archive.export(tmp_path / "best4", "TurnOnMicrowave", pkg, {"run_id": "b", **synth})  # same writer: fine
    gpt = {"model": "openai", "model_string": "openai/gpt-4.1", "agent": "tools"}
    with pytest.raises(archive.ArchiveConflict, match=r"written by .*synth.*openai/gpt-4.1.*archive_dir"):
        archive.export(tmp_path / "best4", "OpenDrawer", pkg, {"run_id": "c", **gpt})
    assert archive.writers(archive.read_manifest(tmp_path / "best4")) == [synth]


def test_archive_source_runs_are_composed(compose):
    """The archive builder's source-run config: composed with the source conditions, the rest
    (split, budget, model, runtime, ...) taken from the config that needs the archive."""
    from clo.archive.build import source_config
    from clo.config import job_config

    cfg = compose(["task=close_drawer", "obs=rgb_only", "ref=best4", "split=ablation", "budget.generations=2",
                   "replicate=2", "export_archive=false", "runtime.workers=2"])
    src = job_config(source_config(cfg, "OpenDrawer"))
    assert (src.task.name, src.obs.option, src.ref.name, src.method.name) == ("OpenDrawer", "full", "none", "iterative")
    assert (src.split.name, src.budget.generations, src.runtime.workers) == ("ablation", 2, 2)
    # replicate 2's archive is built from replicate 2's source cases, into its own version
    assert (src.experiment, src.replicate, src.export_archive) == ("archive_build", 2, True)
    assert src.archive_dir == job_config(cfg).archive_dir == "outputs/archives/synth/r2"
