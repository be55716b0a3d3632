"""``python -m multirun_analysis.pack SWEEP OUT.tar.gz``: what rebuilds a sweep's tables, to share.

Packed, below the sweep's own name: of every run directory (one holding run.json) run.json,
results.parquet, config.json, ``llm/calls.jsonl`` (the usage table names the model that answered),
``.hydra/``, ``selected/`` (the frozen package) and ``llm/cache/``
(the responses ``model.replay=true`` serves); every archive (``initial4/``, ``best4/`` with a
manifest.json) whole; the ``.hydra/`` of job directories whose run never started (the analysis
lists them as not counted); the sweep's multirun.yaml. Left out: the episode journals
(``episodes/``), workspaces, demos, scratch, generations and videos. Unpacked
(``tar xzf OUT.tar.gz -C DIR``), ``python -m multirun_analysis NAME`` run in DIR writes the same
tables as it does beside the original sweep (the tables name run directories as they are found,
so give the sweep by the same relative path in both places). The archive is reproducible: sorted
members, no owners, a gzip header without a date or file name.
"""
from __future__ import annotations

import argparse
import gzip
import os
import sys
import tarfile
from collections.abc import Sequence
from pathlib import Path

from clo.archive import KINDS

from .load import HYDRA_DIR, RESULTS, RUN_JSON

RUN_FILES = (RUN_JSON, RESULTS, "config.json", "llm/calls.jsonl")  # calls: the usage table's served model
RUN_DIRS = (HYDRA_DIR, "selected", "llm/cache")
SWEEP_FILES = ("multirun.yaml",)


def _tree(folder: Path) -> list[Path]:
    """Every file and link below ``folder`` (links are packed as links, not followed)."""
    if not folder.is_dir() or folder.is_symlink():
        return []
    out = []
    for root, dirnames, files in os.walk(folder):
        here = Path(root)
        out += [here / f for f in files]
        out += [here / d for d in dirnames if (here / d).is_symlink()]
    return out


def packed_files(sweep: Path) -> list[Path]:
    """The files :func:`pack` puts in the archive, sorted."""
    out = [sweep / f for f in SWEEP_FILES if (sweep / f).is_file()]
    for root, dirnames, files in os.walk(sweep):
        here = Path(root)
        if RUN_JSON in files:
            out += [here / f for f in RUN_FILES if (here / f).is_file()]
            for sub in RUN_DIRS:
                out += _tree(here / sub)
            dirnames[:] = []
        elif here.name in KINDS and "manifest.json" in files:
            out += _tree(here)
            dirnames[:] = []
        else:
            if HYDRA_DIR in dirnames:
                out += _tree(here / HYDRA_DIR)
            dirnames[:] = [d for d in dirnames if not d.startswith(".")]
    return sorted(set(out))


def _anonymous(info: tarfile.TarInfo) -> tarfile.TarInfo:
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    return info


def pack(sweep: Path, out: Path) -> list[Path]:
    """Write ``out`` (a .tar.gz) from ``sweep``; returns the files packed. Raises ValueError when
    ``sweep`` holds no run directory."""
    sweep, out = Path(sweep), Path(out)
    if not sweep.is_dir():
        raise ValueError(f"{sweep} is not a directory: give the sweep directory (hydra.sweep.dir) to pack")
    files = packed_files(sweep)
    if not any(f.name == RUN_JSON for f in files):
        raise ValueError(f"no run directories (run.json) below {sweep}: nothing to pack")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "wb") as raw, gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) as gz, \
            tarfile.open(fileobj=gz, mode="w", format=tarfile.PAX_FORMAT) as tar:
        for path in files:
            tar.add(path, arcname=str(Path(sweep.resolve().name) / path.relative_to(sweep)), recursive=False,
                    filter=_anonymous)
    os.replace(tmp, out)
    return files


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m multirun_analysis.pack",
                                description="Pack what rebuilds a sweep's tables (run.json, results.parquet, "
                                            "configs, selected packages, archives, LLM response caches; no "
                                            "episode journals) into one .tar.gz to share.")
    p.add_argument("sweep", metavar="SWEEP", help="sweep (or run) directory")
    p.add_argument("out", metavar="OUT.tar.gz", help="archive to write")
    args = p.parse_args(argv)
    try:
        files = pack(Path(args.sweep), Path(args.out))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    name = Path(args.sweep).resolve().name
    size = sum(f.lstat().st_size for f in files)
    print(f"packed {len(files)} files ({size / 1e6:.1f} MB before compression) into {args.out}; "
          f"elsewhere: tar xzf {args.out} -C DIR && cd DIR && python -m multirun_analysis {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
