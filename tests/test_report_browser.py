"""The smoke sweep's HTML report in a real browser: headless Chromium (Debian's ``chromium``,
which ``.ci/run`` installs) renders ``report.html`` and a run page, takes screenshots, and the
rendered DOM has the tables, links to run pages, a code diff and a ``<video>`` whose MP4 exists,
is H.264 and plays (Chromium decodes its first frame).

Reuses the smoke sweep of ``tests/test_smoke_sweep.py`` (the session fixture ``smoke`` of
conftest.py; skipped where there is none): one of its runs gets a Test video from ``python -m multirun_analysis.videos``, then
``python -m multirun_analysis SWEEP --html`` writes the report."""
from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clo.job.records import read_results

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (Debian: apt-get install "
                                                             "chromium; .ci/run installs it)")
WINDOW = (1280, 2000)
MAX_VIDEO_BYTES = 1_000_000


def chromium(*args: str, timeout: int = 180) -> str:
    """Headless Chromium with ``args``; its stdout (``--dump-dom``: the DOM after the page's scripts ran)."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--mute-audio",
           "--no-first-run", "--disable-dev-shm-usage", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def screenshot(page: Path, png: Path) -> np.ndarray:
    from PIL import Image

    chromium(f"--screenshot={png}", f"--window-size={WINDOW[0]},{WINDOW[1]}", page.resolve().as_uri())
    assert png.is_file(), f"no screenshot of {page}"
    return np.asarray(Image.open(png).convert("RGB"))


def is_h264_mp4(data: bytes) -> bool:
    return data[4:8] == b"ftyp" and b"avc1" in data and b"avcC" in data


def video_run(sweep: Path) -> tuple[Path, int]:
    """A run whose selected generation has a parent (its page shows a diff) if any, else the first
    run; and its first Test success (a short episode) or, without one, its first Test case."""
    runs = sorted(p.parents[2] for p in sweep.rglob("selected/policy/policy.py"))
    assert runs, f"no run with a selected policy under {sweep}"
    improved = [r for r in runs if json.loads((r / "selected" / "selection.json").read_text())["generation"] > 1]
    run = (improved or runs)[0]
    df = read_results(run / "results.parquet")
    test = df[(df["split"] == "test") & df["selected"]].sort_values("case_id")
    ok = test[test["success"]]
    return run, int((ok if len(ok) else test)["case_id"].iloc[0])


@pytest.fixture(scope="module")
def smoke_sweep(request) -> Path:
    """The smoke sweep directory of the session fixture ``smoke`` (never a second sweep)."""
    try:
        return request.getfixturevalue("smoke")[0]
    except pytest.FixtureLookupError:
        pytest.skip("needs the session fixture `smoke` in tests/conftest.py (shared with test_smoke_sweep.py)")


@pytest.fixture(scope="module")
def report(smoke_sweep, tmp_path_factory):
    sweep = smoke_sweep
    run, case = video_run(sweep)
    done = subprocess.run([sys.executable, "-m", "multirun_analysis.videos", str(run), "--cases", str(case),
                           "--no-progress"], capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-3000:]
    out = tmp_path_factory.mktemp("browser") / "analysis"
    done = subprocess.run([sys.executable, "-m", "multirun_analysis", str(sweep), "--out", str(out), "--html"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert (out / "report.html").is_file(), done.stdout[-2000:]
    return out


def run_pages(report: Path, dom: str) -> list[Path]:
    hrefs = sorted({html.unescape(h) for h in re.findall(r'href="([^"#]+\.html)"', dom)})
    return [report / h for h in hrefs]


@needs_chromium
def test_report_renders_its_tables_and_links_to_run_pages(report):
    shot = screenshot(report / "report.html", report / "report.png")
    assert shot.shape[:2] == (WINDOW[1], WINDOW[0])
    assert shot.std() > 10, "the screenshot is blank"
    dom = chromium("--dump-dom", (report / "report.html").resolve().as_uri())
    assert len(re.findall(r"<table\b", dom)) >= 4          # Tables I-III and the runs counted
    for title in ("Table I:", "Table II:", "Table III:"):
        assert title in dom, title
    pages = run_pages(report, dom)
    assert pages and all(p.is_file() for p in pages), pages[:5]


@needs_chromium
def test_a_run_page_shows_a_diff_and_a_playable_h264_video(report):
    dom = chromium("--dump-dom", (report / "report.html").resolve().as_uri())
    doms = {p: chromium("--dump-dom", p.resolve().as_uri()) for p in run_pages(report, dom)}
    assert any('<pre class="diff">' in d for d in doms.values()), "no run page shows a code diff"
    with_video = [p for p, d in doms.items() if "<video" in d]
    assert with_video, "no run page has a <video>"
    page = with_video[0]
    shot = screenshot(page, report / "run_page.png")
    assert shot.std() > 10
    src = re.search(r'<video[^>]*\ssrc="([^"]+)"', doms[page]).group(1)
    video = page.parent / html.unescape(src)
    data = video.read_bytes()
    assert is_h264_mp4(data) and len(data) <= MAX_VIDEO_BYTES, (video, len(data))
    probe = page.parent / "video_probe.html"   # the same file, played by the same browser
    probe.write_text(PROBE.replace("SRC", html.escape(src)))
    played = chromium("--virtual-time-budget=10000", "--autoplay-policy=no-user-gesture-required",
                      "--dump-dom", probe.resolve().as_uri())
    state = re.search(r'<p id="out">([^<]*)</p>', played).group(1)
    assert "loaded 384x384" in state and "error" not in state, state


PROBE = """<!doctype html><html><body><video id="v" src="SRC" muted preload="auto"></video><p id="out"></p>
<script>
const v = document.getElementById("v"), o = document.getElementById("out");
o.textContent = "canPlayType=" + v.canPlayType('video/mp4; codecs="avc1.64001E"');
v.addEventListener("loadeddata", () => { o.textContent += " loaded " + v.videoWidth + "x" + v.videoHeight; });
v.addEventListener("error", () => { o.textContent += " error " + (v.error && v.error.code); });
</script></body></html>"""
