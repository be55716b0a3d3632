"""CI: does pyproject's requires-python match what installs?

usage: python .ci/python_range.py WHEEL DEPS_REPORT  (the report of ``pip install --dry-run
--ignore-installed --report DEPS_REPORT WHEEL`` on this interpreter)

For every minor version that requires-python admits, each dependency that this interpreter gets
as a wheel must have a wheel for that version too (numpy 1.26.4 has none for 3.13, pandas 3.0.6
none for 3.10); the versions just outside the range must be refused by the wheel itself. Sdist-only
dependencies are built from source on every version, as here: they are listed, not checked.
"""
import json
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

from pip._vendor.packaging.specifiers import SpecifierSet


def dry_run(python_version: str, target: str, packages: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--dry-run", "--ignore-installed",
                           "--no-deps", "--only-binary=:all:", "--python-version", python_version,
                           "--target", target, *packages], capture_output=True, text=True)


def main(wheel: str, report: str) -> int:
    spec = SpecifierSet(tomllib.loads(Path("pyproject.toml").read_text())["project"]["requires-python"])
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
            r = dry_run(v, f"{tmp}/{v}", [wheel, *pins] if v in inside else [wheel])
            ok = r.returncode == 0 if v in inside else "Requires-Python" in r.stderr
            print(f"Python {v}: {'installs' if v in inside else 'refused'}: {'ok' if ok else 'FAILED'}")
            if not ok:
                print(r.stderr[-3000:])
                failed.append(v)
    if failed:
        print(f"requires-python {spec} does not match what installs on Python {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
