"""Rollout videos of a run's Test episodes: list them, or record them for a run that has none.

``run_videos(run_dir)`` lists the videos of the run's selected policy (``selected/policy``; for
``method=evaluate`` the package it scored) from ``test/videos/<package digest>/index.json``
(``clo.runtime.video``). A run with ``runtime.video=true`` wrote them itself: the first success
and the first failure on Test. For any other run::

    python -m multirun_analysis.videos RUN_DIR [--cases 3,7] [--out DIR]

re-executes that policy in the policy sandbox on those Test cases (case ids; by default the first
success and the first failure of the selected generation in ``results.parquet``) with the run's
own task, horizon, observation and sandbox settings and cases (``.hydra/config.yaml``,
``run.json``), and writes the MP4s where ``run_videos`` finds them (or into ``--out``). Episodes
are deterministic: a rerun that ends otherwise than the results row is reported.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from clo.runtime.video import example_cases, package_digest, read_index

VIDEO_DIR = Path("test") / "videos"


def run_policy(run_dir: Path) -> Path | None:
    """The package a run froze (``selected/policy``), or the one ``method=evaluate`` scored."""
    selected = Path(run_dir) / "selected" / "policy"
    if (selected / "policy.py").is_file():
        return selected
    cfg = _config(run_dir, required=False)
    policy = cfg.get("policy") if cfg else None
    return Path(policy) if policy and (Path(policy) / "policy.py").is_file() else None


def run_videos(run_dir: Path) -> list[dict]:
    """The run's Test videos of its selected policy, ``{"case_id", "success", "path" (absolute),
    "split", "steps"}`` in case order: the index of the package's video folder or, for a run
    recorded before there was one, the videos its selected generation's Test episode records name."""
    run_dir = Path(run_dir)
    policy = run_policy(run_dir)
    found = {}
    if policy is not None:
        folder = run_dir / VIDEO_DIR / package_digest(policy)
        for e in read_index(folder):
            path = folder / e["path"]
            if path.is_file() and e.get("split") == "test":
                found[str(e["case_id"])] = {"case_id": e["case_id"], "success": bool(e["success"]),
                                            "path": path.resolve(), "split": "test", "steps": e.get("steps")}
    for e in [] if found else _episode_records(run_dir):
        path = Path(e.get("video") or "")
        path = path if path.is_absolute() else run_dir / path
        if e.get("video") and str(e.get("case_id")) not in found and path.is_file():
            found[str(e["case_id"])] = {"case_id": e["case_id"], "success": bool(e.get("success")),
                                        "path": path.resolve(), "split": "test", "steps": e.get("steps")}
    return sorted(found.values(), key=lambda v: (str(type(v["case_id"])), v["case_id"]))


def _episode_records(run_dir: Path) -> list[dict]:
    """The selected generation's Test episode records (``test/gNN_episodes.json``; an evaluate
    run's ``test/episodes.json``)."""
    names = ["episodes.json"]
    try:
        rows = selected_test_rows(run_dir)
        names = [f"g{int(g):02d}_episodes.json" for g in sorted(set(rows["generation"]))] + names
    except (OSError, KeyError, ValueError):
        pass
    for name in names:
        path = Path(run_dir) / "test" / name
        if path.is_file():
            data = json.loads(path.read_text())
            return [e for e in data if isinstance(e, dict)] if isinstance(data, list) else []
    return []


def _config(run_dir: Path, required: bool = True) -> dict | None:
    path = Path(run_dir) / ".hydra" / "config.yaml"
    if not path.is_file():
        if required:
            raise SystemExit(f"{run_dir}: no .hydra/config.yaml (is it a clo run directory?)")
        return None
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(path), resolve=False)


def selected_test_rows(run_dir: Path):
    """The results rows of the selected generation's Test episodes, in case order."""
    from clo.job.records import read_results

    df = read_results(Path(run_dir) / "results.parquet")
    test = df[df["split"] == "test"]
    if "selected" in test and test["selected"].any():
        test = test[test["selected"]]
    return test.sort_values("case_id")


def pick_cases(run_dir: Path, cfg: dict, ids: list[int] | None):
    """The run's Test cases of ``ids`` (default: the first success and first failure), checked
    against the seeds its results rows recorded."""
    from clo.sim.cases import family_seed_base, make_cases

    info = json.loads((Path(run_dir) / "run.json").read_text())
    seed_base = info.get("seed_base")
    if seed_base is None:
        seed_base = family_seed_base(cfg["split"].get("family", "dev"), int(cfg.get("replicate", 0)))
    cases = make_cases(cfg["task"]["name"], "test", int(cfg["split"]["test"]), seed_base=int(seed_base))
    rows = selected_test_rows(run_dir)
    seeds = dict(zip(rows["case_id"].astype(int), rows["seed"].astype(int)))
    if ids is None:
        ids = [int(r["case_id"]) for r in example_cases(rows.to_dict("records"))]
    by_id = {c.case_id: c for c in cases}
    unknown = [i for i in ids if i not in by_id]
    if unknown:
        raise SystemExit(f"not Test cases of this run: {unknown}; its Test cases are {sorted(by_id)}")
    for i in ids:
        if i in seeds and seeds[i] != by_id[i].seed:
            raise SystemExit(f"case {i}: the run's results say seed {seeds[i]}, rebuilt seed {by_id[i].seed}")
    return [by_id[i] for i in ids], rows


def _interface(run_dir: Path, cfg: dict) -> dict:
    """The interface the run's policy got (``workspace/interface.json``; rebuilt for an evaluate run)."""
    path = Path(run_dir) / "workspace" / "interface.json"
    if path.is_file():
        return json.loads(path.read_text())
    from clo.obs.schema import interface_dict

    obs = cfg["obs"]
    return interface_dict(obs["option"], cfg["task"]["name"], "", int(cfg["task"]["horizon"]),
                          int(obs["height"]), int(obs["width"]))


def record_run_videos(run_dir: Path, ids: list[int] | None = None, out: Path | None = None,
                      progress: bool = True) -> list[dict]:
    """Re-execute the run's policy on Test cases ``ids`` with a video each; the index entries."""
    from omegaconf import OmegaConf

    from clo.runtime.backends import sandbox_for_run
    from clo.runtime.evaluator import Evaluator

    run_dir = Path(run_dir)
    cfg, policy = _config(run_dir), run_policy(run_dir)
    if policy is None:
        raise SystemExit(f"{run_dir}: no selected/policy (the run froze no policy)")
    cases, rows = pick_cases(run_dir, cfg, ids)
    if not cases:
        raise SystemExit(f"{run_dir}: no Test episodes to record")
    runtime = OmegaConf.create(dict(cfg["runtime"], progress=progress, workers=1))
    trusted = cfg["method"].get("name") == "iterative" and cfg["model"].get("name") in ("synth", "replay")
    sandbox_for_run(str(runtime.sandbox), trusted_code=trusted)  # refuses where nothing isolates it
    out = Path(out) if out is not None else run_dir / VIDEO_DIR / package_digest(policy)
    with tempfile.TemporaryDirectory(prefix="clo_videos_") as scratch:
        evaluator = Evaluator(cfg["task"]["name"], int(cfg["task"]["horizon"]), OmegaConf.create(cfg["obs"]),
                              runtime, Path(scratch))
        try:
            results = evaluator.record_videos(policy, _interface(run_dir, cfg), cases, out, "Test videos")
        finally:
            evaluator.close()
    counted = {int(r["case_id"]): bool(r["success"]) for r in rows.to_dict("records")}
    for r in results:
        if r.case.case_id in counted and counted[r.case.case_id] != r.success:
            print(f"warning: case {r.case.case_id}: success {r.success} now, {counted[r.case.case_id]} in "
                  "results.parquet", file=sys.stderr)
    ids = {c.case_id for c in cases}
    return [dict(e, path=str(out / e["path"])) for e in read_index(out) if e["case_id"] in ids]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m multirun_analysis.videos", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--cases", default="", help="Test case ids, comma-separated (default: the first success "
                                               "and the first failure of the selected generation)")
    p.add_argument("--out", type=Path, default=None, help="write the MP4s here (default: where run_videos finds them)")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    ids = [int(x) for x in args.cases.split(",") if x.strip()] or None
    for e in record_run_videos(args.run_dir, ids, args.out, progress=not args.no_progress):
        print(f"case {e['case_id']}: {'success' if e['success'] else 'failure'}, {e['steps']} steps, "
              f"{e['bytes'] / 1e6:.2f} MB  {e['path']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
