"""Structured configs: the typed schema behind every ``conf/`` group.

Registered in Hydra's ConfigStore as ``clo_schema`` (the root) so that a misspelt key or a value
of the wrong type fails at start with OmegaConf's message naming the key and its group.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Optional

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from clo.agents.config import (AgentConfig, MiniSweAgentConfig, ReplayAgentConfig, SynthAgentConfig,
                               ToolLoopAgentConfig, agent_option)
from clo.errors import ConfigError
from clo.runtime.sandbox import SandboxConfig

#: The Hydra config groups. In the source tree ``clo/conf`` is a link to the top-level ``conf/``;
#: builds (wheel, sdist) copy its files into the package, so an installed clo has them too.
CONF_DIR = Path(__file__).resolve().parent / "conf"


def _given(value: Any) -> bool:
    """False for MISSING: a schema's own defaults hold it until an option fills the field in."""
    return value != MISSING


@dataclass
class TaskConfig:
    """A task option (conf/task/<option>.yaml; :mod:`clo.sim.registry` reads the same files)."""

    _target_: str = MISSING      # the env class, e.g. clo.sim.tasks.open_drawer.OpenDrawer
    name: str = MISSING          # RoboCasa class name, e.g. OpenDrawer
    role: str = MISSING          # source | target | excluded
    horizon: int = MISSING       # control steps at 20 Hz


@dataclass
class ObsConfig:
    option: str = "full"         # full | rgb_only | no_3d | no_geom | no_contact
    height: int = 128
    width: int = 128
    shadows: bool = False        # software rendering: shadows and reflections cost ~2x
    reflections: bool = False

    def __post_init__(self) -> None:
        from clo.obs.schema import ABLATIONS

        if self.option not in ABLATIONS:
            raise ConfigError(f"obs.option={self.option!r} is unknown; choose obs= one of {', '.join(ABLATIONS)}")


@dataclass
class SplitConfig:
    name: str = MISSING
    train: int = MISSING         # Train cases (= demos, one per Train case, same initial states)
    val: int = MISSING
    test: int = MISSING
    family: str = "dev"          # case family: dev (development, tests) | report (the presets)

    def __post_init__(self) -> None:
        from clo.sim.cases import FAMILY_BASES

        for name in ("train", "val", "test"):
            if _given(getattr(self, name)) and getattr(self, name) < 0:
                raise ConfigError(f"split.{name} must be >= 0")
        if self.family not in FAMILY_BASES:
            raise ConfigError(f"split.family={self.family!r} is unknown; choose one of "
                              f"{', '.join(FAMILY_BASES)} (report is for the experiment= presets)")


@dataclass
class BudgetConfig:
    name: str = MISSING
    generations: int = MISSING   # K, including the first executable generation
    error_repairs: int = 1       # re-runs of repaired code on the same Train cases after a crash
    max_attempts_per_generation: int = 3  # candidates tried until one executes
    wall_clock_s: float = 1800.0 # per agent session (the paper: 30 minutes)
    api_calls: int = 80          # per agent session (the paper: 80)
    cost_usd: float = 20.0       # per agent session
    #: USD a whole sweep may spend (all its jobs, ledger ``sweep_ledger``): no new agent session starts
    #: once it is spent (None: no sweep cap). Neither key enters a run's config digest.
    sweep_cost_usd: Optional[float] = None
    sweep_ledger: Optional[str] = None  # conf/config.yaml: <sweep dir>/llm_spend.jsonl (<run dir>/ for one run)

    def __post_init__(self) -> None:
        if _given(self.generations) and self.generations < 1:
            raise ConfigError("budget.generations must be >= 1")


@dataclass
class RefConfig:
    name: str = "none"           # none | initial4 | best4
    archive: Optional[str] = None  # archive directory; null for ref=none

    def __post_init__(self) -> None:
        if self.name not in ("none", "initial4", "best4"):
            raise ConfigError(f"ref.name={self.name!r} is unknown; choose ref=none|initial4|best4")
        if self.name != "none" and not self.archive:
            raise ConfigError(f"ref={self.name} needs ref.archive (a directory)")

    @property
    def reads_archive(self) -> bool:
        return self.name != "none"


@dataclass
class ClientConfig:
    """Options of the LLM client itself (clo/llm); none of them is sent to the provider."""
    timeout_s: float = 300.0     # per request (also capped by the session's remaining wall clock)
    max_retries: int = 4         # retries after a 429 / 5xx / timeout / connection error
    retry_base_s: float = 2.0    # first backoff; doubles each retry
    retry_max_s: float = 60.0    # backoff cap (a longer Retry-After is capped too)
    input_cost_per_token: Optional[float] = None   # USD; None: litellm's cost map
    output_cost_per_token: Optional[float] = None  # USD; None: litellm's cost map
    context_window: Optional[int] = None  # prompt + answer tokens the model takes; None: litellm's max_input_tokens


@dataclass
class ModelConfig:
    name: str = "synth"
    backend: str = "synth"       # synth (embedded, offline) | replay (embedded probe) | litellm
    model: Optional[str] = None  # litellm model string
    api_key_env: Optional[str] = None
    api_base: Optional[str] = None
    params: dict[str, Any] = field(default_factory=dict)  # provider parameters, sent to litellm as they are
    client: ClientConfig = field(default_factory=ClientConfig)
    replay: bool = False         # serve every response from cache_dir; zero requests
    cache_dir: Optional[str] = None  # response cache; default <run_dir>/llm/cache (set one to share)


@dataclass
class MethodConfig:
    """A method option (``conf/method/``): ``_target_`` names the function that runs it,
    ``run(ctx: RunContext) -> summary``; the subclasses add the method's own typed options. The
    class variables say what a method needs before it starts (they are not options)."""
    _target_: str = MISSING
    name: str = MISSING
    #: a model writes the code or acts: credentials are checked and demonstrations recorded
    uses_model: ClassVar[bool] = False
    #: ref=initial4|best4 gives the agent the archive (missing archives are built first)
    reads_references: ClassVar[bool] = False
    #: the model column of a method that runs no model= backend and no agent scaffold ("": model=)
    row_model: ClassVar[str] = ""

    def runs_trusted_code_only(self, model_name: str) -> bool:
        """Only clo's own code runs in the policy sandbox (no model-written or foreign package)."""
        return False

    def check(self, job: CloConfig) -> None:
        """Cross-field requirements of this method on the rest of the job's config."""
        if job.case_ids is not None:
            raise ConfigError(f"case_ids= picks the cases method=evaluate scores; method={self.name} runs its "
                              "splits whole (drop case_ids, or use method=evaluate policy=DIR)")
        if self.uses_model and job.split.train < 1:
            raise ConfigError("split.train must be >= 1: the Train cases are also the demonstrations")


@dataclass
class IterativeMethodConfig(MethodConfig):
    """method=iterative: the paper's method (generations, Validation selection, Test, archive)."""
    _target_: str = "clo.method.iterative.run_iterative"
    name: str = "iterative"
    #: Test the selected and the first executable generation only, as the paper does (they give
    #: Table I's two rows). true also tests every other executable generation, for the run page's
    #: per-generation Test column: on the source protocol that is up to 150 Test episodes, not 60.
    evaluate_all_generations_on_test: bool = False
    uses_model: ClassVar[bool] = True
    reads_references: ClassVar[bool] = True

    def runs_trusted_code_only(self, model_name: str) -> bool:
        return model_name in ("synth", "replay")  # clo's embedded agents write the policies


@dataclass
class OnlineMethodConfig(MethodConfig):
    """method=online: the model acts during each Test episode (clo/method/online.py)."""
    _target_: str = "clo.method.online.run_online"
    name: str = "online"
    max_actions_per_call: int = 20   # longest action sequence one answer may hold
    calls_per_episode: int = 200     # API-call limit of one episode's session
    history_turns: int = 2           # earlier observation/answer pairs kept in each request
    max_bad_answers: int = 3         # unparsable answers in a row that end the episode
    max_parts: int = 30              # labelled parts listed per observation (largest first)
    images: bool = False             # also send the three RGB camera images (vision models)
    uses_model: ClassVar[bool] = True

    def __post_init__(self) -> None:
        if self.max_actions_per_call < 1 or self.calls_per_episode < 1:
            raise ConfigError("method.max_actions_per_call and method.calls_per_episode must be >= 1")

    def runs_trusted_code_only(self, model_name: str) -> bool:
        return True  # the model acts; no code of its runs

    def check(self, job: CloConfig) -> None:
        if job.model.backend != "litellm":
            raise ConfigError("method=online needs a language model that acts during the episode; choose an LLM "
                              "with model=openai|anthropic|gemini|ollama|openai_compatible (model=synth writes "
                              "policy code and cannot act online)")
        if job.ref.reads_archive:
            raise ConfigError("method=online acts without references; use ref=none (archives are for method=iterative)")
        if job.split.test < 1:
            raise ConfigError("method=online runs the Test cases: split.test must be >= 1")
        super().check(job)


@dataclass
class EvaluateMethodConfig(MethodConfig):
    """method=evaluate: score the package ``policy=DIR`` on ``split_name`` (from anywhere: untrusted)."""
    _target_: str = "clo.method.evaluate.run_evaluate"
    name: str = "evaluate"

    def check(self, job: CloConfig) -> None:
        if not job.policy:
            raise ConfigError("method=evaluate needs policy=DIR, a folder with policy.py defining class Policy")
        if not (Path(job.policy) / "policy.py").is_file():
            raise ConfigError(f"policy={job.policy}: no policy.py in that folder")
        if job.split_name not in ("train", "val", "test"):
            raise ConfigError(f"split_name={job.split_name!r}; choose train, val or test")
        if job.case_ids is not None:
            check_case_ids(list(job.case_ids), job.split_name, getattr(job.split, job.split_name))


def check_case_ids(ids: list[int], split: str, n: int) -> None:
    """``case_ids`` must name cases of the split as this job draws them (``split.<split>=n``)."""
    from clo.sim.cases import SPLIT_OFFSET

    first = SPLIT_OFFSET[split]
    outside = [i for i in ids if not first <= i < first + n]
    if not ids or outside:
        have = f"case ids {first}-{first + n - 1}" if n else "no cases"
        raise ConfigError(f"case_ids={ids}: {outside or 'empty'} not in split_name={split} (split.{split}={n} gives "
                          f"{have}); choose ids from those, or raise split.{split}")


@dataclass
class BCMethodConfig(MethodConfig):
    """method=bc: robomimic's BC-Transformer trained on the Train demos (RGB of ``cameras`` plus
    ``low_dim`` proprioception, RoboCasa's recipe), its last checkpoint frozen and evaluated on Test
    through the policy sandbox (clo/method/bc.py). The defaults are a reduced schedule for a 2-core
    CPU; ``method=bc_robocasa`` is RoboCasa's full schedule for a GPU."""
    _target_: str = "clo.method.bc.run_bc"
    name: str = "bc"
    schedule: str = "cpu"            # the schedule's name, recorded in run.json
    epochs: int = 10
    steps_per_epoch: Optional[int] = 50  # gradient steps per epoch (None: one pass over the demos)
    batch_size: int = 16
    image_size: int = 64             # the cameras' frames are block-mean downsampled to this size
    context_length: int = 10         # frames the transformer sees
    backbone: str = "ShallowConv"    # robomimic visual backbone (RoboCasa: ResNet18Conv)
    embed_dim: int = 256
    num_layers: int = 4
    num_heads: int = 4
    lr: float = 1e-4
    device: str = "cpu"
    num_data_workers: int = 0
    keep_checkpoints: Optional[int] = 2  # newest epoch checkpoints kept (None: all; a full-schedule one is ~0.6 GB)
    cameras: list = field(default_factory=lambda: [
        "robot0_agentview_left_image", "robot0_agentview_right_image", "robot0_eye_in_hand_image"])
    low_dim: list = field(default_factory=lambda: [
        "robot0_base_to_eef_pos", "robot0_base_to_eef_quat", "robot0_base_pos", "robot0_base_quat",
        "robot0_gripper_qpos"])
    policy_memory_mb: int = 16384    # the policy process loads torch: more address space and start-up
    policy_init_timeout_s: float = 180.0
    policy_step_timeout_s: float = 10.0
    #: the model column of its rows (it runs no LLM and no agent scaffold)
    row_model: ClassVar[str] = "bc_transformer"

    def runs_trusted_code_only(self, model_name: str) -> bool:
        return True  # clo's own policy file and a checkpoint it trained

    def check(self, job: CloConfig) -> None:
        import importlib.util

        if importlib.util.find_spec("robomimic") is None or importlib.util.find_spec("torch") is None:
            raise ConfigError("method=bc needs robomimic and torch, which are not installed: "
                              "pip install -e '.[bc]' in clo's checkout")
        if job.split.train < 1 or job.split.test < 1:
            raise ConfigError("method=bc trains on the Train demos and tests on Test: split.train and split.test "
                              "must be >= 1")
        if job.ref.reads_archive:
            raise ConfigError("method=bc learns from demonstrations only; use ref=none")
        if self.epochs < 1 or self.batch_size < 1 or self.context_length < 1:
            raise ConfigError("method.epochs, method.batch_size and method.context_length must be >= 1")
        if self.device.startswith("cuda"):
            import torch

            if not torch.cuda.is_available():
                raise ConfigError(f"method.device={self.device} but torch sees no GPU here; use method.device=cpu "
                                  f"(the reduced schedule, method=bc) or run on a machine with one")
        if job.obs.height % self.image_size or job.obs.width % self.image_size:
            raise ConfigError(f"method.image_size={self.image_size} must divide obs.height={job.obs.height} and "
                              f"obs.width={job.obs.width} (frames are downsampled by block means)")


@dataclass
class RuntimeConfig:
    """How episodes run. The sandbox limits' defaults have one home, ``SandboxConfig``."""
    workers: int = 1
    sandbox: str = SandboxConfig.backend  # auto | bwrap | unshare | none
    memory_mb: int = SandboxConfig.memory_mb
    step_timeout_s: float = SandboxConfig.step_timeout_s
    init_timeout_s: float = SandboxConfig.init_timeout_s
    episode_timeout_s: float = SandboxConfig.episode_timeout_s
    progress: bool = True
    #: rollout MP4s (policy cameras + front view, clo.runtime.video) of each tested package's first Test
    #: success and first Test failure, re-executed after its Test evaluation into test/videos/<digest>/
    video: bool = False
    #: a generation byte-identical to an earlier one reuses that one's episodes on the same split
    reuse_identical_evaluations: bool = True
    #: a directory shared by a sweep's runs: an episode of a byte-identical package on the same case
    #: (same task, obs, sandbox settings and clo code) is taken from there (None: off)
    episode_cache: Optional[str] = None


@dataclass
class CloConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    obs: ObsConfig = field(default_factory=ObsConfig)
    split: SplitConfig = field(default_factory=SplitConfig)
    budget: BudgetConfig = field(default_factory=BudgetConfig)
    ref: RefConfig = field(default_factory=RefConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    method: MethodConfig = field(default_factory=MethodConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    experiment: str = "default"
    replicate: int = 0
    seed: int = 0                          # agent seed (synth is deterministic given it)
    policy: Optional[str] = None           # method=evaluate: the policy package to score
    split_name: str = "test"               # method=evaluate: which split to score
    case_ids: Optional[list[int]] = None   # method=evaluate: score only these cases of split_name
    archive_root: str = "outputs/archives" # where source runs export initial4/ and best4/
    #: the archive version of this writer (model and agent, ``archive_writer``) and replicate: source
    #: replicate r exports to it, transfer replicate r reads it (ref=initial4|best4 point into it), so
    #: replicates never share a source run and two models' implementations never mix
    archive_dir: str = "${archive_root}/${clo.writer:}/r${replicate}"
    export_archive: bool = True            # source runs with ref=none and obs=full export to archive_root
    archive_autobuild: bool = True         # ref=initial4|best4 with no archive: run the source tasks first
    resume: bool = True
    dry_run: bool = False                  # print the plan (runs, sessions, calls, USD bound) and exit

    @property
    def seed_base(self) -> int:
        """The seed base of this job's cases: its case family and replicate."""
        from clo.sim.cases import family_seed_base

        return family_seed_base(self.split.family, self.replicate)


def archive_writer(model_name: str, model_string: Optional[str], agent_target: str) -> str:
    """The path component naming who wrote an archive version: the model option, or its litellm
    model string, then the agent scaffold where the model does not imply it (``synth``,
    ``openai-gpt-4.1_tools``, ``openai-gpt-4.1_mini_swe_agent``); characters other than
    letters, digits, ``.``, ``_`` and ``-`` become ``-``."""
    agent = agent_option(agent_target) or agent_target.rsplit(".", 1)[-1]
    parts = [model_string or model_name] + ([] if agent == model_name else [agent])
    return re.sub(r"[^A-Za-z0-9._-]+", "-", "_".join(parts))


def config_writer(*, _root_: DictConfig) -> str:
    """``${clo.writer:}``: :func:`archive_writer` of the config's model and agent (archive versions,
    run and sweep job folders)."""
    return archive_writer(_root_.model.name, _root_.model.get("model"), _root_.agent._target_)


def sweep_ledger() -> Optional[str]:
    """``${clo.sweep_ledger:}``: where a sweep's jobs record what they spend (``budget.sweep_cost_usd``):
    ``<sweep dir>/llm_spend.jsonl`` in a ``-m`` sweep, ``<run dir>/llm_spend.jsonl`` in a single run
    of the ``clo`` app, None outside a Hydra app (then ``budget.sweep_ledger`` must be given)."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if not HydraConfig.initialized():
        return None
    hc = HydraConfig.get()
    if hc.mode == RunMode.MULTIRUN:
        return str(Path(hc.sweep.dir) / "llm_spend.jsonl")
    out = OmegaConf.select(hc, "runtime.output_dir", default=None, throw_on_missing=False)
    return str(Path(out) / "llm_spend.jsonl") if out else None


def register_configs() -> None:
    for name, resolver in (("clo.writer", config_writer), ("clo.sweep_ledger", sweep_ledger)):
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, resolver)
    cs = ConfigStore.instance()
    cs.store(name="clo_schema", node=CloConfig)
    cs.store(group="agent", name="synth_schema", node=SynthAgentConfig)
    cs.store(group="agent", name="replay_schema", node=ReplayAgentConfig)
    cs.store(group="agent", name="tools_schema", node=ToolLoopAgentConfig)
    cs.store(group="agent", name="mini_swe_agent_schema", node=MiniSweAgentConfig)
    for name, node in (("iterative", IterativeMethodConfig), ("online", OnlineMethodConfig),
                       ("evaluate", EvaluateMethodConfig), ("bc", BCMethodConfig)):
        cs.store(group="method", name=f"{name}_schema", node=node)


def job_config(cfg: DictConfig) -> CloConfig:
    """A composed config as its dataclasses, each running its own field checks (interpolations
    resolved; Hydra's own ``hydra`` node, present in a sweep-level config, left out)."""
    def typed(value: Any) -> Any:
        return OmegaConf.to_object(value) if isinstance(value, DictConfig) else value
    return CloConfig(**{f.name: typed(cfg[f.name]) for f in fields(CloConfig)})
