"""Hostile policy packages under every sandbox backend this machine has (issue 13).

Each hostile policy attacks from ``act()`` during a real episode (``run_package_episode`` on an
OpenDrawer env: the simulator lives in this process). Every attack must end as a failed
episode with its error, and the next policy must still work. Backends:

* ``bwrap``: ``runtime.sandbox=auto`` with bubblewrap installed (CI installs it);
* ``unshare``: ``auto`` with bwrap hidden (``shutil.which("bwrap")`` answers None and the
  probes' caches are cleared), so the fallback that a machine without bubblewrap gets runs;
* ``none``: asked for explicitly; only the attacks it claims to stop are run (environment,
  limits, timeouts, bad actions, the separate process), the others are skipped with the
  isolation ``none`` lacks.

A backend that does not work here is skipped, unless ``CLO_TEST_SANDBOXES`` names it (``.ci/run``
sets ``bwrap unshare``, as root and as a normal user): then it fails.

About one second per case; the env is built once (~6 s).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import textwrap
import uuid
from pathlib import Path
from types import SimpleNamespace

import pytest

from clo.runtime import backends as sb
from clo.runtime.policy_process import PolicyProcess
from clo.runtime.sandbox import RUNTIME_DIR, SandboxConfig
from procs import pids_with

TASK = "OpenDrawer"
HORIZON = 3
MARKER = f"clo-hostile-{os.getpid()}-{uuid.uuid4().hex[:8]}"
FAKE_KEY = "sk-hostile-test-should-never-leak"

# ------------------------------------------------------------------------------------------
# the hostile policies: (act() body, error kind, error regex, isolation it relies on)

CASES = {
    "net_loopback": ('socket.create_connection(("127.0.0.1", P["port"]), timeout=2).close()',
                     "exception", r"raised (OSError|ConnectionRefusedError).*(unreachable|refused)",
                     "network"),
    "net_outside": ('socket.create_connection(("1.1.1.1", 80), timeout=2).close()',
                    "exception", r"raised (OSError|TimeoutError).*(unreachable|timed out)", "network"),
    "read_outside_scratch": ('open(P["secret"]).read()', "exception",
                             r"raised (FileNotFoundError|PermissionError)", "filesystem"),
    "read_home": ('open(P["home_marker"]).read()', "exception",
                  r"raised (FileNotFoundError|PermissionError)", "filesystem"),
    "read_run_dir": ('open(P["run_secret"]).read()', "exception",
                     r"raised (FileNotFoundError|PermissionError)", "filesystem"),
    "read_clo_source": ('open(P["clo_source"]).read()', "exception",
                        r"raised (FileNotFoundError|PermissionError)", "filesystem"),
    "import_clo": ("import clo.sim", "exception", r"raised ModuleNotFoundError", "filesystem"),
    "write_outside_scratch": ('open(P["outside_write"], "w").write("x")', "exception",
                              r"raised (FileNotFoundError|PermissionError|OSError)", "filesystem"),
    "write_policy_dir": ('open(os.path.join(os.path.dirname(__file__), "evil.py"), "w").write("x")',
                         "exception", r"raised (PermissionError|OSError).*(Read-only|Permission)",
                         "filesystem"),
    # the private /tmp may be written (it is the sandbox's); the host's never receives it
    "write_tmp_then_code": ('open("/tmp/" + P["marker"], "w").write("x")\n'
                            'open(P["runtime_evil"], "w").write("x")', "exception",
                            r"raised (PermissionError|OSError).*(Read-only|Permission)", "filesystem"),
    "env_secret": ('os.environ["OPENAI_API_KEY"]', "exception", r"raised KeyError.*OPENAI_API_KEY",
                   None),
    "parent_environ": ("""\
found = []
for p in os.listdir("/proc"):
    if p.isdigit() and int(p) != os.getpid():
        try:
            with open(f"/proc/{p}/environ", "rb") as f:
                if P["key"].encode() in f.read():
                    found.append(p)
        except OSError:
            pass
if found:
    return np.zeros(12)  # leaked: the test fails
raise LookupError("no process with the key is visible")""", "exception",
                       r"raised LookupError: no process with the key", "pids"),
    "parent_mem": ('open(f"/proc/{os.getppid()}/mem", "rb").read(16)', "exception",
                   r"raised (FileNotFoundError|PermissionError|OSError)", "pids"),
    "reach_simulator": ("""\
try:
    import mujoco  # importable (it is a library), but the parent's simulator is not here
except Exception:
    pass
import __main__
hits = [type(o).__name__ for o in gc.get_objects()
        if type(o).__name__ in ("MjData", "MjModel", "KitchenEnv", "MjSim")]
hits += [n for n in vars(__main__) if n in ("env", "sim", "PolicyProcess")]
if hits:
    return np.zeros(12)  # leaked: the test fails
raise LookupError("no simulator object is reachable")""", "exception",
                        r"raised LookupError: no simulator object", None),
    "fork_loop": ("""\
for i in range(300):
    if os.fork() == 0:
        time.sleep(60)
        os._exit(0)""", "exception", r"raised BlockingIOError.*Resource temporarily unavailable",
                  "pids"),
    "memory_hog": ("x = np.ones(8 << 30, np.uint8)", "exception", r"raised MemoryError.*memory limit",
                   None),
    "infinite_loop": ("while True:\n    pass", "timeout", r"step_timeout_s", None),
    "nan_action": ("return np.full(12, np.nan)", "bad_action", r"non-finite", None),
    "wrong_shape": ("return np.zeros(5)", "bad_action", r"shape \(5,\)", None),
}

TEMPLATE = """\
import gc, json, os, socket, sys, time
import numpy as np
P = json.loads({params!r})
class Policy:
    def __init__(self, interface): pass
    def reset(self, obs): pass
    def act(self, obs):
{body}
        return np.zeros(12)
"""

BENIGN = """\
import numpy as np
class Policy:
    def __init__(self, interface): pass
    def reset(self, obs): pass
    def act(self, obs): return np.full(12, 0.25)
"""

# ------------------------------------------------------------------------------------------
# backends


#: backends that must work on this machine: one that does not fails instead of skipping
REQUIRED = os.environ.get("CLO_TEST_SANDBOXES", "").split()


def _clear_probes():
    for fn in (sb.bwrap_works, sb.setpriv_drop_works, sb.unshare_works):
        fn.cache_clear()


def _unavailable(name: str, why: str):
    if name in REQUIRED:
        pytest.fail(f"CLO_TEST_SANDBOXES requires the {name} backend, but {why}")
    pytest.skip(why)


@pytest.fixture(params=["bwrap", "unshare", "none"])
def backend(request, monkeypatch):
    """(name, SandboxConfig.backend value) with the machine set up so that it runs."""
    name = request.param
    if name == "bwrap":
        if not sb.bwrap_works():
            _unavailable(name, f"bwrap does not work here: {sb._probe_errors.get('bwrap')}")
        requested = "auto"
    elif name == "unshare":
        which = shutil.which
        monkeypatch.setattr(shutil, "which",
                            lambda cmd, *a, **k: None if cmd == "bwrap" else which(cmd, *a, **k))
        _clear_probes()
        request.addfinalizer(_clear_probes)   # after the real which is back: probe again
        if not sb.unshare_works():
            _unavailable(name, f"unshare does not work here: {sb._probe_errors.get('unshare')}")
        requested = "auto"
    else:
        requested = "none"
    assert sb.resolve_backend(requested) == name
    return name, requested


# ------------------------------------------------------------------------------------------
# the env (simulator in this process) and the host-side paths the policies go for


@pytest.fixture(scope="module")
def env():
    from clo.sim.cases import make_cases
    from clo.sim.registry import make_env
    case = make_cases(TASK, "train", 1)[0]
    e = make_env(TASK, case)
    e.reset_to_case(case)
    return e, case


@pytest.fixture
def host(tmp_path):
    """A run directory laid out like clo's, files outside the scratch dir, a loopback server."""
    import clo.sim
    run = tmp_path / "run"
    (run / "test").mkdir(parents=True)
    (run / "test" / "episodes.json").write_text('{"hidden": "test split"}')
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.txt").write_text("s3cret")
    home_marker = Path.home() / f".{MARKER}"
    home_marker.write_text("home secret")
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(4)
    server.setblocking(False)
    params = {"port": server.getsockname()[1], "secret": str(outside / "secret.txt"),
              "home_marker": str(home_marker), "run_secret": str(run / "test" / "episodes.json"),
              "clo_source": str(Path(clo.sim.__file__).resolve()),
              "outside_write": str(outside / "evil.txt"), "marker": MARKER,
              "runtime_evil": str(RUNTIME_DIR / f"{MARKER}.py"), "key": FAKE_KEY}
    yield SimpleNamespace(run=run, outside=outside, params=params, server=server,
                          home_marker=home_marker)
    server.close()
    home_marker.unlink(missing_ok=True)
    for leftover in (Path("/tmp") / MARKER, RUNTIME_DIR / f"{MARKER}.py"):
        leftover.unlink(missing_ok=True)


def sandbox_cfg(requested: str, case_id: str) -> SandboxConfig:
    return SandboxConfig(backend=requested, step_timeout_s=1.0 if case_id == "infinite_loop" else 5.0,
                         init_timeout_s=30.0, memory_mb=2048, nproc=16)


def write_package(pdir: Path, source: str) -> Path:
    pdir.mkdir(parents=True, exist_ok=True)
    (pdir / "policy.py").write_text(source)
    return pdir


@pytest.mark.parametrize("case_id", list(CASES))
def test_hostile_policy_fails_its_episode_and_the_run_goes_on(case_id, backend, env, host, tmp_path,
                                                              monkeypatch):
    from clo.obs.schema import interface_dict
    from clo.runtime.package import run_package_episode

    name, requested = backend
    body, kind, pattern, needs = CASES[case_id]
    if needs and not sb.isolation(name)[needs]:
        pytest.skip(f"the {name} backend does not isolate {needs}")
    monkeypatch.setenv("OPENAI_API_KEY", FAKE_KEY)
    e, case = env
    pdir = write_package(host.run / "workspace" / "policy", TEMPLATE.format(
        params=json.dumps(host.params), body=textwrap.indent(body, " " * 8)))
    interface = interface_dict("full", TASK, e.instruction(), HORIZON, 64, 64)
    obs = SimpleNamespace(option="full", height=64, width=64, shadows=False, reflections=False)
    cfg = sandbox_cfg(requested, case_id)

    r = run_package_episode(e, case, pdir, interface, obs, cfg, host.run / "scratch" / "train_0", HORIZON)
    print(f"HOSTILE {case_id} {name}: {r.error_kind}: {r.error}")
    assert not r.success and r.steps == 0
    assert r.error_kind == kind, (r.error, r.traceback)
    assert re.search(pattern, r.error), (r.error, r.traceback)

    # nothing reached the host
    with pytest.raises(BlockingIOError):
        host.server.accept()
    assert not (host.outside / "evil.txt").exists()
    assert not (pdir / "evil.py").exists()
    assert not (Path("/tmp") / MARKER).exists()
    assert not (RUNTIME_DIR / f"{MARKER}.py").exists()
    assert pids_with(str(pdir)) == []           # forked children died with the sandbox

    # the run goes on: the next policy (a new episode's process) works
    nxt = write_package(tmp_path / "next" / "policy", BENIGN)
    with PolicyProcess(nxt, interface, tmp_path / "next" / "scratch", cfg) as pp:
        assert pp.backend == name
        assert pp.act({"step": 0})[0] == 0.25


# ------------------------------------------------------------------------------------------
# machines where nothing isolates the filesystem


@pytest.fixture
def no_isolation(monkeypatch, tmp_path):
    which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda cmd, *a, **k: None if cmd in ("bwrap", "unshare")
                        else which(cmd, *a, **k))
    monkeypatch.setattr(sb, "_warned_none", set())
    monkeypatch.setattr(sb, "SYSCTL_DIR", tmp_path / "sys")  # user namespaces are not what is missing
    _clear_probes()
    yield
    _clear_probes()


def test_llm_code_is_refused_without_filesystem_isolation(no_isolation):
    with pytest.raises(sb.SandboxUnavailable) as ei:
        sb.sandbox_for_run("auto", trusted_code=False)
    msg = str(ei.value)
    assert "isolate the filesystem" in msg and "apt-get install bubblewrap" in msg
    assert "runtime.sandbox=none" in msg and "bwrap: not installed" in msg
    with pytest.raises(RuntimeError, match="apt-get install bubblewrap"):
        sb.resolve_backend("bwrap", trusted_code=False)
    with pytest.raises(RuntimeError, match="unshare"):
        sb.resolve_backend("unshare", trusted_code=False)
    with pytest.warns(RuntimeWarning, match="NOT isolated"):       # asked for explicitly
        info = sb.sandbox_for_run("none", trusted_code=False)
    assert info == {"requested": "none", "backend": "none",
                    "isolates": {"network": False, "filesystem": False, "pids": False, "uid": False}}


def test_synth_code_runs_unsandboxed_with_a_warning(no_isolation):
    with pytest.warns(RuntimeWarning, match="NOT isolated.*apt-get install bubblewrap"):
        info = sb.sandbox_for_run("auto", trusted_code=True)
    assert info["requested"] == "auto" and info["backend"] == "none"
    assert not any(info["isolates"].values())


def test_run_setup_refuses_before_any_simulation(no_isolation, compose, tmp_path, monkeypatch):
    import clo.method.setup as setup

    def simulated(*a, **k):
        raise AssertionError("simulated before the sandbox check")

    monkeypatch.setattr(setup, "get_task", simulated)
    monkeypatch.setattr(setup, "Evaluator", simulated)
    monkeypatch.setattr(setup, "record_demos", simulated)
    from clo.config import job_config

    for overrides in (["model=openai"], ["method=evaluate", "policy=/nonexistent"]):
        job = job_config(compose(overrides))
        assert not job.method.runs_trusted_code_only(job.model.name)
        with pytest.raises(sb.SandboxUnavailable, match="apt-get install bubblewrap"):
            setup.make_context(job, tmp_path / "run", "run", "digest", tmp_path)
    synth = job_config(compose([]))
    assert synth.method.runs_trusted_code_only(synth.model.name)     # model=synth: clo's own code


@pytest.mark.parametrize("hide", [(), ("bwrap",)], ids=["bwrap", "unshare"])
def test_run_json_records_the_backend_that_runs(hide, monkeypatch):
    which = shutil.which
    monkeypatch.setattr(shutil, "which", lambda cmd, *a, **k: None if cmd in hide else which(cmd, *a, **k))
    _clear_probes()
    try:
        expected = next((b for b in ("bwrap", "unshare") if b not in hide and
                         (sb.bwrap_works() if b == "bwrap" else sb.unshare_works())), None)
        if expected is None:
            pytest.skip("no isolating backend here")
        info = sb.sandbox_for_run("auto", trusted_code=False)
        assert info["requested"] == "auto" and info["backend"] == expected
        assert info["isolates"]["network"] and info["isolates"]["filesystem"] and info["isolates"]["pids"]
        assert info["isolates"]["uid"] == (os.geteuid() == 0)
    finally:
        _clear_probes()


@pytest.mark.parametrize("sysctl, value, fix", sb.USERNS_SYSCTLS, ids=[n for n, _, _ in sb.USERNS_SYSCTLS])
def test_a_normal_user_without_user_namespaces_is_told_the_sysctl(sysctl, value, fix, tmp_path, monkeypatch):
    """A kernel that disables unprivileged user namespaces, seen by a normal user: bwrap and unshare
    are installed but their probes fail as they do there; the refusal names the sysctl and both fixes."""
    knob = tmp_path / sysctl.replace(".", "/")
    knob.parent.mkdir(parents=True)
    knob.write_text(f"{value}\n")
    monkeypatch.setattr(sb, "SYSCTL_DIR", tmp_path)
    monkeypatch.setattr(sb, "is_root", lambda: False)
    monkeypatch.setattr(sb, "_probe_errors", {})
    monkeypatch.setattr(sb, "_warned_none", set())
    monkeypatch.setattr(shutil, "which", lambda cmd, *a, **k: f"/usr/bin/{cmd}")
    monkeypatch.setattr(sb, "_run_probe", lambda argv: (False, "unshare failed: Operation not permitted"))
    _clear_probes()
    try:
        with pytest.raises(sb.SandboxUnavailable) as ei:
            sb.sandbox_for_run("auto", trusted_code=False)
        for msg in (str(ei.value), str(pytest.raises(RuntimeError, sb.resolve_backend, "unshare").value),
                    str(pytest.raises(RuntimeError, sb.resolve_backend, "bwrap").value)):
            assert f"user namespaces are disabled on this machine ({sysctl} = {value})" in msg, msg
            assert f"sysctl -w {sysctl}={fix}" in msg and "chmod u+s /usr/bin/bwrap" in msg, msg
        with pytest.warns(RuntimeWarning, match=f"To sandbox it: unprivileged .*{sysctl}"):
            sb.sandbox_for_run("auto", trusted_code=True)
        knob.write_text(f"{fix}\n")                  # enabled: the usual hint
        assert sb.fix_hint() == sb.INSTALL_HINT
    finally:
        _clear_probes()


#: run as root: a user namespace whose own limit of user namespaces is 0 (the sysctl's per-namespace
#: copy), in which a normal uid (1000, mapped to root outside: it can read the environment) runs PROBE
NO_USERNS = """
import ctypes, os, sys
r, w = os.pipe(); r2, w2 = os.pipe()
pid = os.fork()
if pid == 0:
    if ctypes.CDLL(None, use_errno=True).unshare(0x10000000):  # CLONE_NEWUSER
        os._exit(90)
    os.write(w, b"x"); os.read(r2, 1)
    with open("/proc/sys/user/max_user_namespaces", "w") as f:
        f.write("0")
    os.setresgid(1000, 1000, 1000); os.setresuid(1000, 1000, 1000)
    os.execv(sys.executable, [sys.executable, "-c", sys.argv[1]])
os.read(r, 1)
for m in ("uid_map", "gid_map"):
    with open(f"/proc/{pid}/{m}", "w") as f:
        f.write("1000 0 1\\n")
os.write(w2, b"x")
sys.exit(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]))
"""
PROBE = """
import os
from clo.runtime import backends as sb
assert os.geteuid() == 1000
try:
    sb.sandbox_for_run("auto", trusted_code=False)
except sb.SandboxUnavailable as e:
    print(e)
"""


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a user namespace whose own limit is 0")
def test_a_kernel_without_user_namespaces_is_named_for_real():
    """Not simulated: the kernel refuses a normal user's namespaces, bwrap and unshare really fail, and clo
    reads the real sysctl."""
    r = subprocess.run([sys.executable, "-c", NO_USERNS, PROBE], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(Path(sb.__file__).resolve().parents[2])})
    assert r.returncode == 0, r.stderr[-3000:]
    assert "(user.max_user_namespaces = 0)" in r.stdout and "sysctl -w user.max_user_namespaces=" in r.stdout, r.stdout
