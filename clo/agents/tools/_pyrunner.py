"""Sandboxed side of the agent's ``run_python`` tool (run by path inside the sandbox).

    python -B -s -P _pyrunner.py --workspace DIR --limits JSON   < code

Applies the resource limits to itself first, makes the workspace the working directory, refuses
imports of the simulator stack (the tool is for inspecting demos and feedback files, not for
simulating: a guard, not a security boundary; the sandbox is), then runs the code read from stdin
as ``__main__``. Output goes to the stdout/stderr the parent gave (files, size-capped by
RLIMIT_FSIZE). Exit status 1 with a traceback if the code raised.
"""
import json
import os
import sys

BLOCKED = ("mujoco", "robosuite", "robocasa", "mink", "dm_control", "clo", "litellm", "openai")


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


class _Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"run_python: importing {name!r} is not allowed here (no simulator, no "
                              "network); inspect the demos with numpy/h5py instead")
        return None


def main(argv):
    args = dict(zip(argv[1::2], argv[2::2]))
    apply_rlimits(json.loads(args.get("--limits", "{}")))
    code = sys.stdin.read()
    os.chdir(args["--workspace"])
    sys.path.insert(0, os.getcwd())
    sys.meta_path.insert(0, _Blocker())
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
