"""CI: does pyproject's requires-python match what installs?

usage: python .ci/python_range.py WHEEL DEPS_REPORT  (the report of ``pip install --dry-run
--ignore-installed --report DEPS_REPORT WHEEL`` on this interpreter)

The wheel carries requires-python. For every minor version it admits, each dependency that this
interpreter gets as a wheel has a wheel for that version too; for the versions just outside it, one
does not (numpy 1.26.4 has none for 3.13, pandas 3.0.6 none for 3.10), so the range is not narrower
than it need be. Sdist-only dependencies are built from source on every version, as here: they are
listed, not checked.
"""
import json
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

from packaging.specifiers import SpecifierSet  # matplotlib brings it


def dry_run(python_version: str, target: str, packages: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--dry-run", "--ignore-installed",
                           "--no-deps", "--only-binary=:all:", "--python-version", python_version,
                           "--target", target, *packages], capture_output=True, text=True)


def wheel_requires_python(wheel: str) -> str:
    with zipfile.ZipFile(wheel) as z:
        meta = z.read(next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))).decode()
    return next((line.split(":", 1)[1].strip() for line in meta.splitlines() if line.startswith("Requires-Python:")), "")


def main(wheel: str, report: str) -> int:
    spec = SpecifierSet(tomllib.loads(Path("pyproject.toml").read_text())["project"]["requires-python"])
    if SpecifierSet(wheel_requires_python(wheel)) != spec:
        return print(f"{wheel} says Requires-Python {wheel_requires_python(wheel)!r}, pyproject {spec}") or 1
    deps = [d for d in json.loads(Path(report).read_text())["install"] if d["metadata"]["name"] != "clo"]
    binary = [d for d in deps if d["download_info"]["url"].endswith(".whl")]
    pins = [f"{d['metadata']['name']}=={d['metadata']['version']}" for d in binary]
    print(f"requires-python {spec}; sdist-only dependencies:",
          ", ".join(d["metadata"]["name"] for d in deps if d not in binary) or "none")
    inside = [v for v in (f"3.{m}" for m in range(8, 16)) if spec.contains(f"{v}.0")]
    if not inside:
        return print(f"requires-python {spec} admits no Python 3.8-3.15") or 1
    edges = [f"3.{int(inside[0][2:]) - 1}", f"3.{int(inside[-1][2:]) + 1}"]
    failed = []
    with tempfile.TemporaryDirectory() as tmp:
        for v in inside + edges:
            r = dry_run(v, f"{tmp}/{v}", [wheel, *pins])
            missing = [line for line in r.stderr.splitlines() if "No matching distribution" in line]
            ok = (r.returncode == 0) == (v in inside)
            said = "installs" if r.returncode == 0 else f"does not install ({'; '.join(missing) or r.stderr[-500:]})"
            print(f"Python {v} ({'inside' if v in inside else 'outside'} the range): {said}"
                  + ("" if ok else ": FAILED"))
            if not ok:
                failed.append(v)
    if failed:
        print(f"requires-python {spec} does not match what installs on Python {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
