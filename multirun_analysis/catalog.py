"""Names and orders taken from the paper: tasks, observation options, references. Task roles
are clo's (``clo.sim.registry``), and so are the groups each observation option removes
(``clo.obs.schema``); the paper's lists here only order, label and group the tables."""

from __future__ import annotations

from collections.abc import Iterable

from clo.obs.schema import ABLATIONS
from clo.sim.registry import source_tasks

# Table I's columns in paper order (the tasks the paper reports numbers for).
SOURCE_TASKS: tuple[str, ...] = (
    "TurnOffSinkFaucet",
    "OpenDrawer",
    "PickPlaceCounterToSink",
    "TurnOnMicrowave",
)

# Table III groups targets by task-structure similarity (paper order).
TARGET_GROUPS: dict[str, str] = {
    "TurnOnSinkFaucet": "Near",
    "PickPlaceSinkToCounter": "Near",
    "CloseDrawer": "Near",
    "TurnOffMicrowave": "Near",
    "OpenMicrowave": "Intermediate",
    "PickPlaceCounterToCabinet": "Intermediate",
    "OpenCabinet": "Far",
    "TurnOnStove": "Far",
    "CoffeeSetupMug": "Far",
}
TARGET_TASKS: tuple[str, ...] = tuple(TARGET_GROUPS)
OTHER_GROUP = "Other"

OBS_ORDER: tuple[str, ...] = ("rgb_only", "no_3d", "no_geom", "no_contact", "full")
OBS_LABELS: dict[str, str] = {
    "rgb_only": "RGB only",
    "no_3d": "Without metric 3D",
    "no_geom": "Without GT-Geom",
    "no_contact": "Without contact",
    "full": "Full",
}
# Table II's observation-group columns: (header, CSV column, clo's observation group).
OBS_GROUP_COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("RGB", "rgb", "rgb"), ("3D", "3d", "metric_3d"), ("GT-Geom", "gt_geom", "gt_geom"),
    ("Contact", "contact", "contact"),
)
OBS_GROUPS: tuple[str, ...] = tuple(header for header, _, _ in OBS_GROUP_COLUMNS)
OBS_CHECK_KEYS: tuple[str, ...] = tuple(key for _, key, _ in OBS_GROUP_COLUMNS)
# obs option -> whether each of OBS_GROUPS is present, from the groups clo's option removes.
OBS_CHECKS: dict[str, tuple[bool, ...]] = {
    option: tuple(group not in removed for _, _, group in OBS_GROUP_COLUMNS)
    for option, removed in ABLATIONS.items()
}

# Engineered offline probes: ``model=`` options that are not coding models. Each gets a Table I row
# of its own, labelled as a probe (never a model's result), and stays out of Fig. 3 and Tables II-III.
PROBES: dict[str, str] = {
    "replay": "Replay (demos; open-loop probe)",
}
PROBE_NOTE = ("Probe rows are engineered offline baselines, not coding models. Replay (demos; open-loop "
              "probe) sends the actions of the demonstration whose initial robot state is nearest, "
              "without perception and never revised: a task it solves does not need closed-loop code.")

# What each measured row's agent is called: "<kind> (<model>)", e.g. "Iterative (synth)".
AGENT_KINDS: dict[str, str] = {
    "selected": "Iterative", "first_executable": "First executable", "online": "Online",
}
SYNTH = "synth"
SYNTH_NOTE = ("synth is an engineered program synthesizer, not an LLM: it writes closed-loop phase programs "
              "from the demos in the robot's base frame and revises them from Train feedback.")


# The coding-agent scaffold (clo's ``agent=`` option) a ``model=`` option implies: the embedded agents
# are their own model. Every LLM ``model=`` runs whichever scaffold the run chose (tools by default).
IMPLIED_AGENTS: dict[str, str] = {"synth": "synth", "replay": "replay"}
DEFAULT_AGENT = "tools"
# How labels name a scaffold (the ``agent=`` option where absent).
AGENT_NAMES: dict[str, str] = {"tools": "tools", "mini_swe_agent": "mini-swe-agent"}
# Methods whose model runs without an agent scaffold (online: the LLM answers each control step
# itself), so their rows are named and grouped by the model alone whatever ``agent`` a run recorded.
SCAFFOLD_FREE_METHODS: frozenset[str] = frozenset({"online", "bc"})


def infer_agent(model: str) -> str:
    """The scaffold of a run recorded before runs named theirs: the one its ``model=`` implies,
    else ``tools`` (then the only scaffold for LLM models)."""
    return IMPLIED_AGENTS.get(str(model), DEFAULT_AGENT)


def model_label(model_id: str, agent: str, method: str = "iterative") -> str:
    """A row's model as labels name it: ``"gpt-4o; mini-swe-agent"``, or the model alone where it
    implies its scaffold (``"synth"``) or the method runs none (online). Distinct (model, agent)
    pairs of a scaffolded method get distinct labels."""
    if agent in IMPLIED_AGENTS.values() or not agent or method in SCAFFOLD_FREE_METHODS:
        return str(model_id)
    return f"{model_id}; {AGENT_NAMES.get(agent, agent)}"


def agent_label(kind: str, model: str) -> str:
    """``"Iterative (synth)"``, ``"Online (openai/gpt-4.1; tools)"``: the kind of row and the model
    (a ``model_label``) it ran."""
    return f"{AGENT_KINDS.get(kind, kind)} ({model})"


def model_notes(models: Iterable[str]) -> list[str]:
    """The footnote that says what synth is, when synth's rows are in a table."""
    return [SYNTH_NOTE] if SYNTH in set(models) else []

REF_ORDER: tuple[str, ...] = ("none", "initial4", "best4")
REF_LABELS: dict[str, str] = {"none": "No reference", "initial4": "Initial4", "best4": "Best4"}

# Preferred experiment per table: when runs of that experiment are among the candidates,
# only they are used (so a source sweep and an ablation sweep given together do not mix).
TABLE_EXPERIMENTS: dict[str, str] = {
    "table1": "table1_source",
    "table2": "table2_ablation",
    "table3": "table3_transfer",
}


def ordered(values: Iterable[str], preferred: Iterable[str]) -> list[str]:
    """``values`` (deduplicated): those in ``preferred`` first in that order, then the rest sorted."""
    present = {str(v) for v in values}
    head = [p for p in preferred if p in present]
    return head + sorted(present - set(head))


def task_order(tasks: Iterable[str]) -> list[str]:
    """Source tasks in paper order, then targets in paper order, then others alphabetically."""
    return ordered(tasks, SOURCE_TASKS + TARGET_TASKS)


def source_first(tasks: Iterable[str]) -> list[str]:
    """Source tasks in paper order, then every other task alphabetically (Table I, Fig. 3)."""
    return ordered(tasks, SOURCE_TASKS)


def default_role(task: str) -> str:
    """``task_role`` of a run whose run.json lacks it: "source" where clo's task registry says so,
    "target" for every other task (targets, excluded and unknown tasks)."""
    return "source" if task in source_tasks() else "target"
