"""The ``agent=`` options' typed schemas (``conf/agent/``): one dataclass per coding-agent scaffold,
its constructor's options as fields; ``clo.config`` registers them and types ``CloConfig.agent``."""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from omegaconf import MISSING

from clo.errors import ConfigError

if TYPE_CHECKING:
    from clo.config import CloConfig


@dataclass
class AgentConfig:
    """The coding agent (``conf/agent/``): ``_target_`` names its class; the subclasses add its
    typed options. ``clo.agents.build_agent`` instantiates it with the runtime pieces it takes."""
    _target_: str = MISSING
    #: the conf/agent option and the model backend it works with (model=synth implies agent=synth)
    option: ClassVar[str] = ""
    model_backend: ClassVar[str] = ""
    #: its policies may become archived references (initial4/best4) for other tasks
    archives_its_policies: ClassVar[bool] = True
    #: Train feedback gets key frames (PNGs) from the policy cameras where the obs option has RGB;
    #: a typed option of the LLM scaffolds (false for a text-only model), never for synth/replay
    train_images: ClassVar[bool] = False

    def check(self, job: CloConfig) -> None:
        """Each model= option selects its agent; an explicit agent= may not contradict it."""
        if self.model_backend and self.model_backend != job.model.backend:
            models = (f"model={self.option}" if self.model_backend != "litellm"
                      else "an LLM model= (openai|anthropic|gemini|ollama|openai_compatible)")
            raise ConfigError(f"agent={self.option} works with {models}, not model={job.model.name}; every "
                              f"model= option selects its agent itself: drop agent={self.option}, or choose "
                              f"a matching model=")


@dataclass
class SynthAgentConfig(AgentConfig):
    """agent=synth: the embedded offline synthesizer (needs model=synth; no options)."""
    _target_: str = "clo.agents.synth.agent.SynthAgent"
    option: ClassVar[str] = "synth"
    model_backend: ClassVar[str] = "synth"


@dataclass
class ReplayAgentConfig(AgentConfig):
    """agent=replay: the difficulty probe (needs model=replay; no options). Replays the nearest
    demo open-loop; an engineered baseline, not a model, so its packages are never archived."""
    _target_: str = "clo.agents.replay.agent.ReplayAgent"
    option: ClassVar[str] = "replay"
    model_backend: ClassVar[str] = "replay"
    archives_its_policies: ClassVar[bool] = False

    def check(self, job: CloConfig) -> None:
        super().check(job)
        if job.ref.reads_archive:
            raise ConfigError(f"model=replay reads no references; use ref=none, not ref={job.ref.name}")


@dataclass
class ToolLoopAgentConfig(AgentConfig):
    """agent=tools: the tool-using loop over the workspace, driven by an LLM ``model=``."""
    _target_: str = "clo.agents.tools.agent.ToolLoopAgent"
    tool_calling: bool = True          # offer tools (False: the text protocol, a ```python answer)
    max_turns: int = 40                # model turns per session (budget.api_calls caps it too)
    python_timeout_s: float = 60.0     # run_python wall-clock limit
    max_tool_output_chars: int = 12000 # longest tool result shown to the model
    train_images: bool = True          # show Train key frames as image content (false: text-only model)
    option: ClassVar[str] = "tools"
    model_backend: ClassVar[str] = "litellm"


@dataclass
class MiniSweAgentConfig(AgentConfig):
    """agent=mini_swe_agent: mini-swe-agent's own agent class (``pip install -e '.[agents]'``), its
    model calls sent through clo's LLM client, each bash command run in the policy sandbox."""
    _target_: str = "clo.agents.mini_swe.agent.MiniSweAgent"
    tool_calling: bool = True          # the bash tool (False: mini-swe-agent's text protocol, one
                                       # ```mswea_bash_command block per answer)
    max_steps: int = 40                # model calls per session (budget.api_calls caps it too)
    command_timeout_s: float = 60.0    # wall-clock limit of one bash command
    max_output_chars: int = 10000      # longest command output shown to the model (head and tail kept)
    train_images: bool = True          # show Train key frames (multimodal; false: text-only model)
    option: ClassVar[str] = "mini_swe_agent"
    model_backend: ClassVar[str] = "litellm"

    def check(self, job: CloConfig) -> None:
        super().check(job)
        import importlib.util

        if importlib.util.find_spec("minisweagent") is None:
            raise ConfigError("agent=mini_swe_agent needs mini-swe-agent, which is not installed: "
                              "pip install -e '.[agents]' in clo's checkout (mini-swe-agent 2.4.6), or pick "
                              "agent=tools")


def agent_option(target: object) -> str:
    """The ``agent=`` option whose class is ``target`` (an agent config's ``_target_``); "" if none."""
    options = {getattr(c, "_target_", None): c.option for c in AgentConfig.__subclasses__()}
    return options.get(target, "")
