"""``python -m multirun_analysis DIR --html``: report.html and one page per run, on synthetic run dirs."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import pandas as pd
import pytest

from multirun_analysis.__main__ import main

from test_analysis import SOURCE_N, make_run, source_gens

POLICY_G1 = "def act(obs):\n    phase = 'reach'\n    return [0.0] * 12\n"
POLICY_G2 = "def act(obs):\n    phase = 'reach'\n    gain = 2.0  # added in g2\n    return [0.0] * 12\n"
ERROR = "[runtime] ValueError: gripper target out of reach"


class Tables(HTMLParser):
    """Every <table id=...>: rows of (cell text, hrefs in the cell); and every src/href."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[tuple[str, list[str]]]]] = {}
        self.urls: list[str] = []
        self._table: str | None = None
        self._cell: list | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        self.urls += [v for k, v in attrs if k in ("src", "href") and v]
        if tag == "table":
            self._table = a.get("id") or f"_{len(self.tables)}"
            self.tables[self._table] = []
        elif tag == "tr" and self._table:
            self.tables[self._table].append([])
        elif tag in ("td", "th") and self._table:
            self._cell = ["", []]
            self.tables[self._table][-1].append(self._cell)
        elif tag == "a" and self._cell is not None and a.get("href"):
            self._cell[1].append(a["href"])

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th"):
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell[0] += data


def parse(path: Path) -> Tables:
    p = Tables()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def detail_llm_run(run: Path) -> None:
    """Turn a make_run directory into an LLM run with the files clo writes: two generations of policy
    code, candidate.json, transcripts with session notes, usage, reused evaluations, Test episode
    records (one failure with an error and its last phase) and a Test video."""
    meta = json.loads((run / "run.json").read_text())
    meta.update(model="openai", agent="tools", model_id="openai/gpt-4.1",
                reused_evaluations={"g2 test": "g1 test"}, episodes_from_cache={"g1 val": 10})
    (run / "run.json").write_text(json.dumps(meta))
    df = pd.read_parquet(run / "results.parquet")
    df["model"], df["agent"] = "openai", "tools"
    df["error_kind"] = ""
    it = df["split"].isin(["train", "val"])
    df.loc[it, "llm_calls"] = df.loc[it, "generation"] * 3  # g1: 3 calls, g2: 6
    df.loc[it, "prompt_tokens"], df.loc[it, "completion_tokens"], df.loc[it, "cost_usd"] = 1000, 200, 0.01
    fail = (df["split"] == "test") & (df["generation"] == 2) & (df["case_id"] == "test-29")
    df.loc[fail, ["error", "error_kind"]] = [ERROR, "runtime"]
    df.to_parquet(run / "results.parquet", index=False)
    for g, code in ((1, POLICY_G1), (2, POLICY_G2)):
        gd = run / "generations" / f"g{g:02d}"
        (gd / "policy").mkdir(parents=True)
        (gd / "policy" / "policy.py").write_text(code)
        (gd / "candidate.json").write_text(json.dumps({"generation": g, "executable": True, "train_successes": g,
                                                       "train_episodes": 10, "val_successes": g, "val_episodes": 10,
                                                       "attempts": 1}))
        (gd / "transcript.jsonl").write_text(json.dumps({"event": "session_end", "kind": "improve", "submitted": True,
                                                         "notes": f"notes of generation {g}"}) + "\n")
    (run / "test" / "videos").mkdir(parents=True)
    (run / "test" / "videos" / "test_test-29.mp4").write_bytes(b"\0\0\0\x18ftypmp42")
    test = df[(df["split"] == "test") & (df["generation"] == 2)]
    records = [{"case_id": r.case_id, "split": "test", "success": bool(r.success), "steps": 100, "horizon": 300,
                "error": r.error, "error_kind": r.error_kind, "error_step": 42 if r.error else None,
                "traceback": "Traceback ...\nValueError: gripper target out of reach" if r.error else "",
                "last_phase": "grasp_handle" if not r.success else "release",
                "video": str(run / "test" / "videos" / "test_test-29.mp4") if r.case_id == "test-29" else None}
               for r in test.itertuples()]
    (run / "test" / "g02_episodes.json").write_text(json.dumps(records))


@pytest.fixture
def report(tmp_path: Path) -> Path:
    sweep = tmp_path / "sweep"
    llm = make_run(sweep / "0", task="OpenDrawer", selected=2, n=SOURCE_N,
                   successes=source_gens([2, 5], [1, 4], [5, 12]))
    detail_llm_run(llm)
    make_run(sweep / "1", task="TurnOffSinkFaucet", selected=1, n=SOURCE_N, successes=source_gens([3], [2], [3]))
    make_run(sweep / "2", task="OpenDrawer", selected=1, status="running", n=SOURCE_N,
             successes=source_gens([10], [10], [30]))
    assert main([str(sweep), "--html"]) == 0
    return sweep / "analysis" / "report.html"


def test_report_tables_link_every_cell_to_its_run_pages(report: Path) -> None:
    assert report.is_file()
    page = parse(report)
    rows = {r[0][0].strip(): r for r in page.tables["table1_source"][1:]}
    header = [c[0].strip() for c in page.tables["table1_source"][0]]
    iterative = rows["Iterative (openai/gpt-4.1; tools)"]
    assert re.match(r"^40\.0 \(12/30\) \[\d+, \d+\]", iterative[header.index("OpenDrawer")][0].strip())
    assert "Iterative (synth)" in rows and "Iterative software (reported)" in rows
    cells = pd.read_csv(report.parent / "cells.csv")
    cells = cells[(cells["table"] == "table1_source") & (cells["runs"] > 0)]
    assert len(cells) >= 4
    for c in cells.itertuples():
        hrefs = rows[c.row][header.index(c.column)][1]
        assert len(hrefs) == c.runs, (c.row, c.column)
        for href in hrefs:
            run_page = report.parent / href
            assert run_page.is_file()
            assert any(f"<td>{rid}</td>" in run_page.read_text() for rid in c.run_ids.split(";"))
    runs = page.tables["runs"]
    assert len(runs) == 1 + 2 and all((report.parent / r[0][1][0]).is_file() for r in runs[1:])
    not_counted = " ".join(c[0] for r in page.tables["runs_not_counted"] for c in r)
    assert "status running" in not_counted
    assert any(u.endswith("fig3_train_validation.png") and (report.parent / u).is_file() for u in page.urls)


def test_run_page_timeline_diff_usage_tests_and_videos(report: Path) -> None:
    page_path = next((report.parent / "report_files" / "runs").glob("OpenDrawer*.html"))
    html = page_path.read_text(encoding="utf-8")
    timeline = parse(page_path).tables["_1"]
    g2 = next(r for r in timeline if r[0][0].startswith("g2"))
    assert "selected" in g2[0][0] and g2[1][0].strip() == "g1"         # selected, revised from g1
    assert g2[2][0].strip() == "5/10" and g2[3][0].strip() == "4/10"     # Train, Validation
    assert "reused from g1" in g2[7][0]                                  # Test episodes reused
    assert [c[0].strip() for c in g2[8:11]] == ["6", "1200", "0.0100"]   # calls, tokens, cost (each row repeats the totals)
    g1 = next(r for r in timeline if r[0][0].startswith("g1"))
    assert "episode cache" in g1[7][0]
    assert '<span class="add">+    gain = 2.0  # added in g2</span>' in html
    assert "notes of generation 2" in html
    assert "9 calls" in html                                             # the run's total (3 + 6)
    failed = re.search(r'<div class="case fail" id="case-test-29">(.*?)</div>\s*</div>', html, re.S)
    assert failed and "last phase: grasp_handle" in failed.group(1) and ERROR in failed.group(1)
    assert re.search(r'<div class="case ok" id="case-test-00">', html)
    video = re.search(r'<video controls preload="metadata" src="([^"]+)">', html)
    assert video and (page_path.parent / video.group(1)).is_file()


def test_no_asset_comes_from_the_network(report: Path) -> None:
    pages = [report, *(report.parent / "report_files" / "runs").glob("*.html")]
    assert len(pages) == 3
    for p in pages:
        text = p.read_text(encoding="utf-8")
        assert not re.search(r'(src|href)\s*=\s*"(https?:)?//', text), p
        assert "<script src" not in text


def test_every_revised_generation_shows_its_changes_even_when_not_selected(tmp_path: Path) -> None:
    from multirun_analysis.html.code_diff import revisions

    for g, code in ((1, POLICY_G1), (2, POLICY_G2), (3, POLICY_G2)):
        (tmp_path / "generations" / f"g{g:02d}" / "policy").mkdir(parents=True)
        (tmp_path / "generations" / f"g{g:02d}" / "policy" / "policy.py").write_text(code)
    revs = revisions(tmp_path, {1: None, 2: 1, 3: 2})
    assert [(r.generation, r.parent) for r in revs] == [(2, 1), (3, 2)]
    assert [f.status for f in revs[0].files] == ["changed"]
    assert any(line.kind == "add" and "added in g2" in line.text for line in revs[0].files[0].diff)
    assert revs[1].files == []                                   # g3 is byte-identical to g2
