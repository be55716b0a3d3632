"""Rollout videos: a run with runtime.video=true records its first Test failure (the policy cameras
and a front view, H.264, small), ``python -m multirun_analysis.videos`` records another case of
the same run, and ``run_videos`` lists both for the HTML report."""
from __future__ import annotations

import os
import subprocess
import sys
from types import SimpleNamespace

import pytest

from clo.job.records import read_results
from clo.runtime.video import FRONT_ROWS, VIDEO_FPS, example_cases

from multirun_analysis.videos import run_videos

POLICY = '''
import numpy as np

class Policy:
    def __init__(self, interface): pass
    def reset(self, obs): pass
    def act(self, obs):
        a = np.zeros(12); a[6] = -1; a[11] = -1
        return a
'''
HORIZON = 16
MAX_BYTES = 1_000_000


def is_h264_mp4(data: bytes) -> bool:
    """An MP4 (ftyp box) whose video track is H.264 (avc1 sample entry with its avcC box)."""
    return data[4:8] == b"ftyp" and b"avc1" in data and b"avcC" in data


def frames_of(path):
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    return meta, sum(1 for _ in reader)


def test_example_cases_are_the_first_success_and_the_first_failure():
    rows = [{"case_id": i, "success": s} for i, s in ((4, False), (5, False), (6, True), (7, True))]
    assert [r["case_id"] for r in example_cases(rows)] == [4, 6]
    results = [SimpleNamespace(case=SimpleNamespace(case_id=i), success=True) for i in (1, 2)]
    assert [r.case.case_id for r in example_cases(results)] == [1]


@pytest.mark.slow
def test_run_records_its_first_failure_and_the_cli_adds_a_case(tmp_path):
    policy, run = tmp_path / "policy", tmp_path / "run"
    policy.mkdir()
    (policy / "policy.py").write_text(POLICY)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "clo", "method=evaluate", f"policy={policy}", "split_name=test", "split.test=2",
           f"task.horizon={HORIZON}", "runtime.video=true", "runtime.progress=false", f"hydra.run.dir={run}"]
    done = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]

    videos = run_videos(run)
    assert len(videos) == 1, videos                      # every episode failed: one video, the first
    first = videos[0]
    assert first["success"] is False and first["split"] == "test"
    data = first["path"].read_bytes()
    assert is_h264_mp4(data) and len(data) <= MAX_BYTES
    meta, n = frames_of(first["path"])
    w, h = meta["size"]
    assert (w, h) == (3 * 128, (1 + FRONT_ROWS) * 128)  # three policy cameras over the front view
    assert meta["fps"] == VIDEO_FPS and n == HORIZON // 2 + 1
    assert not list(run.glob("**/val_*.mp4")) and len(list(run.glob("**/*.mp4"))) == 1

    ids = read_results(run / "results.parquet")["case_id"].astype(int).tolist()
    assert first["case_id"] == min(ids)
    others = sorted(set(ids) - {first["case_id"]})
    assert len(others) == 1
    done = subprocess.run([sys.executable, "-m", "multirun_analysis.videos", str(run), "--cases", str(others[0]),
                           "--no-progress"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"case {others[0]}: failure" in done.stdout
    listed = run_videos(run)
    assert [v["case_id"] for v in listed] == sorted([first["case_id"], others[0]])
    assert all(is_h264_mp4(v["path"].read_bytes()) for v in listed)
