"""report.html (issue 12): every results folder gets a self-contained page (tables,
PNGs and the GIF inlined as data: URIs, no http(s) reference, no script, no external
CSS) that ``ccl-opt report DIR`` rebuilds byte for byte; kinds without a reporter get
the generic page. deployment.gif of a simulate study: the Eq. 11 geometry, slack
strands, at most 2 MB, 60-100 frames at the study's time scale."""

import io
import json
from html.parser import HTMLParser

import numpy as np
import pandas as pd
import pytest
import yaml
from PIL import Image

from ccl_opt.cli import main
from ccl_opt.study import registry
from ccl_opt.study.output.animation import MAX_BYTES, body_points, strand_tensions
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
