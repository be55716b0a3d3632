"""Task registry: RoboCasa task name -> env class (imported lazily), horizon, role."""
from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class TaskInfo:
    name: str
    target: str       # "module:Class"
    horizon: int
    role: str         # source | target | excluded

    def env_class(self):
        module, cls = self.target.split(":")
        return getattr(importlib.import_module(module), cls)


TASKS = {t.name: t for t in [
    TaskInfo("TurnOffSinkFaucet", "clo.sim.tasks.sink_tasks:TurnOffSinkFaucet", 300, "source"),
    TaskInfo("OpenDrawer", "clo.sim.tasks.open_drawer:OpenDrawer", 750, "source"),
    TaskInfo("PickPlaceCounterToSink", "clo.sim.tasks.sink_tasks:PickPlaceCounterToSink", 600, "source"),
    TaskInfo("TurnOnMicrowave", "clo.sim.tasks.microwave_tasks:TurnOnMicrowave", 450, "source"),
    TaskInfo("TurnOnSinkFaucet", "clo.sim.tasks.sink_tasks:TurnOnSinkFaucet", 600, "target"),
    TaskInfo("PickPlaceSinkToCounter", "clo.sim.tasks.sink_tasks:PickPlaceSinkToCounter", 900, "target"),
    TaskInfo("CloseDrawer", "clo.sim.tasks.cabinet_tasks:CloseDrawer", 450, "target"),
    TaskInfo("TurnOffMicrowave", "clo.sim.tasks.microwave_tasks:TurnOffMicrowave", 300, "target"),
    TaskInfo("OpenMicrowave", "clo.sim.tasks.microwave_tasks:OpenMicrowave", 600, "target"),
    TaskInfo("PickPlaceCounterToCabinet", "clo.sim.tasks.cabinet_tasks:PickPlaceCounterToCabinet", 750, "target"),
    TaskInfo("OpenCabinet", "clo.sim.tasks.cabinet_tasks:OpenCabinet", 1050, "target"),
    TaskInfo("TurnOnStove", "clo.sim.tasks.stove_coffee_tasks:TurnOnStove", 450, "target"),
    TaskInfo("CoffeeSetupMug", "clo.sim.tasks.stove_coffee_tasks:CoffeeSetupMug", 600, "target"),
    TaskInfo("StartCoffeeMachine", "clo.sim.tasks.stove_coffee_tasks:StartCoffeeMachine", 300, "excluded"),
]}


def get_task(name: str) -> TaskInfo:
    try:
        return TASKS[name]
    except KeyError:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}") from None


def make_env(name: str, case):
    return get_task(name).env_class()(case)


def config_name(name: str) -> str:
    """The ``task=`` option of a task: OpenDrawer -> open_drawer."""
    return "".join("_" + c.lower() if c.isupper() else c for c in name).lstrip("_")


def source_tasks() -> list[str]:
    return [t.name for t in TASKS.values() if t.role == "source"]
