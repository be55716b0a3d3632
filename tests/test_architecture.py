"""The shape of the house: no import cycles, a dependency-free boundary module, and the light parts
(config validation, observation schema, simulator names) never load the simulator."""
from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _import_graph():
    spec = importlib.util.spec_from_file_location("import_graph", ROOT / "tools" / "import_graph.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_no_import_cycles():
    graph = _import_graph()
    assert graph.cycles(graph.graph()) == []


def test_the_cycle_finder_finds_a_cycle():
    graph = _import_graph()
    assert graph.cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_boundary_module_imports_no_other_clo_module():
    assert _import_graph().graph()["clo.protocols"] == set()


@pytest.mark.parametrize("module", ["clo.sim.spec", "clo.obs.schema", "clo.job.validate", "clo.sim.registry"])
def test_light_modules_do_not_load_the_simulator(module):
    code = f"import sys, {module}; print(sorted(m for m in ('robosuite', 'mujoco') if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip() == "[]", f"importing {module} loads {done.stdout.strip()}"
