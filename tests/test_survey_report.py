"""``seamag anomaly --report PATH``: the survey's page (issue 25, items 3 and 4), from the command line.

End to end on ``seamag simulate anomaly-survey`` (a 300 s manoeuvre): ``calibrate --igrf-track
--variation`` then ``anomaly --report --json``. The page's tables must hold the numbers of the JSON's
``line_checks`` (at their fixed decimals), its reference section the variation record's; the map is the
gridded anomaly with the map extra and the track coloured by ΔT without it; the page and ``-o``'s file
land together or neither; and in headless Chromium (skipped like tests/test_report_browser.py when
Playwright or Chromium is missing) at 1400 and 390 px: no sideways scroll, every image decodes, and
every figure's smallest text is at least 9 CSS px (the drawn width over the PNG's width times the
figure's smallest font), with screenshots in test-artifacts/.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
from contextlib import redirect_stdout
from html import unescape as html_unescape
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from seamag.cli import main
from seamag.survey import Track
from seamag.workflow import anomaly_file
from support.internals import insignificant_numbers, map_spacing, survey_page

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
#: The simulated day's night at 50.4° E (00:00-02:00 UTC): the variation's true zero.
QUIET = "2019-01-01T00:00,2019-01-01T02:00"
OBS = "sim20190101vmin.min"
#: What the ``seamag`` console script runs (pyproject's ``seamag.__main__:run``).
CONSOLE_SCRIPT = "import sys; from seamag.__main__ import run; sys.argv[0] = 'seamag'; sys.exit(run())"


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def survey_cli(tmp_path_factory):
    """simulate → calibrate --igrf-track --variation → anomaly -o --report --json, all by the command line."""
    d = tmp_path_factory.mktemp("survey_report")
    assert main(["simulate", "anomaly-survey", "-o", str(d / "survey.csv"), "--manoeuvre", str(d / "cal.csv"),
                 "--duration", "300", "--truth", str(d / "truth.json")]) == 0  # fmt: skip
    assert main(["calibrate", str(d / "cal.csv"), "--igrf-track", "--reference-std", "0.5", "--variation",
                 str(d / OBS), "--variation-quiet", QUIET, "-o", str(d / "cal.json"), "-q"]) == 0  # fmt: skip
    return d


@pytest.fixture(scope="module")
def reported(survey_cli):
    """The page and the JSON of one ``anomaly --report --json`` run."""
    d = survey_cli
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["anomaly", str(d / "cal.json"), str(d / "survey.csv"), "--variation", str(d / OBS),
                     "--variation-quiet", QUIET, "-o", str(d / "anomaly.csv"), "--report", str(d / "page.html"),
                     "--json"])  # fmt: skip
    assert code == 0
    return d, (d / "page.html").read_text(encoding="utf-8"), json.loads(buf.getvalue())


class _Tables(HTMLParser):
    """Each table's body rows (cell texts) by the table's id, the images' ids and sources, and element ids."""

    def __init__(self):
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self.images: dict[str, str] = {}
        self.ids: dict[str, dict] = {}
        self._table = None
        self._row = None
        self._cell = None
        self._in_body = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids[a["id"]] = a
        if tag == "table":
            self._table = a.get("id", "")
            self.tables[self._table] = []
        elif tag == "tbody":
            self._in_body = True
        elif tag == "tr" and self._in_body:
            self._row = []
        elif tag == "td" and self._row is not None:
            self._cell = []
        elif tag == "img":
            self.images[a.get("id", "")] = a.get("src", "")
        elif tag == "svg" and a.get("id", "").startswith("img-"):  # a figure drawn as inline SVG
            self.images[a["id"]] = "svg"

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.tables[self._table].append(self._row)
            self._row = None
        elif tag == "tbody":
            self._in_body = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _parse(html: str) -> _Tables:
    p = _Tables()
    p.feed(html)
    return p


def _same(cell: str, value, places: int) -> bool:
    """The cell is ``value`` written with ``places`` decimals (``—`` for None)."""
    if value is None:
        return cell == "—"
    m = re.fullmatch(r"-?\d+(?:\.(\d+))?", cell)
    if m is None or len(m.group(1) or "") != places:
        return False
    return abs(float(cell) - value) <= 0.5 * 10.0**-places + 1e-9


def test_the_page_holds_the_numbers_of_the_json(reported):
    d, html, doc = reported
    assert (d / "anomaly.csv").is_file()
    page = _parse(html)
    checks, anomaly = doc["line_checks"], doc["anomaly"]
    x = checks["crossovers"]
    assert x["n"] == 12 and x["rms_after_levelling"] < x["rms_before"]

    # the largest crossovers, before and after levelling, two decimals (nT: 1e-6 of the field)
    rows = page.tables["crossovers"]
    largest = sorted(x["items"], key=lambda c: -abs(c["difference"]))[: len(rows)]
    assert len(rows) == min(10, x["n"])
    for row, c in zip(rows, largest):
        assert (int(row[0]), int(row[1])) == (c["line_a"], c["line_b"])
        assert _same(row[2], c["lat"], 6) and _same(row[3], c["lon"], 6)
        for cell, key in zip(row[4:], ("value_a", "value_b", "difference", "difference_levelled")):
            assert _same(cell, c[key], 2), (cell, key, c[key])
    summary = re.sub(r"<[^>]+>", "", re.search(r"<p id=crossover-summary>(.*?)</p>", html).group(1))
    assert f"{len(checks['lines'])} lines; {x['n']} crossovers" in summary
    numbers = [float(v) for v in re.findall(r"RMS (-?[\d.]+) nT, after levelling (-?[\d.]+) nT", summary)[0]]
    assert numbers == pytest.approx([x["rms_before"], x["rms_after_levelling"]], rel=5e-3)

    # the heading error on opposite headings with the 1σ of its mean
    (pair,) = checks["heading_pairs"]
    (row,) = page.tables["heading-error"]
    assert row[0].startswith(f"{pair['line_a']} (") and f"− {pair['line_b']} (" in row[0]
    assert int(row[1]) == pair["n"]
    assert _same(row[2], pair["difference"], 2)
    assert _same(row[3], pair["difference_std"] / math.sqrt(pair["n"]), 2)
    assert _same(row[4], pair["difference_std"], 2)
    assert abs(pair["difference"]) < 3 * pair["difference_std"] / math.sqrt(pair["n"]) + 1.0

    # the per-heading table, the compensation report's figure of merit
    rows = page.tables["per-heading"]
    assert len(rows) == len(checks["per_heading"]) == 4
    for row, r in zip(rows, checks["per_heading"]):
        assert float(row[0].rstrip("°")) == r["heading"]
        assert (int(row[1]), int(row[2])) == (r["lines"], r["samples"])
        for cell, key in zip(row[3:], ("level_offset", "crossover_rms", "noise_rms")):
            assert _same(cell, r[key], 2), (cell, key, r[key])

    # the calibration used, the variation record and the station's distance
    assert page.ids["verdict"]["data-decision"] == "accepted" and "said" not in page.ids
    var = anomaly["variation"]
    assert f"<code>{var['file']}</code> (observatory SIM)" in html
    dist = float(re.search(r"<dt>station distance</dt><dd>([\d.]+) km", html).group(1))
    assert dist == pytest.approx(var["distance_km"], rel=5e-3)
    assert f"±{anomaly['sigma_level']:.3f} nT" in html

    # self-contained: the page's figures are inline SVG, nothing loads from outside
    assert "default-src 'none'" in html and not re.search(r"""(?:src|href)=["'](?!data:|#)""", html)
    assert "<img" not in html and not re.search(r"url\((?!#)", html)
    text = re.sub(r"<code[^>]*>.*?</code>|<style>.*?</style>|<table.*?</table>|<svg.*?</svg>|<[^>]+>", " ", html,
                  flags=re.S)  # fmt: skip
    assert not insignificant_numbers(text), insignificant_numbers(text)[:5]


def test_the_map_is_gridded_with_the_extra_and_the_track_without_it(reported, monkeypatch, capsys):
    pytest.importorskip("verde", reason="verde is not installed (pip install -e '.[map]'): the gridded map skipped")
    d, html, _ = reported
    page = _parse(html)
    assert set(page.images) == {"img-along-track", "img-anomaly-map"} and "map-extra" not in page.ids
    assert set(page.images.values()) == {"svg"}  # drawn without matplotlib
    # the spacing: the survey's longer side (about 800 m) over 40 cells, rounded to 1, 2 or 5 × 10^k
    with open(d / "anomaly.csv", newline="") as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    lat, lon, a = (np.array([float(r[k]) for r in rows]) for k in ("lat", "lon", "anomaly"))
    track = Track.from_lonlat(lon, lat, a)
    assert map_spacing(track) == 20.0 and "gridded on 20.0 m cells" in html

    monkeypatch.setitem(sys.modules, "verde", None)  # as if the map extra were not installed
    code, _, err = _run(capsys, "anomaly", d / "cal.json", d / "survey.csv", "--variation", d / OBS,
                        "--variation-quiet", QUIET, "--report", d / "plain.html")  # fmt: skip
    assert code == 0, err
    plain = (d / "plain.html").read_text(encoding="utf-8")
    page = _parse(plain)
    assert set(page.images) == {"img-along-track", "img-track-map"}
    assert "map-extra" in page.ids and "needs the map extra (pip install &#x27;seamag[map]&#x27;" in plain
    assert plain.count("needs the map extra") == 1  # one line says so
    assert page.tables["per-heading"] == _parse(html).tables["per-heading"]  # the checks do not need it


def test_the_page_and_the_anomaly_file_land_together_or_neither(survey_cli, tmp_path, capsys):
    d = survey_cli
    # refused before any work: the page may not be an input nor -o's file
    for target in (d / "survey.csv", tmp_path / "a.csv"):
        code, _, err = _run(capsys, "anomaly", d / "cal.json", d / "survey.csv", "-o", tmp_path / "a.csv",
                            "--report", target)  # fmt: skip
        assert code == 2 and ("is an input" in err or "two outputs" in err), err
    assert not (tmp_path / "a.csv").exists()
    if os.name != "posix":  # pragma: no cover
        pytest.skip("signals at a named moment need POSIX")
    # both staged, none placed: a SIGTERM now leaves neither (and no .part file)
    env = {**os.environ, "SEAMAG_TEST_PAUSE": "staged", "OMP_NUM_THREADS": "1"}
    argv = [sys.executable, "-c", CONSOLE_SCRIPT, "anomaly", str(d / "cal.json"), str(d / "survey.csv"), "-o", "a.csv",
            "--report", "a.html", "-q"]  # fmt: skip
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    line = proc.stderr.readline().decode()
    if line.strip() != "seamag-test-pause: staged":
        proc.kill()
        pytest.fail(f"seamag did not reach 'staged': {line}{proc.communicate()[1].decode()[-800:]}")
    staged = sorted(p.name for p in tmp_path.iterdir())
    assert [n.split(".")[1] for n in staged] == ["a", "a"] and all(n.endswith(".part") for n in staged), staged
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0 and sorted(p.name for p in tmp_path.iterdir()) == [], err.decode()[-400:]


# --- in headless Chromium --------------------------------------------------------------------------------------


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    pytest.skip("chromium is not installed (tools/ensure-chromium.sh installs Debian's package): browser check skipped")


def test_the_page_in_headless_chromium(reported):
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed: browser check skipped")
    d, html, _ = reported
    exe = _chromium()
    # the same page rendered in-process: the same SVG figures, whose notes carry each figure's smallest font
    done = anomaly_file(str(d / "cal.json"), str(d / "survey.csv"), variation=str(d / OBS), variation_quiet=QUIET)
    again = survey_page(done, calibration=str(d / "cal.json"), survey=str(d / "survey.csv"))
    page_images = _parse(html).images
    for key, fig in again.figures.items():
        assert page_images[f"img-{key}"] == "svg" and fig.svg[len("<svg") :] in html, key
    ARTIFACTS.mkdir(exist_ok=True)
    with sync_api.sync_playwright() as p:
        try:
            browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
        except Exception as exc:  # noqa: BLE001 - any launch failure means: no browser here
            pytest.skip(f"chromium at {exe} does not start under Playwright ({type(exc).__name__}): skipped")
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        console = []
        page.on("console", lambda m: console.append(m.text))
        page.goto((d / "page.html").as_uri())
        for width in (1400, 390):
            page.set_viewport_size({"width": width, "height": 900 if width > 1000 else 844})
            decoded = page.evaluate(
                "Array.from(document.querySelectorAll('svg.fig')).filter(s => s.getBoundingClientRect().width > 0 "
                "&& s.querySelectorAll('text').length > 0).length"
            )
            assert decoded == len(again.figures) and not console, (decoded, console[:3])
            scroll = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth]")
            assert scroll[0] <= scroll[1], f"scrolls sideways at {width} px: {scroll}"
            drawn = page.evaluate(
                "Object.fromEntries(Array.from(document.querySelectorAll('svg.fig')).map(i => [i.id, "
                "[i.getBoundingClientRect().width, i.viewBox.baseVal.width]]))"
            )
            for key, fig in again.figures.items():
                shown, natural = drawn[f"img-{key}"]
                assert natural == fig.width_px
                px = shown / natural * fig.notes["min_font_px"]
                assert px >= 8.95, f"{key}: smallest text {px:.1f} CSS px at {width} px"
            page.screenshot(path=str(ARTIFACTS / f"survey-report-{width}.jpg"), full_page=True, type="jpeg", quality=55)
        browser.close()


def test_a_rejected_calibration_is_said_on_the_page(survey_cli, capsys):
    """15 s of the manoeuvre determine no correction: the page repeats the trust rule's lines, as stderr does."""
    d = survey_cli
    with open(d / "cal.csv", encoding="utf-8") as fh:
        (d / "short.csv").write_text("".join(fh.readlines()[:151]), encoding="utf-8")
    code, _, err = _run(capsys, "calibrate", d / "short.csv", "--igrf-track", "-o", d / "short.json", "-q")
    assert code == 0, err
    code, _, err = _run(capsys, "anomaly", d / "short.json", d / "survey.csv", "--report", d / "short.html")
    assert code == 0, err
    html = (d / "short.html").read_text(encoding="utf-8")
    page = _parse(html)
    assert page.ids["verdict"]["data-decision"] == "reject" and 'class="verdict v-bad"' in html
    said = re.findall(r"<li>(.*?)</li>", re.search(r'<ul id="said">(.*?)</ul>', html, re.S).group(1), re.S)
    assert said and said[0].startswith(f"{d / 'short.json'}: its verdict is &#x27;reject&#x27;: ")
    # the lines the command repeats on stderr (seamag.workflow.AnomalyFile.said), in order
    done = anomaly_file(str(d / "short.json"), str(d / "survey.csv"))
    assert len(done.said) == len(said) >= 2
    assert [html_unescape(line) for line in said] == list(done.said)
