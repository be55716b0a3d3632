"""Sandboxed side of the agent's commands (run by path inside the sandbox).

    python -B -s -P _pyrunner.py --mode python|bash --workspace DIR --limits JSON   < code

Applies the resource limits to itself first and makes the workspace the working directory.
``python`` (the tool loop's ``run_python``): refuses imports of the simulator stack (the tool is
for inspecting demos and feedback files, not for simulating: a guard, not a security boundary;
the sandbox is), then runs the code read from stdin as ``__main__``; exit status 1 with a
traceback if it raised. ``bash`` (mini-swe-agent's commands): replaces itself with ``bash -c``
of the command read from stdin, the same import guard installed for every Python it starts
(``sandbox_site/sitecustomize.py`` first on PYTHONPATH). Output goes to the stdout/stderr the
parent gave (files, size-capped by RLIMIT_FSIZE).
"""
import json
import os
import sys

SITE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sandbox_site")


def apply_rlimits(limits):
    import resource
    for name, value in (limits or {}).items():
        res = getattr(resource, "RLIMIT_" + name, None)
        if value is None or res is None:
            continue
        soft, hard = (int(v) for v in value)
        cur_soft, cur_hard = resource.getrlimit(res)
        if cur_hard != resource.RLIM_INFINITY and hard > cur_hard:
            hard = cur_hard
        try:
            resource.setrlimit(res, (min(soft, hard), hard))
        except (ValueError, OSError) as exc:
            print(f"run_python: could not set RLIMIT_{name}: {exc}", file=sys.stderr)


def install_guard():
    """The import guard of ``sandbox_site/sitecustomize.py``, loaded by path into this process."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("_clo_import_guard", os.path.join(SITE, "sitecustomize.py"))
    spec.loader.exec_module(importlib.util.module_from_spec(spec))


def run_bash(command):
    """Become ``bash -c command`` (stdin: /dev/null), every Python it starts guarded."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (SITE, os.environ.get("PYTHONPATH")) if p))
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.execve("/bin/bash", ["bash", "-c", command], env)


def main(argv):
    args = dict(zip(argv[1::2], argv[2::2]))
    apply_rlimits(json.loads(args.get("--limits", "{}")))
    code = sys.stdin.read()
    os.chdir(args["--workspace"])
    if args.get("--mode") == "bash":
        run_bash(code)
    sys.path.insert(0, os.getcwd())
    install_guard()
    glb = {"__name__": "__main__", "__file__": "<run_python>"}
    try:
        exec(compile(code, "<run_python>", "exec"), glb)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        sys.stdout.flush()
        os._exit(code)
    except BaseException:
        import traceback
        etype, exc, tb = sys.exc_info()
        traceback.print_exception(etype, exc, tb.tb_next)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(1)
    sys.stdout.flush()
    sys.stderr.flush()


if __name__ == "__main__":
    main(sys.argv)
