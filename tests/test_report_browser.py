"""The report as a person sees it: headless Chromium at 1400 px and 390 px, and printed to PDF.

Three reports — a short paper spin with the demo's methods and checks, a tumble, and the real
gauss recording (tests/data/sunsided_hmc5883l_full_sphere) — are each

* loaded at 1400 px and at 390 px (a phone): every figure (inline SVG) is drawn, nothing is logged
  to the console, and the page never scrolls sideways (``scrollWidth`` ≤ ``clientWidth``); every
  figure's smallest text, measured on its drawn ``<text>``, is at least 9 CSS px on the phone;
* checked for numbers: every number on the page (outside literal code: settings, times,
  versions, and the copy-paste block) has at least two significant digits;
* checked against the JSON: the verdict card's decision, selected method, fit state and the
  trust rule's problems are those of the page's ``verdict.json`` and the selected calibration;
* printed to PDF on A4 and Letter: no table row is split across pages (each row's cells are
  all found in the text of one page), and Table 1 prints as its summary.

Screenshots (full page, JPEG) and the A4 PDFs go to test-artifacts/ for a person to look at.
The system Chromium is driven through Playwright (``executable_path``; no browser download).
Skips, saying why, when Playwright or Chromium is missing.
"""

from __future__ import annotations

import base64
import inspect
import io
import json
import re
import shutil
import unicodedata
import warnings
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

import seamag
from seamag import assess
from seamag.cli import main as seamag_main
from seamag.report import render_report
from support.internals import PAPER_DATE, PAPER_SITE, igrf_reference, insignificant_numbers, tidy_numbers

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
SUNSIDED = ROOT / "tests" / "data" / "sunsided_hmc5883l_full_sphere" / "mag.csv"
#: The CSS @page margins, given to page.pdf as well.
MARGIN = {"top": "14mm", "bottom": "14mm", "left": "12mm", "right": "12mm"}

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]'): browser checks skipped"
)
pypdf = pytest.importorskip("pypdf", reason="pypdf is not installed (pip install -e '.[test]'): print checks skipped")


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    if Path("/usr/bin/chromium").exists():
        return "/usr/bin/chromium"
    pytest.skip(
        "chromium is not installed (tools/ensure-chromium.sh installs Debian's package; `make test` runs it): "
        "the browser checks of the report are skipped"
    )


@pytest.fixture(scope="module")
def browser():
    exe = _chromium()
    with sync_api.sync_playwright() as p:
        try:
            b = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu"])
        except Exception as exc:  # noqa: BLE001 - any launch failure means: no browser here
            pytest.skip(f"chromium at {exe} does not start under Playwright ({type(exc).__name__}): skipped")
        yield b
        b.close()


def _calibrate(b, f, method, units="nT", **settings):
    """One method's result; a segmented fit as its file loads (the representative segment carrying them all)."""
    accepted = set(inspect.signature(seamag.METHODS[method].__init__).parameters)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(
            b, reference=f, method=method, units=units, **{k: v for k, v in settings.items() if k in accepted}
        )
    return cal.as_calibration() if isinstance(cal, seamag.PiecewiseCalibration) else cal


def _rms(x):
    return float(np.sqrt(np.mean(np.asarray(x) ** 2)))


def _demo_like():
    """The demo's dive, short: the six methods, IGRF at the site, the survey and tumble checks."""
    spin = seamag.simulate("paper-spin", seed=0, duration_s=300.0)
    total, info = igrf_reference(*PAPER_SITE, PAPER_DATE)
    cals = []
    for m in ("lm", "ellipsoid", "ellipsoid-segmented", "pso", "ga", "psoga"):
        c = _calibrate(spin.b_raw, total, m, population=20, iterations=20, seed=0)
        cals.append(c.with_updates(reference={**c.reference, **info}))
    truth = seamag.Calibration(matrix=np.array(spin.truth["W"]), offset=np.array(spin.truth["h"]))
    checks = []
    for name, what, sim in (
        ("simulated survey lines", "pitch ±6.0°, roll ±4.0°", seamag.simulate("survey", seed=1, duration_s=300.0)),
        ("a simulated tumble", "pitch ±85°, roll ±180°", seamag.simulate("tumble", seed=2, duration_s=120.0)),
    ):
        err = np.linalg.norm(cals[0].apply(sim.b_raw), axis=1) - sim.reference
        true = np.linalg.norm(truth.apply(sim.b_raw), axis=1) - sim.reference
        checks.append({"name": name, "what": what, "rmse": _rms(err), "true_rmse": _rms(true)})
    checks[0]["outside_manoeuvre"] = False
    CHECKS["demo"] = checks
    return render_report(
        b_raw=spin.b_raw,
        calibrations=cals,
        reference=total,
        t_s=spin.columns["t"],
        attitude=spin.attitude,
        input_name="paper_spin.csv",
        title="seamag demo — the paper's dive (simulated, 5 min)",
        meta={"vehicle": "simulated HOV", "sensor": "fluxgate", "dive": "demo", "operator": "pytest"},
        noise=spin.truth["noise_nt"],
        checks=checks,
    )


def _tumble():
    sim = seamag.simulate("tumble", seed=4, duration_s=180.0)
    cals = [
        _calibrate(sim.b_raw, sim.reference, m, population=20, iterations=20, seed=0) for m in ("lm", "ellipsoid", "ga")
    ]
    return render_report(
        b_raw=sim.b_raw,
        calibrations=cals,
        reference=sim.reference,
        t_s=sim.columns["t"],
        attitude=sim.attitude,
        input_name="tumble.csv",
    )


def _gauss():
    survey = seamag.io.read_table(SUNSIDED)
    cals = [
        _calibrate(survey.b, None, m, units=survey.units, population=20, iterations=20, seed=0)
        for m in ("lm", "ellipsoid", "ellipsoid-segmented", "psoga")
    ]
    return render_report(
        b_raw=survey.b,
        calibrations=cals,
        reference=None,
        t_s=survey.t_s,
        input_name=SUNSIDED.name,
        input_info={"sha256": survey.sha256, "rows": survey.n_rows_read},
        meta={"sensor": "HMC5883L"},
    )


def _broad():
    """BROAD trial 02 (real IMU, µT, optical attitude; tests/data/broad_trial02): headings 0–150° and 330–360°."""
    pytest.importorskip("h5py", reason="h5py is not installed: the BROAD trial 02 report is skipped")
    import sys

    sys.path.insert(0, str(ROOT / "tools"))
    try:
        from broad_to_csv import read_broad
    finally:
        sys.path.pop(0)
    data = read_broad(next((ROOT / "tests" / "data" / "broad_trial02").glob("*.hdf5")))
    pick = slice(None, None, 10)  # 28.6 Hz of the 286 Hz: the page's checks, not the fit, are the point
    b, att, t = data["mag"][pick], data["attitude"][pick], data["t"][pick]
    cals = [_calibrate(b, None, m, units="uT", population=20, iterations=20, seed=0) for m in ("lm", "ellipsoid")]
    return render_report(b_raw=b, calibrations=cals, reference=None, t_s=t, attitude=att, input_name="broad_trial02")


BUILDERS = {"demo": _demo_like, "tumble": _tumble, "gauss": _gauss, "broad": _broad}
#: The checks on other data each report was given (the card weighs them by the same rule).
CHECKS: dict[str, list[dict]] = {}


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reports")
    out = {}
    for name, build in BUILDERS.items():
        rep = build()
        path = folder / f"{name}.html"
        path.write_text(rep.html, encoding="utf-8")
        out[name] = (rep, path)
    return out


def _decode(uri: str) -> str:
    head, _, data = uri.partition(",")
    return base64.b64decode(data).decode() if head.endswith(";base64") else unquote(data)


#: Text of the page without literal code (settings, times, versions, sha256), the copy-paste block and the
#: fixed-decimal tables (their columns are checked apart: one number of decimals per column).
VISIBLE_TEXT = """() => {
  const c = document.body.cloneNode(true);
  c.querySelectorAll('code, pre, style, table.fixed, svg').forEach(e => e.remove());
  document.body.appendChild(c); c.style.position = 'absolute'; c.style.left = '-99999px';
  const t = c.innerText; c.remove(); return t;
}"""

#: The cells of each fixed-decimal table, column by column: ``{table id: [[cell text, ...] per column]}``.
FIXED_COLUMNS = """() => Object.fromEntries(Array.from(document.querySelectorAll('table.fixed')).map(t => {
  const rows = Array.from(t.tBodies[0].rows).map(r => Array.from(r.cells).map(c => c.innerText));
  const cols = rows.length ? rows[0].map((_, i) => rows.map(r => r[i])) : [];
  return [t.id, cols];
}))"""

#: Each figure's drawn width in CSS px, by image id (PNG images and inline SVG figures).
DRAWN_WIDTHS = """() => Object.fromEntries(Array.from(document.querySelectorAll('img, svg.fig'))
  .map(i => [i.id, i.getBoundingClientRect().width]))"""

#: The figures drawn: inline SVG with a size and at least one text, by id.
DRAWN_FIGURES = """() => Array.from(document.querySelectorAll('svg.fig'))
  .filter(s => s.getBoundingClientRect().width > 0 && s.querySelectorAll('text').length > 0).map(s => s.id)"""

#: The smallest text of each SVG figure as drawn, CSS px: font size times the figure's scale.
SMALLEST_TEXT = """() => Object.fromEntries(Array.from(document.querySelectorAll('svg.fig')).map(s => {
  const scale = s.getBoundingClientRect().width / s.viewBox.baseVal.width;
  const sizes = Array.from(s.querySelectorAll('text')).filter(t => t.textContent.trim())
    .map(t => parseFloat(t.getAttribute('font-size')) * scale);
  const glyph = Math.min(...Array.from(s.querySelectorAll('text')).filter(t => /[0-9]/.test(t.textContent))
    .map(t => t.getBoundingClientRect().height));
  return [s.id, {size: Math.min(...sizes), box: glyph}];
}))"""

#: Every table row the printed page shows: its id-carrying table and its cells' text.
PRINTED_ROWS = """() => Array.from(document.querySelectorAll('tr'))
  .filter(tr => tr.getClientRects().length > 0)
  .map(tr => ({table: (tr.closest('table') || {}).id || '',
               cells: Array.from(tr.cells).filter(c => c.getClientRects().length > 0).map(c => c.innerText)}))"""


def _norm(text: str) -> str:
    return re.sub(r"\s+", "", unicodedata.normalize("NFKC", text))


def _split_rows(pdf: bytes, rows: list[dict]) -> list[str]:
    """Rows whose cells are not all in one page's text (a row cut by a page break)."""
    pages = [_norm(p.extract_text() or "") for p in pypdf.PdfReader(io.BytesIO(pdf)).pages]
    bad = []
    for row in rows:
        cells = [_norm(c) for c in row["cells"] if _norm(c)]
        if not cells:
            continue
        where = set(range(len(pages)))
        for c in cells:
            where &= {i for i, p in enumerate(pages) if c in p}
        if not where:
            bad.append(f"{row['table']}: {' | '.join(row['cells'])[:120]}")
    return bad


@pytest.mark.parametrize("name", list(BUILDERS))
def test_report_in_headless_chromium(name, reports, browser):
    rep, path = reports[name]
    ARTIFACTS.mkdir(exist_ok=True)
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    console = []
    page.on("console", lambda m: console.append(m.text))
    page.goto(path.as_uri())
    drawn = page.evaluate(DRAWN_FIGURES)
    assert sorted(drawn) == sorted(f"img-{k}" for k in rep.figures) and not console, (drawn, console[:3])
    assert page.evaluate("document.images.length") == 0  # every figure is inline SVG: nothing to decode
    width = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth]")
    assert width[0] <= width[1], f"scrolls sideways at 1400 px: {width}"
    page.screenshot(path=str(ARTIFACTS / f"report-{name}-1400.jpg"), full_page=True, type="jpeg", quality=55)

    # The verdict card says what the JSON says.
    card = page.inner_text("#verdict")
    doc = json.loads(_decode(page.get_attribute('a[download="verdict.json"]', "href")))
    assert page.get_attribute("#verdict", "data-decision") == doc["decision"] == rep.verdict.decision
    assert doc["decision"].upper() in card and tidy_numbers(doc["headline"]) in card
    if doc["selected"] is not None:
        cal_link = page.get_attribute(f'a[download="{doc["selected"]}.cal.json"]', "href")
        cal = seamag.Calibration.from_dict(json.loads(_decode(cal_link)))
        assert doc["state"] == cal.fit["state"] and f"Selected calibration: {doc['selected']}" in card
        assert f"fit state {cal.fit['state']}" in card
        assert doc["trust_problems"] == list(
            assess(cal, survey_check=doc["predicted"], checks=CHECKS.get(name)).problems
        )
        for problem in doc["trust_problems"]:
            assert _norm(tidy_numbers(problem)) in _norm(card)
        for item in doc["numbers"]:
            assert item["value"] in card

    # Every number has at least two significant digits; a fixed-decimal table one resolution per column.
    text = page.evaluate(VISIBLE_TEXT)
    assert not insignificant_numbers(text), insignificant_numbers(text)[:10]
    for tid, columns in page.evaluate(FIXED_COLUMNS).items():
        for col in columns:
            places = {len(m.group(1)) for c in col for m in re.finditer(r"-?\d+\.(\d+)", c)}
            assert len(places) <= 1, (tid, col)

    # Heading as a result: the card's line says what is left and, for a scalar fit, why and what to do.
    if doc["selected"] is not None:
        line = page.inner_text("#card-heading")
        assert line.startswith("Heading:") and line == doc["heading"]["text"]
        if not doc["heading"]["determined"]:
            assert "does not determine the sensor's rotation" in line and "--method vector" in line
        if doc["heading"].get("rms_deg") is not None:
            m = re.search(r"deviates by ([\d.]+)° RMS, up to ([\d.]+)°", line)
            assert m, line
            for shown, value in zip(m.groups(), (doc["heading"]["rms_deg"], doc["heading"]["max_deg"])):
                assert float(shown) == pytest.approx(value, rel=0.05, abs=0.05)
    assert "uT" not in text

    # A phone: no sideways scroll; every figure's smallest text at least 9 CSS px (measured in the browser:
    # each <text>'s font size times the SVG's drawn scale; and the page's own rule, drawn width over the
    # figure's width times its smallest text, agrees).
    page.set_viewport_size({"width": 390, "height": 844})
    width = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth]")
    assert width[0] <= width[1], f"scrolls sideways at 390 px: {width}"
    drawn = page.evaluate(DRAWN_WIDTHS)
    assert set(drawn) == {f"img-{k}" for k in rep.figures}
    smallest = page.evaluate(SMALLEST_TEXT)
    for key, fig in rep.figures.items():
        px = drawn[f"img-{key}"] / fig.width_px * fig.notes["min_font_px"]
        assert px >= 8.95, f"{key}: smallest text {px:.1f} CSS px at 390 px"
        measured = smallest[f"img-{key}"]
        assert measured["size"] >= 8.95 and measured["size"] == pytest.approx(px, rel=0.01), (key, measured, px)
        assert measured["box"] >= 8.95, f"{key}: a text's drawn box is {measured['box']:.1f} CSS px high"
    page.screenshot(path=str(ARTIFACTS / f"report-{name}-390.jpg"), full_page=True, type="jpeg", quality=55)

    # Print: A4 and Letter, no row split across pages, Table 1 summarised.
    page.set_viewport_size({"width": 1400, "height": 900})
    page.emulate_media(media="print")
    appendix_heading = page.inner_text("#appendix")
    rows = page.evaluate(PRINTED_ROWS)
    tables = {r["table"] for r in rows}
    assert "provenance" in tables and "parameters" in tables
    if 'id="table1-print"' in rep.html:  # more rows than a page holds: the summary prints, not the table
        assert "table1" not in tables and "table1-print" in tables
    else:
        assert "table1" in tables
    for fmt in ("A4", "Letter"):
        pdf = page.pdf(format=fmt, margin=MARGIN)
        split = _split_rows(pdf, rows)
        assert not split, f"{fmt}: rows split across pages: {split[:3]}"
        n_pages = len(pypdf.PdfReader(io.BytesIO(pdf)).pages)
        assert n_pages <= 16, f"{fmt}: {n_pages} pages"
        if fmt == "A4":
            (ARTIFACTS / f"report-{name}-A4.pdf").write_bytes(pdf)
            # the result is at most five pages; the appendix starts on a page of its own
            texts = [_norm(p.extract_text() or "") for p in pypdf.PdfReader(io.BytesIO(pdf)).pages]
            heading = _norm(appendix_heading)
            start = next(i for i, t in enumerate(texts) if heading in t)
            assert start <= 5, f"A4: the result takes {start} pages before the appendix"
            assert texts[start].startswith(heading[:20]), "the appendix starts a page"
    page.close()


def test_split_row_check_finds_a_split_row(browser):
    """The split check is not vacuous: tall rows split without the report's CSS and stay whole with it."""
    rows = "".join(
        f"<tr><td>row {i}</td><td>{'<br>'.join(f'line {i}.{j}' for j in range(30))}</td></tr>" for i in range(6)
    )
    page = browser.new_page()
    for css, splits in (("", True), ("tr { break-inside: avoid; }", False)):
        page.set_content(f"<html><head><style>{css}</style></head><body><table>{rows}</table></body></html>")
        page.emulate_media(media="print")
        found = _split_rows(page.pdf(format="A4", margin=MARGIN), page.evaluate(PRINTED_ROWS))
        assert bool(found) is splits, found
    page.close()


def test_downloads_work_in_chromium(reports, browser):
    """The data-URI links download (the Content-Security-Policy does not block them)."""
    rep, path = reports["gauss"]
    page = browser.new_page(accept_downloads=True)
    page.goto(path.as_uri())
    with page.expect_download() as info:
        page.click('a[download="residuals.csv"]')
    dl = info.value
    assert dl.suggested_filename == "residuals.csv"
    lines = Path(dl.path()).read_text(encoding="utf-8").splitlines()
    assert len(lines) == 1 + rep.view.n and lines[0] == "t_s,error_raw_gauss,error_lm_gauss"
    assert page.inner_text("#parameter-block").startswith("# seamag lm calibration")
    page.close()


# --- the correction to copy, from the command line (issue 23) -------------------------------------
THRUSTER_COLUMNS = "current_1,current_2,current_3,current_4"


@pytest.fixture(scope="module")
def thrusters_cli(tmp_path_factory):
    """``thrusters`` with current_2 logged 0.3 s late: simulate, calibrate --report, apply, all by the CLI."""
    d = tmp_path_factory.mktemp("thrusters")
    csv, cal, page, out = d / "thrusters.csv", d / "thrusters.cal.json", d / "thrusters.html", d / "corrected.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert seamag_main(["simulate", "thrusters", "--seed", "3", "--duration", "300", "--state-lag",
                            "current_2=0.3", "-o", str(csv)]) == 0  # fmt: skip
        code = seamag_main(["calibrate", str(csv), "--site", "-37.65,50.40,3000", "--date", "2019-01-01",
                            "--state", THRUSTER_COLUMNS, "--set", "state_lag=current_2=auto,current_3=0.1",
                            "-o", str(cal), "--report", str(page)])  # fmt: skip
        assert code == 0
        assert seamag_main(["apply", str(cal), str(csv), "-o", str(out)]) == 0
    return csv, cal, page, out


def test_copy_block_reproduces_apply_on_thrusters(thrusters_cli, browser):
    """The page's correction to copy, evaluated as Python, gives what ``seamag apply`` wrote (state terms and lag)."""
    csv, cal_path, page_path, out = thrusters_cli
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(page_path.as_uri())
    block = page.inner_text("#parameter-block")
    page.close()
    cal = seamag.load_calibration(cal_path)
    assert cal.state["names"] == THRUSTER_COLUMNS.split(",") and cal.state["lag_s"][1] > 0.2
    for name in cal.state["names"]:
        assert repr(name) in block  # every column by name
    namespace: dict = {}
    exec(compile(block, "parameter-block", "exec"), namespace)  # noqa: S102 - the page's own text, the point
    raw = np.genfromtxt(csv, delimiter=",", names=True)
    written = np.genfromtxt(out, delimiter=",", names=True)
    m = np.column_stack([raw["x"], raw["y"], raw["z"]])
    columns = {name: raw[name] for name in cal.state["names"]}
    mine = namespace["correct"](m, columns, raw["t"])
    theirs = np.column_stack([written["x_cal"], written["y_cal"], written["z_cal"]])
    np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-6 * float(np.abs(theirs).max()))
    # without the state terms the copy would be off by the thrusters' field: the test can fail
    static = (m - namespace["h"]) @ namespace["W"].T
    assert np.max(np.abs(static - theirs)) > 10.0


def test_batch_overview_in_chromium(tmp_path, browser):
    """``batch --report``: the overview page at 1400 and 390 px and on A4 (its SVG drawn, no sideways scroll)."""
    inputs = []
    for k in range(3):
        sim = seamag.simulate("tumble", seed=k + 1, duration_s=90.0)
        path = tmp_path / f"dive{k + 1}.csv"
        seamag.io.write_table(path, sim.columns)
        inputs.append(str(path))
    out = tmp_path / "out"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = seamag_main(["batch", *inputs, "--out", str(out), "--reference", "37023.26", "--workers", "1",
                            "--report", str(out / "overview.html")])  # fmt: skip
    assert code == 0
    ARTIFACTS.mkdir(exist_ok=True)
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    console = []
    page.on("console", lambda m: console.append(m.text))
    page.goto((out / "overview.html").as_uri())
    assert page.evaluate(DRAWN_FIGURES) == ["img-dives"] and page.evaluate("document.images.length") == 0
    assert not console and page.locator("#dives tbody tr").count() == 3
    page.screenshot(path=str(ARTIFACTS / "overview-1400.jpg"), full_page=True, type="jpeg", quality=55)
    page.set_viewport_size({"width": 390, "height": 844})
    width = page.evaluate("[document.documentElement.scrollWidth, document.documentElement.clientWidth]")
    assert width[0] <= width[1], f"scrolls sideways at 390 px: {width}"
    drawn = page.evaluate(DRAWN_WIDTHS)["img-dives"]
    natural = page.evaluate("document.getElementById('img-dives').viewBox.baseVal.width")
    fig = "getComputedStyle(document.getElementById('img-dives')).getPropertyValue('--phone-min')"
    smallest = float(page.evaluate(fig).strip()[:-2])
    assert drawn >= smallest - 1 and smallest < natural  # kept wide enough for its smallest text at 9 CSS px
    assert page.evaluate(SMALLEST_TEXT)["img-dives"]["size"] >= 8.95
    page.screenshot(path=str(ARTIFACTS / "overview-390.jpg"), full_page=True, type="jpeg", quality=55)
    page.emulate_media(media="print")
    pdf = page.pdf(format="A4", margin=MARGIN)
    (ARTIFACTS / "overview-A4.pdf").write_bytes(pdf)
    assert len(pypdf.PdfReader(io.BytesIO(pdf)).pages) <= 3
    page.close()
