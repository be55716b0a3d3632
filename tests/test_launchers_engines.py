"""The cluster launchers against real engines (slow): a 2-job sweep through `hydra/launcher=slurm` on
a single-node Slurm started by tools/slurm_local.sh, and through `hydra/launcher=ray` against a Ray
cluster started with `ray start --head`. Each engine is stopped afterwards, also when the test fails.

.ci/slow installs what these need (Debian's slurm-wlm and munge; a second venv .venv-ray with the
ray extra, which pins cloudpickle 2); elsewhere they skip, saying what is missing."""
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from procs import pids_with
from test_launchers import HAS_RAY, two_job_sweep

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
SLURM_LOCAL = ROOT / "tools" / "slurm_local.sh"
SLURM_TOOLS = ("munged", "mungekey", "slurmctld", "slurmd", "sinfo", "sbatch", "squeue", "scancel")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def engine_env(**extra) -> dict:
    """The environment for the engines and their jobs: this checkout's clo, EGL rendering."""
    return dict(os.environ, PYTHONPATH=str(ROOT), MUJOCO_GL="egl", **extra)


@pytest.fixture
def slurm():
    """A single-node Slurm (tools/slurm_local.sh) in its own directory; yields the sweep's environment
    (SLURM_CONF names the cluster). Teardown stops its daemons and checks that none is left."""
    missing = [tool for tool in SLURM_TOOLS if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"Slurm is not installed ({', '.join(missing)} missing): apt-get install slurm-wlm munge")
    if os.geteuid() != 0:
        pytest.skip("the local Slurm runs its daemons and jobs as root (SlurmUser=root); run as root")
    state = Path(tempfile.mkdtemp(prefix="clo-slurm-"))  # not under tmp_path: munged needs a searchable directory
    env = engine_env(SLURMCTLD_PORT=str(free_port()), SLURMD_PORT=str(free_port()))
    try:
        subprocess.run([str(SLURM_LOCAL), "start", str(state)], env=env, check=True, timeout=120)
        yield dict(env, SLURM_CONF=str(state / "slurm.conf"))
    finally:
        subprocess.run([str(SLURM_LOCAL), "stop", str(state)], env=env, timeout=120)
        left = pids_with(str(state))
        shutil.rmtree(state, ignore_errors=True)
        assert not left, f"Slurm daemons left running: {left}"


def test_slurm_sweep(tmp_path, slurm):
    two_job_sweep(tmp_path, ["hydra/launcher=slurm", "hydra.launcher.cpus_per_task=1", "hydra.launcher.mem_gb=1",
                             "hydra.launcher.timeout_min=10"], env=slurm)


def ray_python() -> Path | None:
    """A Python with the ray extra: this one, else CLO_RAY_PYTHON, else this checkout's .venv-ray."""
    if HAS_RAY:
        return Path(sys.executable)
    python = Path(os.environ.get("CLO_RAY_PYTHON", ROOT / ".venv-ray" / "bin" / "python"))
    return python if python.exists() else None


def wait_ray(ray: Path, address: str, head: subprocess.Popen, env: dict) -> None:
    """Wait (at most 120 s) until the cluster at ``address`` answers `ray status`."""
    deadline, said = time.monotonic() + 120, ""
    while time.monotonic() < deadline:
        assert head.poll() is None, f"ray start --head exited with status {head.returncode}"
        status = subprocess.run([str(ray), "status", f"--address={address}"], env=env, capture_output=True,
                                text=True, timeout=60)
        if status.returncode == 0:
            return
        said = status.stderr[-1500:]
        time.sleep(1)
    pytest.fail(f"the Ray cluster at {address} did not answer `ray status` within 120 s:\n{said}")


@pytest.fixture
def ray_cluster():
    """`ray start --head --num-cpus=2 --block` in its own session and temporary directory; yields
    (python, address, the clients' environment: its token). Teardown ends the head (which stops what it started) and checks no Ray
    process of this cluster is left. Not `ray stop`: that would end every Ray on the machine."""
    python = ray_python()
    if python is None:
        pytest.skip("no Python with the ray extra: python -m venv .venv-ray && .venv-ray/bin/pip install -e '.[ray]' "
                    "(as .ci/slow does), or set CLO_RAY_PYTHON")
    ray = python.parent / "ray"
    temp = Path(tempfile.mkdtemp(prefix="clo-ray-"))  # short: Ray's socket paths live under it
    address = f"127.0.0.1:{free_port()}"
    # its own token, so neither ~/.ray/auth_token nor its absence changes how clients authenticate
    env = engine_env(RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(32))
    cmd = [str(ray), "start", "--head", "--block", "--num-cpus=2", "--include-dashboard=false",
           f"--port={address.rsplit(':', 1)[1]}", f"--temp-dir={temp}", "--disable-usage-stats"]
    head = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, start_new_session=True)
    try:
        wait_ray(ray, address, head, env)
        yield python, address, env
    finally:
        stop_ray(head, temp)


def stop_ray(head: subprocess.Popen, temp: Path) -> None:
    head.send_signal(signal.SIGTERM)
    try:
        head.wait(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()
    deadline = time.monotonic() + 30
    while pids_with(str(temp)) and time.monotonic() < deadline:  # the raylet's workers end after it
        time.sleep(0.5)
    left = pids_with(str(temp))
    shutil.rmtree(temp, ignore_errors=True)
    assert not left, f"Ray processes left running: {left}"


def test_ray_sweep(tmp_path, ray_cluster):
    python, address, env = ray_cluster
    # hydra-ray-launcher 1.2.2 always sets init.object_store_memory, which ray.init refuses when
    # it joins a running cluster: a null keeps it unset
    two_job_sweep(tmp_path, ["hydra/launcher=ray", f"hydra.launcher.ray.init.address={address}",
                             "+hydra.launcher.ray.init.object_store_memory=null"], python=str(python), env=env)
