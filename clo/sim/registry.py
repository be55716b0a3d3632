"""Task registry: RoboCasa task name -> env class (imported lazily), horizon, role.

Each task's facts live once, in its config option ``conf/task/<option>.yaml`` (``_target_``: the
env class, ``name``, ``role``, ``horizon``); :data:`TASKS` is read from those files, so config
validation, the archive builder and the analysis can use it without a Hydra app or the simulator.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

from omegaconf import OmegaConf

from clo.config import CONF_DIR

ROLES = ("source", "target", "excluded")
#: The order the paper lists its tasks in: the four source tasks (Table I), the nine targets
#: (Table III), then the one it left out. :data:`TASKS` follows it; other tasks come after, by name.
PAPER_ORDER = (
    "TurnOffSinkFaucet", "OpenDrawer", "PickPlaceCounterToSink", "TurnOnMicrowave",
    "TurnOnSinkFaucet", "PickPlaceSinkToCounter", "CloseDrawer", "TurnOffMicrowave", "OpenMicrowave",
    "PickPlaceCounterToCabinet", "OpenCabinet", "TurnOnStove", "CoffeeSetupMug",
    "StartCoffeeMachine",
)


@dataclass(frozen=True)
class TaskInfo:
    name: str
    option: str       # the task= config option (conf/task/<option>.yaml)
    target: str       # the env class, "package.module.Class"
    horizon: int      # control steps at 20 Hz
    role: str         # source | target | excluded

    def env_class(self):
        module, cls = self.target.rsplit(".", 1)
        return getattr(importlib.import_module(module), cls)


def _read_task_options(task_dir) -> dict[str, TaskInfo]:
    infos = {}
    for path in sorted(task_dir.glob("*.yaml")):
        opt = OmegaConf.load(path)
        info = TaskInfo(name=opt.name, option=path.stem, target=opt["_target_"], horizon=int(opt.horizon),
                        role=opt.role)
        if info.role not in ROLES:
            raise ValueError(f"{path}: role={info.role!r}; choose one of {ROLES}")
        infos[info.name] = info
    order = [n for n in PAPER_ORDER if n in infos] + sorted(set(infos) - set(PAPER_ORDER))
    return {name: infos[name] for name in order}


TASKS: dict[str, TaskInfo] = _read_task_options(CONF_DIR / "task")


def get_task(name: str) -> TaskInfo:
    try:
        return TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}") from None


def make_env(name: str, case):
    return get_task(name).env_class()(case)


def config_name(name: str) -> str:
    """The ``task=`` option of a task: OpenDrawer -> open_drawer."""
    return get_task(name).option


def source_tasks() -> list[str]:
    return [t.name for t in TASKS.values() if t.role == "source"]
