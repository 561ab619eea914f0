"""report.html: every results folder gets a self-contained page (tables, PNGs and the GIF
inlined as data: URIs, no http(s) reference, no script, no external CSS) that
``ccl-opt report DIR`` rebuilds byte for byte; kinds without a reporter get the generic
page. A study's findings.md is rendered (its tables as HTML tables), after the verdict
and before the figures; a slow test renders committed folders' pages in headless
Chromium. deployment.gif of a simulate study: the Eq. 11 geometry, slack strands, at
most 2 MB, 60-100 frames at the study's time scale."""

import io
import json
import re
import shutil
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from PIL import Image

from ccl_opt.cli import main
from ccl_opt.study import registry
from ccl_opt.study.output.animation import MAX_BYTES, body_points, strand_tensions
from ccl_opt.study.output.report import build_report
from tests.helpers import patch_runner  # noqa: F401 - keeps the registry helpers importable


class Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags, self.imgs, self.attrs, self.h2, self._h2 = [], [], [], [], False
        self.text = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self.attrs += [v or "" for _, v in attrs]
        if tag == "img":
            self.imgs.append(dict(attrs)["src"])
        self._h2 = tag == "h2"

    def handle_data(self, data):
        self.text.append(data)
        if self._h2:
            self.h2.append(data)
            self._h2 = False


def parse(path) -> Page:
    p = Page()
    p.feed(path.read_text(encoding="utf-8"))
    return p


def _study(tmp_path, kind, name, **extra):
    d = {"name": name, "kind": kind, "array": {"paper": {"n": 3}, "cable": {"stiffness": {"eq50": "2.5 deg"},
                                                                          "pretension": "ideal"}},
         "out": str(tmp_path / "results" / name), **extra}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False), encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def sim_folder(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sim")
    assert main(["run", str(_study(tmp, "simulate", "sim_r")), "--quiet"]) == 0
    return tmp / "results" / "sim_r"


def _self_contained(page: Page, folder):
    assert "script" not in page.tags and "link" not in page.tags and "iframe" not in page.tags
    blob = " ".join(page.attrs + page.text)
    assert "http://" not in blob and "https://" not in blob
    assert not [a for a in page.attrs if "//" in a and not a.startswith("data:")]  # no URL of any scheme
    assert page.imgs and all(s.startswith(("data:image/png;base64,", "data:image/gif;base64,")) for s in page.imgs)
    pics = sorted(folder.glob("*.png")) + sorted(folder.glob("*.gif"))
    assert len(page.imgs) == len(pics)
    for src in page.imgs:  # the images decode
        import base64

        Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).verify()


def test_simulate_report_is_self_contained_and_rebuilt_identically(sim_folder, capsys):
    rep = sim_folder / "report.html"
    page = parse(rep)
    _self_contained(page, sim_folder)
    assert page.tags.count("table") >= 4
    for h in ("Verdict", "What it found", "Key tables", "Figures", "Provenance"):
        assert h in page.h2, h
    meta = json.loads((sim_folder / "meta.json").read_text())
    text = " ".join(page.text)
    assert "report.html" in meta["files"] and meta["versions"]["casadi"] in text and "PASSED" in text
    assert (meta["git_revision"] or "unknown") in text
    original = rep.read_bytes()
    rep.unlink()
    assert main(["report", str(sim_folder)]) == 0
    assert rep.read_bytes() == original


def test_montecarlo_report_has_the_probabilities(tmp_path):
    p = _study(tmp_path, "montecarlo", "mc_r", samples=12, seed=3, history_rows=50,
               tolerances={"pretension": "10 %"})
    assert main(["run", str(p), "--workers", "1", "--quiet"]) == 0
    folder = tmp_path / "results" / "mc_r"
    page = parse(folder / "report.html")
    _self_contained(page, folder)
    assert {"Probabilities", "Statistics", "Samples"} <= set(page.h2)
    assert "any_failure" in " ".join(page.text)


def test_a_kind_without_reporter_gets_the_generic_page(tmp_path, monkeypatch):
    import dataclasses

    monkeypatch.setitem(registry._KINDS, "ideal", dataclasses.replace(registry.lookup("ideal"), reporter=None))
    assert main(["run", str(_study(tmp_path, "ideal", "ideal_r")), "--quiet"]) == 0
    folder = tmp_path / "results" / "ideal_r"
    page = parse(folder / "report.html")
    _self_contained(page, folder)
    assert "Key tables" in page.h2 and "summary.csv" in page.text


ROOT = Path(__file__).resolve().parents[1]
#: a Markdown table's separator line (the pipes a reader must never see)
MD_SEPARATOR = re.compile(r"^\s*\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)+\|?\s*$", re.M)

FINDINGS = """# Findings: a test study

Some text with `code`, **bold** and a bar | inside a sentence.

| n | design | sum T0 (N) |
|---|---|---|
| 3 | paper rule | 67.50 |
| 4 | robust NLP | 42.64 |

## What this shows

<script>alert(1)</script> is shown as text.

| a | b |
|:---|---:|
| 1 | 2 |
"""


class Sections(HTMLParser):
    """The page as (h2 title, tags and text under it) in order, <style> left out."""

    def __init__(self):
        super().__init__()
        self.sections: list[dict] = [{"title": "", "tags": [], "text": []}]
        self._in, self._skip = None, False

    def handle_starttag(self, tag, attrs):
        self._in = tag
        self._skip = tag in ("style", "script")
        if tag == "h2":
            self.sections.append({"title": "", "tags": [], "text": []})
        self.sections[-1]["tags"].append(tag)

    def handle_endtag(self, tag):
        self._skip = False
        self._in = None

    def handle_data(self, data):
        if self._skip:
            return
        if self._in == "h2":
            self.sections[-1]["title"] += data
        self.sections[-1]["text"].append(data)

    def titles(self):
        return [s["title"] for s in self.sections[1:]]

    def section(self, title):
        return next(s for s in self.sections if s["title"] == title)

    def text(self):
        return " ".join(t for s in self.sections for t in s["text"])


def _markdown_folder(tmp_path) -> tuple[Path, dict]:
    folder = tmp_path / "md_study"
    folder.mkdir()
    (folder / "findings.md").write_text(FINDINGS, encoding="utf-8")
    pd.DataFrame({"n": [3, 4], "sum_T0_N": [67.5, 42.64]}).to_csv(folder / "summary.csv", index=False)
    Image.new("RGB", (8, 8), "white").save(folder / "comparison.png")
    meta = {"study": {"name": "md_study", "kind": "paper_sizing"}, "criteria": {"passed": True, "failures": []},
            "summary": {"rows": 2}, "versions": {"ccl_opt": "0"}, "git_revision": "abc", "files": []}
    return folder, meta


def test_findings_are_rendered_as_html_verdict_and_design_first(tmp_path):
    """No Markdown source on the page: a <table> per Markdown table, headings as headings,
    raw HTML as text; the verdict, then the findings (with the design table), then the
    figures."""
    folder, meta = _markdown_folder(tmp_path)
    html = build_report(folder, None, meta)
    page = Sections()
    page.feed(html)
    titles = page.titles()
    assert titles.index("Verdict") < titles.index("Findings: a test study") < titles.index("Figures"), titles
    found = page.section("Findings: a test study")
    assert found["tags"].count("table") == len(MD_SEPARATOR.findall(FINDINGS)) == 2
    assert "h3" in found["tags"] and "pre" not in found["tags"] and "script" not in page.sections[0]["tags"]
    text = page.text()
    assert not MD_SEPARATOR.search(text) and "|---|" not in text and "| 3 |" not in text
    assert "<script>alert(1)</script>" in text  # escaped, shown as text
    assert "robust NLP" in " ".join(found["text"]) and "42.64" in " ".join(found["text"])


def test_a_generated_markdown_table_with_bars_in_its_cells_stays_a_table():
    """md_table escapes a '|' inside a header or cell (``max|tau_11|``), so the table keeps
    its columns and renders as one <table> with every header cell."""
    from ccl_opt.paper.text import md_table
    from ccl_opt.study.output.report import markdown_html

    md = md_table(pd.DataFrame({"n": [3], "flex max|tau_11| (N*m)": [0.629], "note": ["a|b"]}))
    page = Sections()
    page.feed(markdown_html(md))
    tags = page.sections[0]["tags"]
    assert tags.count("table") == 1 and tags.count("th") == 3 and tags.count("td") == 3
    assert "flex max|tau_11| (N*m)" in page.text() and "a|b" in page.text()


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


def _dump_dom(html_file: Path) -> str:
    with tempfile.TemporaryDirectory() as profile:
        r = subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                            "--no-first-run", "--disable-background-networking", "--disable-component-update",
                            "--disable-sync", f"--user-data-dir={profile}", "--dump-dom", html_file.as_uri()],
                           capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)
    assert r.returncode == 0 and "</html>" in r.stdout, r.stderr[-2000:]
    return r.stdout


@pytest.mark.slow
@pytest.mark.parametrize("name", ["robust_sizing", "paper_sizing", "paper_table45"])
def test_committed_findings_render_as_a_page_in_chromium(tmp_path, name):
    """The page of a committed results folder (rebuilt from its files), as headless
    Chromium renders it: no Markdown table source in its text, and a <table> in the
    findings for every Markdown table of findings.md."""
    if _chromium() is None:
        pytest.skip("chromium is not installed (Debian package 'chromium'; .ci/run installs it with apt-get)")
    src = ROOT / "results" / name
    meta = json.loads((src / "meta.json").read_text(encoding="utf-8"))
    out = tmp_path / "report.html"
    out.write_text(build_report(src, None, meta), encoding="utf-8")
    page = Sections()
    page.feed(_dump_dom(out))
    md = (src / "findings.md").read_text(encoding="utf-8")
    n_tables = len(MD_SEPARATOR.findall(md))
    assert n_tables >= 1
    text = page.text()
    assert "|---|" not in text and not MD_SEPARATOR.search(text)
    title = md.lstrip().splitlines()[0].lstrip("# ").strip()
    assert page.section(title)["tags"].count("table") == n_tables
    titles = page.titles()
    assert titles.index("Verdict") < titles.index(title) < titles.index("Figures"), titles


def test_report_of_a_folder_that_is_not_results_is_bad_input(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "meta.json" in capsys.readouterr().err


# -- deployment.gif --------------------------------------------------------------------------
def test_body_points_follow_eq_11():
    deg = np.pi / 180
    P = body_points(np.array([90, -180, 180]) * deg, np.array([1.0, 2.0, 2.0]))
    np.testing.assert_allclose(P, [[0, 0], [0, 1], [0, -1], [0, 1]], atol=1e-12)  # stowed: along the wall
    P = body_points(np.zeros(3), np.array([1.0, 2.0, 2.0]))
    np.testing.assert_allclose(P, [[0, 0], [1, 0], [3, 0], [5, 0]], atol=1e-12)  # deployed
    P = body_points(np.array([30, 30]) * deg, np.array([1.0, 1.0]))  # absolute angle of body 2: 60 deg
    np.testing.assert_allclose(P[2] - P[1], [np.cos(60 * deg), np.sin(60 * deg)], atol=1e-12)


def test_slack_strands():
    left, right, slack = strand_tensions(np.array([5.0, -12.0, 10.0]), np.array([10.0, 10.0, 10.0]))
    np.testing.assert_allclose(left, [15, -2, 20])
    np.testing.assert_allclose(right, [5, 22, 0])
    assert slack.tolist() == [[False, True, False], [False, False, True]]  # T0 - |dF| <= 0


def test_simulate_writes_a_deployment_gif_at_the_study_time_scale(sim_folder):
    gif = sim_folder / "deployment.gif"
    assert 0 < gif.stat().st_size <= MAX_BYTES
    im = Image.open(gif)
    assert 60 <= im.n_frames <= 100
    durations = []
    for k in range(im.n_frames):
        im.seek(k)
        durations.append(im.info["duration"])
    t = pd.read_csv(sim_folder / "history.csv").t_s
    assert sum(durations[:-1]) == pytest.approx(1000 * (t.iloc[-1] - t.iloc[0]), rel=0.05)  # real time
    meta = json.loads((sim_folder / "meta.json").read_text())
    assert "deployment.gif" in meta["files"]
