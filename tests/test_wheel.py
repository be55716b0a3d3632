"""An installed clo (a built wheel, not the source tree) has its configs and prompt templates and runs
from any directory."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TINY_RUN = ["split.train=1", "split.val=1", "split.test=1", "budget.generations=1", "runtime.progress=false"]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                           "-w", str(out), str(REPO)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    (whl,) = out.glob("clo-*.whl")
    return whl


def test_the_wheel_ships_every_config_and_prompt(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for src in [*(REPO / "conf").rglob("*.yaml"), *(REPO / "clo" / "agents").rglob("*.md")]:
        rel = src.relative_to(REPO)
        packaged = "clo/" + str(rel) if rel.parts[0] == "conf" else str(rel)
        assert packaged in names, f"{packaged} is missing from {wheel.name}"


def test_no_hint_installs_the_unrelated_clo_from_the_public_index():
    """The public index's `clo` is another project: `pip install 'clo[bc]'` in a fresh environment installs
    it. Every hint installs clo's extras from its checkout instead (`pip install -e '.[bc]'`)."""
    hint = re.compile(r"""pip install[^\n]*?\bclo\[|['"`]clo\[""")
    files = [REPO / "README.md", *(f for d in ("clo", "conf", "multirun_analysis", "docs", "benchmarks", "tools")
                                   for f in (REPO / d).rglob("*") if f.suffix in (".py", ".md", ".yaml", ".tmpl", ".html"))]
    found = [f"{f.relative_to(REPO)}:{n}" for f in files
             for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1) if hint.search(line)]
    assert found == [], f"say pip install -e '.[EXTRA]' instead: {found}"


def _clo(env: dict, cwd: Path, *args: str, timeout: int = 900) -> subprocess.CompletedProcess:
    return subprocess.run([env["CLO_PYTHON"], "-m", "clo", *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_the_unpacked_wheel_composes_outside_the_checkout(wheel, tmp_path):
    """The wheel's own files (on top of this environment's dependencies) find their configs."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    env = {**os.environ, "PYTHONPATH": str(site), "CLO_PYTHON": sys.executable}
    where = _clo(env, tmp_path, "--info", "config")
    assert str(site / "clo" / "conf") in where.stdout, where.stdout[-2000:] + where.stderr[-2000:]
    job = _clo(env, tmp_path, "--cfg", "job", "task=turn_on_microwave", "obs=rgb_only")
    assert job.returncode == 0, job.stderr[-3000:]
    assert "name: TurnOnMicrowave" in job.stdout and "option: rgb_only" in job.stdout


@pytest.mark.slow
def test_a_wheel_in_a_fresh_venv_runs_a_tiny_job(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = str(env_dir / "bin" / "python")
    done = subprocess.run([python, "-m", "pip", "install", "-q", str(wheel)], capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0, done.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env.update(CLO_PYTHON=python, PATH=f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    assert subprocess.run(["clo", "--help"], cwd=outside, env=env, capture_output=True,
                          text=True).returncode == 0
    job = _clo(env, outside, "--cfg", "job")
    assert job.returncode == 0 and "name: OpenDrawer" in job.stdout, job.stderr[-3000:]
    run = _clo(env, outside, *TINY_RUN, f"hydra.run.dir={outside / 'run'}")
    assert run.returncode == 0, run.stderr[-3000:]
    info = json.loads((outside / "run" / "run.json").read_text())
    assert info["status"] == "done" and info["test_episodes"] == 1
