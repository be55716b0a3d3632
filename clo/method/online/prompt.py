"""The online baseline's prompts: the system prompt of a run and the message of each call."""
from __future__ import annotations

from clo.agents.tools.agent import render
from clo.agents.tools.context import demo_summary
from clo.obs.builder import BuiltObservation
from clo.obs.schema import interface_markdown
from clo.obs.text import image_parts, observation_text
from clo.protocols import Workspace

INSTRUCTION_SLOT = "{{episode_instruction}}"  # filled after each episode's reset


def system_prompt(workspace: Workspace, task, obs, max_actions: int) -> str:
    """The system prompt of every episode of a run (``task``, ``obs``: cfg.task, cfg.obs), with
    :data:`INSTRUCTION_SLOT` where each episode's instruction goes."""
    iface = interface_markdown(obs.option, task.name, "", task.horizon, obs.height, obs.width)
    return render("online_system", instruction=INSTRUCTION_SLOT,
                  interface_md=iface, demo_summary=demo_summary(workspace, tools=False),
                  max_actions=int(max_actions), horizon=int(task.horizon))


def step_text(step: int, horizon: int, executed: str, obs: BuiltObservation, max_parts: int) -> str:
    """The text of one call: where the episode is, what ran since the last call, the observation."""
    return render("online_step", step=step, horizon=horizon, executed=executed,
                  observation=observation_text(obs.builder, obs.eager, max_parts))


def step_content(text: str, obs: BuiltObservation, images: bool):
    """The user message content of one call: the text, and the camera images when asked for."""
    return [{"type": "text", "text": text}, *image_parts(obs.builder)] if images else text
