"""The HTML report: content, verdicts, numbers, downloads, self-containment, size, the CLI command.

The page in a real browser (phone width, print, screenshots) is tests/test_report_browser.py;
the swing table's coefficients are tests/test_report_swing.py.
"""

from __future__ import annotations

import base64
import html
import inspect
import io
import json
import re
import warnings
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np
import pytest

import seamag
from seamag import assess
from seamag.cli import main
from seamag.errors import OutputExistsError, UsageError
from seamag.report import parse_meta, render_report, write_report
from support.internals import (
    PAPER_DATE,
    PAPER_SITE,
    Numbers,
    coverage_counts,
    envelope,
    igrf_reference,
    in_display_unit,
    insignificant_numbers,
    method_style,
    progress,
    progress_enabled,
    sig,
    status,
    table_indices,
    unit_words,
)

ROOT = Path(__file__).resolve().parents[1]
SITE, DATE = "-37.65,50.40,3000", "2019-01-01"
SUNSIDED = ROOT / "tests" / "data" / "sunsided_hmc5883l_full_sphere" / "mag.csv"
FIGURES = (
    "methods",
    "total-field",
    "convergence",
    "residual-heading",
    "heading-deviation",
    "residual",
    "sphere",
    "coverage",
)


def _calibrate(b, f, method, units="nT", **settings):
    accepted = set(inspect.signature(seamag.METHODS[method].__init__).parameters)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return seamag.calibrate(
            b, reference=f, method=method, units=units, **{k: v for k, v in settings.items() if k in accepted}
        )


def _record(sim) -> dict:
    """The record keywords of write_report/render_report for a simulation."""
    return {"b_raw": sim.b_raw, "reference": sim.reference, "t_s": sim.columns["t"], "attitude": sim.attitude}


def _igrf_cals(sim, methods=("lm",), **settings):
    """Calibrations against the IGRF at the paper's site, with its field vector (as --site gives)."""
    total, info = igrf_reference(*PAPER_SITE, PAPER_DATE)
    out = []
    for m in methods:
        c = _calibrate(sim.b_raw, total, m, **settings)
        out.append(c.with_updates(reference={**c.reference, **info}))
    return out, total


@pytest.fixture(scope="module")
def spin():
    return seamag.simulate("paper-spin", seed=0, duration_s=300.0)


@pytest.fixture(scope="module")
def spin_cals(spin):
    cals, _ = _igrf_cals(spin, ("lm", "ga"), population=20, iterations=15, seed=0)
    return cals


class _Tables(HTMLParser):
    """Rows per table id, every src/href attribute, and the download links."""

    def __init__(self):
        super().__init__()
        self.rows: dict[str, int] = {}
        self.links: list[str] = []
        self.images: list[str] = []
        self.downloads: dict[str, str] = {}
        self._table: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.links += [v for k, v in attrs if k in ("src", "href") and v]
        if tag == "a" and "download" in a:
            self.downloads[a["download"]] = a["href"]
        if tag == "img" or (tag == "svg" and a.get("id", "").startswith("img-")):  # a PNG or an inline SVG
            self.images.append(a.get("id", ""))
        if tag == "table":
            self._table.append(a.get("id", ""))
        if tag == "tr" and self._table and self._table[-1]:
            self.rows[self._table[-1]] = self.rows.get(self._table[-1], 0) + 1

    def handle_endtag(self, tag):
        if tag == "table" and self._table:
            self._table.pop()


def _parse(text: str) -> _Tables:
    p = _Tables()
    p.feed(text)
    return p


def _decode(uri: str) -> str:
    head, _, data = uri.partition(",")
    return base64.b64decode(data).decode() if head.endswith(";base64") else unquote(data)


def _visible_text(page: str) -> str:
    """The page's text without markup, styles, literal code (settings, times, versions), the copy block and figures."""
    t = re.sub(r"<style>.*?</style>|<code>.*?</code>|<pre[^>]*>.*?</pre>|<svg[^>]*>.*?</svg>", " ", page, flags=re.S)
    return html.unescape(re.sub(r"<[^>]+>", " ", t))


def _assert_self_contained(text: str) -> None:
    p = _parse(text)
    outside = [v for v in p.links if not (v.startswith("data:") or v.startswith("#"))]
    assert not outside, f"references outside the page: {outside[:3]}"
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:|//)""", text, re.I)
    assert "@import" not in text and not re.search(r"url\((?!#)", text)  # no CSS fetches (url(#…): in the page)
    assert "<script" not in text.lower()  # the content needs no JavaScript
    assert "default-src 'none'" in text  # and the browser would refuse any fetch


# --- numbers ------------------------------------------------------------------------------------
def test_numbers_follow_the_data_magnitude():
    g, n = Numbers("gauss", 0.532), Numbers("nT", 37023.3)
    # gauss data are shown in mG, the prefix a reader expects (1 mG = 100 nT): never "0.0024511 gauss"
    assert (g.unit, g.scale, n.unit, Numbers("uT", 48.0).unit) == ("mG", 1000.0, "nT", "µT")
    assert (g.value(0.53203296), g.error(0.0024511), g.error(0.0805)) == ("532.033", "2.45", "80.5")
    assert g.std(0.0000837) == "0.084" and g.pm(0.0123456, 0.000123) == "12.35 ± 0.12"
    assert (n.value(37023.26), n.error(3.0949), n.error(1817.7)) == ("37023.3", "3.09", "1818")
    assert n.pm(889.66, 7.26) == "889.7 ± 7.3" and n.pm(0.893792, 0.0000123, dimensionless=True) == (
        "0.893792 ± 0.000012"
    )
    assert g.pm(0.0123456, None) == "12.346"  # no ± where none is valid
    assert insignificant_numbers("0.00 gauss, 0.0, 1 gauss, 2.0 %, 17 %, 000 heading, 3 of 4") == [
        "0.00 gauss",
        "0.0",
        "1 gauss",
    ]


def test_method_styles_are_fixed_by_name_and_colour_blind_safe():
    names = ["lm", "ellipsoid", "ellipsoid-segmented", "pso", "ga", "psoga", "vector"]
    styles = [method_style(n) for n in names]
    assert [method_style(n) for n in reversed(names)] == list(reversed(styles))  # not by position
    assert len({s.color for s in styles}) == len(names)
    assert len({s.marker for s in styles}) == len(names) and len({str(s.dash) for s in styles}) == len(names)

    # Deuteranopia (Machado, Oliveira & Fernandes 2009, severity 1) on linear RGB: pso, ga and psoga
    # (three identical olive lines once) stay apart.
    m = np.array([[0.367322, 0.860646, -0.227968], [0.280085, 0.672501, 0.047413], [-0.01182, 0.04294, 0.968881]])

    def seen(hex_colour):
        c = np.array([int(hex_colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
        lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
        return m @ lin

    trio = [seen(method_style(n).color) for n in ("pso", "ga", "psoga")]
    gaps = [np.linalg.norm(a - b) for i, a in enumerate(trio) for b in trio[i + 1 :]]
    assert min(gaps) > 0.1, gaps


# --- verdicts -----------------------------------------------------------------------------------
def test_real_gauss_recording_selects_lm_and_names_its_misfit():
    """The issue's case: lm converged cleanly, the segmented fit failed; the card selects lm, in gauss.

    Since the model is checked against the data (issue 19) the card no longer accepts it: this hand-turned
    HMC5883L's residual is 1.8× what its own noise predicts and follows the field's direction (R² 0.34) —
    the nine-parameter model does not describe it to the noise, and the card says so.
    """
    survey = seamag.io.read_table(SUNSIDED)
    assert survey.units == "gauss"
    cals = [
        _calibrate(survey.b, None, m, units=survey.units, population=20, iterations=15, seed=0)
        for m in ("ellipsoid-segmented", "ellipsoid", "lm", "psoga")
    ]
    rep = render_report(b_raw=survey.b, calibrations=cals, reference=None, t_s=survey.t_s, input_name="mag.csv")
    assert rep.verdict.decision == "use with care" and rep.verdict.selected == "lm"
    assert rep.selected.method == "lm"
    assert {"misfit", "direction-structure"} <= set(assess(rep.selected).codes())
    seg = rep.verdicts[0]
    assert seg.state == "failed" and not seg.selectable and "stitched" in seg.words
    card = re.search(r'<section id="verdict".*?</section>', rep.html, re.S).group(0)
    assert 'data-decision="use with care"' in card and "Use lm with care" in card and " mG" in card
    assert "the model does not fit the data" in card
    assert "within the noise, lm" in card  # ellipsoid's 0.1 % lower in-sample RMSE does not win
    text = _visible_text(rep.html)
    assert not insignificant_numbers(text), insignificant_numbers(text)[:10]
    assert "0.00 gauss" not in text and "radius 1 gauss" not in text
    # mG, the prefix a reader expects for gauss data (issue 23 item 7): no "0.0024511 gauss" on the page,
    # figures and library messages included, and the same numbers in mG
    assert not re.findall(r"\b0\.\d+\s?gauss|\de-0\d\s?gauss", text), re.findall(r".{40}\b0\.\d+\s?gauss", text)
    assert f"{Numbers('nT', 1.0).error(rep.selected.rmse_after * 1000)} mG" in card  # 2.45 mG, not 0.00245 gauss
    assert "F = 532.0" in text and "(8190 rows, in gauss" in text  # the files stay in the data's unit


def test_gauss_figures_and_messages_are_in_mg():
    """The figures plot gauss data with mG ticks and labels; a library message's gauss numbers read in mG."""
    nums = Numbers("gauss", 0.53)
    assert (Numbers("gauss", 3.0).unit, Numbers("uT", 48.0).scale) == ("gauss", 1.0)  # mG below 1 G only
    survey = seamag.io.read_table(SUNSIDED)
    cal = _calibrate(survey.b, None, "lm", units=survey.units)
    rep = render_report(b_raw=survey.b, calibrations=[cal], reference=None, t_s=survey.t_s)
    _, ax, hist = rep.figures["residual"].scene.axes  # before, after, the histogram (as fig_residual draws them)
    assert (ax.ylabel, hist.xlabel) == ("|B| − F (mG)", "density (1/mG)")
    assert ax.title.startswith(f"after lm: RMSE {nums.error(cal.rmse_after)} mG") and "gauss" not in ax.title
    ticks = [float(t.replace("−", "-")) for t in ax.ticks("y")[1]]
    assert ax.limits("y")[1] < 0.02 and 1.0 < max(map(abs, ticks)) < 20, ticks  # data in gauss, ticks in mG
    assert ticks == [round(t) for t in ticks]  # round in mG
    dens = [float(t) for t in hist.ticks("x")[1]]
    assert max(dens) < 1.0 < hist.limits("x")[1], dens  # a density per gauss of ~100 reads ~0.1 per mG
    # the rule on a text of a figure: a gauss number in a title is rewritten in mG
    ax.title = "RMSE 0.00245 gauss; noise 0.0000837 gauss"
    in_display_unit(rep.figures["residual"].scene, nums)
    assert ax.title == "RMSE 2.45 mG; noise 0.0837 mG" and ax.ylabel == "|B| − F (mG)"
    assert unit_words("h changes by (0.00384, -0.00165, 0.00144) gauss (|Δh| 0.00442 gauss)") == (
        "h changes by (3.84, -1.65, 1.44) mG (|Δh| 4.42 mG)"
    )
    assert unit_words("F = 1.5 gauss; 44.8 uT; 3.09 nT") == "F = 1.5 gauss; 44.8 µT; 3.09 nT"  # ≥ 1 G stays gauss


def test_nt_report_prose_has_no_exponents(spin, spin_cals):
    """nT data: errors, offsets and the library's messages in plain decimals, never "6.9e-18" in prose."""
    rep = render_report(calibrations=spin_cals, input_name="spin.csv", **_record(spin))
    text = _visible_text(rep.html)
    exponent = r"\d[eE]-0\d|\d[eE][-+]?\d+\s?nT"  # a small number, or a field value, in exponent notation
    assert not re.findall(exponent, text), re.findall(rf".{{40}}(?:{exponent}).{{10}}", text)
    assert " nT" in text and " mG" not in text and "gauss" not in text


def test_paper_spin_card_is_not_valid_beyond_the_manoeuvres_tilt(spin, spin_cals):
    rep = render_report(calibrations=spin_cals, input_name="spin.csv", **_record(spin))
    v = rep.verdict
    assert v.decision == "use with care" and v.selected == "lm"
    assert "not valid beyond the manoeuvre's tilt" in v.headline and "±10° of tilt" in v.headline
    assert v.valid_beyond_manoeuvre is False and v.manoeuvre_tilt_deg < 5
    assert v.predicted["pitch_deg"] == 10 and v.predicted["total_std_max"] > 2 * spin_cals[0].rmse_after
    card = re.search(r'<section id="verdict".*?</section>', rep.html, re.S).group(0)
    assert Numbers("nT", 37000).error(v.predicted["total_std_max"]) in card
    # The verdict download is the card as JSON; the calibration download is the selected file.
    links = _parse(rep.html).downloads
    doc = json.loads(_decode(links["verdict.json"]))
    assert doc["decision"] == v.decision and doc["selected"] == "lm" and doc["state"] == spin_cals[0].fit["state"]
    # the card asks the one rule with the report's own prediction at ±10° (the report knows the field vector)
    assert doc["trust_problems"] == list(assess(spin_cals[0], survey_check=v.predicted).problems)
    cal = seamag.Calibration.from_dict(json.loads(_decode(links["lm.cal.json"])))
    assert np.allclose(cal.matrix, spin_cals[0].matrix) and np.allclose(cal.offset, spin_cals[0].offset)


def test_budget_spent_above_the_optimum_says_so_and_hides_its_sigma():
    sim = seamag.simulate("tumble", seed=3, duration_s=120.0)
    cals = [
        _calibrate(sim.b_raw, sim.reference, "lm"),
        _calibrate(sim.b_raw, sim.reference, "ga", population=12, iterations=5, seed=0),
    ]
    assert cals[1].fit["state"] == "budget-spent" and cals[1].rmse_after > 1.05 * cals[0].rmse_after
    rep = render_report(calibrations=cals, **_record(sim))
    lm, ga = rep.verdicts
    assert lm.level == "ok" and lm.words == "converged"
    assert ga.words == "stopped short of the best fit" and ga.level == "care" and not ga.std_valid
    assert rep.verdict.selected == "lm" and rep.verdict.decision == "accept"
    row = re.search(r"offset h<sub>x</sub>.*?</tr>", rep.html, re.S).group(0)
    cells = re.findall(r"<td[^>]*>(.*?)</td>", row)
    assert cells[0] == "nT" and "±" in cells[1] and "±" not in cells[2]  # lm's σ shown, ga's not


def test_no_applicable_calibration_rejects():
    sim = seamag.simulate("paper-spin", seed=0, duration_s=120.0)
    cal = _calibrate(sim.b_raw, sim.reference, "lm")
    failed = cal.with_updates(fit={**cal.fit, "status": -1, "state": "failed", "message": "test: no estimate"})
    rep = render_report(calibrations=[failed], **_record(sim))
    assert rep.verdict.decision == "reject" and rep.verdict.selected is None
    assert "no calibration from this record can be applied" in rep.verdict.headline


# --- the page -----------------------------------------------------------------------------------
def test_hour_long_record_stays_small_and_complete():
    """36,000 samples (1 h at 10 Hz): every figure, the tables, downloads, self-contained, under 3 MB."""
    sim = seamag.simulate("paper-spin", seed=1)
    assert sim.b_raw.shape == (36_000, 3)
    cals, _ = _igrf_cals(sim, ("lm",))
    cals.append(_calibrate(sim.b_raw, sim.reference, "lm", max_iterations=5))
    rep = render_report(calibrations=cals, input_name="dive.csv", meta={"vehicle": "AUV-3"}, **_record(sim))
    size = len(rep.html.encode())
    assert size < 3_000_000, f"page is {size / 1e6:.2f} MB"
    _assert_self_contained(rep.html)
    p = _parse(rep.html)
    assert list(rep.figures) == list(FIGURES)
    # on the page: the result's figures first, then the appendix's (the paper's Figs. 5–11 and the other evidence)
    on_page = ("methods", "heading-deviation", "residual", "coverage", "total-field", "convergence", "residual-heading",
               "sphere")  # fmt: skip
    assert sorted(on_page) == sorted(FIGURES) and [f"img-{k}" for k in on_page] == p.images
    assert p.rows["table1"] == 1 + 360  # header + one row per 10 s (0 … 3590 s)
    assert p.rows["table1-print"] == 1 + 24  # the printed summary
    assert p.rows["comparison"] == 1 + 2 and p.rows["swing"] == 1 + 24
    assert p.rows["parameters"] > 20 and p.rows["provenance"] > 8 and p.rows["scorecard"] == 1 + 5
    residuals = _decode(p.downloads["residuals.csv"]).splitlines()
    assert len(residuals) == 1 + 36_000 and residuals[0].startswith("t_s,error_raw_nT,error_lm")
    assert len(_decode(p.downloads["table1.csv"]).splitlines()) == 1 + 360
    text = rep.html
    for key in ("dive.csv", "AUV-3", "heading column of the attitude", "of 72 cells hold", "paper's Fig. 10"):
        assert key in text, key


def test_without_time_attitude_or_history():
    """A bare record and a result without iterations still give a full page, saying what is missing."""
    sim = seamag.simulate("tumble", seed=2, duration_s=180.0)
    cal = _calibrate(sim.b_raw, sim.reference, "lm")
    bare = cal.with_updates(fit={k: v for k, v in cal.fit.items() if k != "history"})
    rep = render_report(b_raw=sim.b_raw, calibrations=[bare], reference=float(sim.reference.mean()))
    assert "convergence" not in rep.figures and "heading-deviation" not in rep.figures  # no heading reference
    assert rep.swing is None
    assert "no per-iteration history recorded" in rep.html
    assert "atan2(−y, x)" in rep.figures["residual-heading"].notes["source"]
    assert "the record has no time column" in rep.html
    assert rep.figures["coverage"].notes["percent"] > 80  # three minutes of tumbling reach most directions
    _assert_self_contained(rep.html)


def test_write_report_atomic_png_and_overwrite(tmp_path, spin, spin_cals):
    out = tmp_path / "r.html"
    kw = dict(calibrations=spin_cals[:1], **_record(spin))
    steps = []
    assert write_report(out, png_dir=tmp_path / "png", progress=lambda *a: steps.append(a), **kw) == out
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert steps[0] == ("verdicts", 0, 10) and steps[-1] == ("page", 9, 10)
    pngs = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert pngs == sorted(f"{k}.png" for k in FIGURES if k != "methods")  # one method: no methods chart
    assert all((tmp_path / "png" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in pngs)
    # each PNG decodes, at the page figure's size, and is not blank: the same scene drawn through matplotlib
    from matplotlib.image import imread

    rep = render_report(**kw)
    for name in pngs:
        pixels = imread(tmp_path / "png" / name)
        fig = rep.figures[name[: -len(".png")]]
        assert pixels.shape[:2] == (fig.height_px, fig.width_px), name
        assert pixels[..., :3].std() > 0.05 and (pixels[..., :3] < 0.5).mean() > 0.002, name  # drawn: lines, text
    with pytest.raises(OutputExistsError):
        write_report(out, **kw)
    write_report(out, overwrite=True, png_dir=tmp_path / "png", **kw)
    assert not list(tmp_path.glob(".*.part"))


def test_figures_are_inline_svg_deterministic_and_well_formed(spin, spin_cals):
    """Each figure is one inline <svg> (XML, ids unique on the page, text as <text>); the same input, the same bytes."""
    import xml.etree.ElementTree as ET

    kw = dict(calibrations=spin_cals, **_record(spin), created="2026-01-01T00:00:00+00:00")
    first, second = render_report(**kw), render_report(**kw)
    assert first.html == second.html
    ids = re.findall(r'\bid="([^"]+)"', first.html)
    assert len(ids) == len(set(ids)), sorted(i for i in ids if ids.count(i) > 1)[:5]
    ns = "{http://www.w3.org/2000/svg}"
    for key, fig in first.figures.items():
        assert fig.png == b"" and fig.svg.startswith("<svg viewBox=") and fig.svg.endswith("</svg>")
        root = ET.fromstring(fig.svg.replace("<svg", '<svg xmlns="http://www.w3.org/2000/svg"', 1))
        assert root.get("viewBox") == f"0 0 {fig.width_px} {fig.height_px}"
        texts = [t.text for t in root.iter(f"{ns}text")]
        assert texts and all(t.strip() for t in texts), key
        sizes = [float(t.get("font-size")) for t in root.iter(f"{ns}text")]
        assert min(sizes) == pytest.approx(fig.notes["min_font_px"]), key  # the phone rule's number is what is drawn
        clips = [c.get("id") for c in root.iter(f"{ns}clipPath")]
        assert clips and all(c.startswith(f"{key}-c") for c in clips), key
        assert 'id="img-' + key + '"' in first.html
    # a figure's own texts: the methods' legend and titles as the browser's text, not pixels
    total = first.figures["total-field"].svg
    assert "after lm: RMSE" in html.unescape(total) and "reference F = " in total


def test_png_is_the_same_scene_drawn_by_matplotlib(spin, spin_cals):
    """``--png`` draws the page's scene: the same boxes, limits, ticks, labels, lines and colours."""
    from matplotlib import colormaps
    from matplotlib.colors import to_rgb

    from support.internals import fig_history

    rep = render_report(calibrations=spin_cals, **_record(spin))
    scene = rep.figures["convergence"].scene
    drawn = fig_history(rep.view)  # the convergence scene through matplotlib, as --png draws it
    ax, a = scene.axes[0], drawn.axes[0]
    assert tuple(drawn.get_size_inches() * 100) == pytest.approx((scene.width, scene.height))
    box = a.get_position()
    assert (box.x0 * scene.width, (1 - box.y1) * scene.height) == pytest.approx((ax.left, ax.top), abs=0.01)
    assert a.get_xlim() == pytest.approx(ax.limits("x")) and a.get_ylim() == pytest.approx(ax.limits("y"))
    assert a.get_yscale() == ax.yscale and (a.get_xlabel(), a.get_ylabel()) == (ax.xlabel, ax.ylabel)
    assert [t.get_text() for t in a.get_xticklabels()] == ax.ticks("x")[1]
    lines = [it for it in ax.items if type(it).__name__ == "Line"]
    assert len(a.get_lines()) == len(lines) + sum(type(it).__name__ == "Rule" for it in ax.items)
    for mine, theirs in zip(lines, a.get_lines()):
        np.testing.assert_allclose(theirs.get_ydata(), mine.y)
        assert to_rgb(theirs.get_color()) == pytest.approx(to_rgb(mine.color))
    assert [t.get_text() for t in a.get_legend().get_texts()] == [e.label for e in ax.legend.entries]
    # the colour maps: the coverage cells' colours are matplotlib's viridis at each cell's count
    cov = rep.figures["coverage"].scene.axes[0]
    (cells,) = [it for it in cov.items if type(it).__name__ == "Rects"]
    counts = np.array(coverage_counts(rep.view.methods[rep.selection.index].corrected)[0], dtype=float).ravel()
    counts = counts[counts >= 1]
    want = colormaps["viridis"](np.log(counts) / np.log(max(counts.max(), 2.0)))[:, :3]
    got = np.array([to_rgb(c) for c in cells.colors])
    assert np.abs(got - want).max() <= 6 / 255


def test_calibrate_report_imports_no_matplotlib(tmp_path):
    """``seamag calibrate --report`` draws its figures without importing matplotlib (issue 22: 0.35–0.5 s)."""
    import subprocess
    import sys

    csv = tmp_path / "spin.csv"
    assert main(["simulate", "paper-spin", "--duration", "120", "-o", str(csv)]) == 0
    page = tmp_path / "r.html"
    code = (
        "import sys\n"
        "from seamag.cli import main\n"
        f"rc = main(['-q', 'calibrate', {str(csv)!r}, '--reference', '37023.3', '--report', {str(page)!r}])\n"
        "print(rc, sorted(m for m in sys.modules if m.split('.')[0] == 'matplotlib'))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-800:]
    assert done.stdout.strip().splitlines()[-1] == "0 []", done.stdout[-400:]
    text = page.read_text(encoding="utf-8")
    assert text.count("<svg viewBox=") == 0 and text.count('class="fig"') >= 6  # the figures, inline


def test_parse_meta():
    assert parse_meta(["operator=me", "sensor = APS 1540", "vehicle=AUV=3"]) == {
        "vehicle": "AUV=3",
        "sensor": "APS 1540",
        "operator": "me",
    }
    with pytest.raises(UsageError):
        parse_meta(["vehicle"])


def test_cli_report(tmp_path):
    csv, cal = tmp_path / "spin.csv", tmp_path / "cal.json"
    assert main(["simulate", "paper-spin", "--duration", "120", "-o", str(csv)]) == 0
    assert main(["-q", "calibrate", str(csv), "--reference", "37023.3", "-o", str(cal)]) == 0
    out = tmp_path / "report.html"
    args = ["-q", "report", str(cal), str(cal), str(csv), "-o", str(out), "--png", str(tmp_path / "figs")]
    args += ["--table-interval", "30", "--title", "Dive 3", "--meta", "vehicle=AUV-3", "--meta", "operator=A. N."]
    assert main(args) == 0
    text = out.read_text(encoding="utf-8")
    assert "spin.csv" in text and "the same file as this report's input" in text
    assert _parse(text).rows["table1"] == 1 + 4  # 0, 30, 60, 90 s of a 120 s record
    assert "lm #2" in text and "<title>Dive 3</title>" in text
    assert "<dt>vehicle</dt><dd>AUV-3</dd>" in text and "A. N." in text
    assert f"saved as <code>{cal}</code>" in text
    assert main(args) == 2  # exists: refuses without --overwrite
    assert main(args + ["--overwrite"]) == 0
    assert main(["-q", "report", str(cal), str(csv), "-o", str(tmp_path / "x.html"), "--meta", "novalue"]) == 2


def test_calibrate_report_has_provenance_and_meta(tmp_path):
    csv, cal, rep = tmp_path / "spin.csv", tmp_path / "cal.json", tmp_path / "r.html"
    assert main(["simulate", "paper-spin", "--duration", "120", "-o", str(csv)]) == 0
    args = ["-q", "calibrate", str(csv), "--reference", "37023.3", "-o", str(cal), "--report", str(rep)]
    assert main(args) == 0  # calibrate --report: the report with its defaults
    text = rep.read_text(encoding="utf-8")
    sha = seamag.io.read_table(csv).sha256
    assert f"<code>{sha}</code>" in text and f"saved as <code>{cal}</code>" in text
    assert "not saved to a file yet" not in text and "_notes" not in text
    # the title and metadata are seamag report's: calibrate refuses them by name, the report takes them
    assert main([*args, "--overwrite", "--title", "Dive 3"]) == 2
    assert main([*args, "--overwrite", "--meta", "dive=3"]) == 2
    assert main(["-q", "report", str(cal), str(csv), "-o", str(rep), "--overwrite", "--title", "Dive 3",
                 "--meta", "dive=3"]) == 0  # fmt: skip
    text = rep.read_text(encoding="utf-8")
    assert "<title>Dive 3</title>" in text and "<dt>dive</dt><dd>3</dd>" in text
    assert f"<code>{sha}</code>" in text and f"saved as <code>{cal}</code>" in text


def test_envelope_table_and_cells():
    y = np.random.default_rng(0).normal(size=50_000)
    y[31_337] = 40.0
    x = np.arange(y.size) * 0.1
    xd, yd = envelope(x, y, buckets=500)
    assert xd.size <= 1000 and yd.max() == 40.0 and yd.min() == y.min()
    assert np.all(np.diff(xd) >= 0)
    assert list(table_indices(np.arange(0, 35, 0.1), 10.0)) == [0, 100, 200, 300]
    u = np.random.default_rng(1).normal(size=(72_000, 3))
    counts, _, _ = coverage_counts(u)
    assert counts.shape == (6, 12) and counts.min() > 0.9 * 1000 and counts.max() < 1.1 * 1000  # equal area


def test_progress_helper_quiet_and_terminal():
    class Tty(io.StringIO):
        def isatty(self):
            return True

    assert not progress_enabled(False, io.StringIO())
    assert not progress_enabled(True, Tty())
    with progress(True, "lm", total=10, stream=Tty()) as cb:
        cb(3, {"cost": 1.0})
    stream = Tty()
    with progress(False, "lm", total=5, stream=stream) as cb:
        for i in range(1, 6):
            cb(i, {"rmse": 4.2})
    with status(False, "rendering", stream=stream):
        pass
    assert progress_enabled(False, stream)


# --- the field that moves: state-column lags, the magnetometer's lag (issue 13) ------------------
@pytest.fixture(scope="module")
def state_lag_fit():
    """``thrusters``, current_2 logged 0.3 s late, its lag estimated (``--state-lag current_2=auto``)."""
    sim = seamag.simulate("thrusters", seed=3, duration_s=300, state_lag={"current_2": 0.3})
    state = {k: sim.columns[k] for k in sim.truth["state"]["names"]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(
            sim.b_raw,
            reference=sim.reference,
            state=state,
            times=sim.columns["t"],
            state_lag={"current_2": "auto", "current_3": 0.1},
        )
    return sim, cal, {"state": state, "times": sim.columns["t"]}


def _moving_axes(rep, terms):
    """The moving-field figure's panels, as the page draws them (scene axes: labels, title, items)."""
    from support.internals import fig_moving_field

    scene = fig_moving_field(rep.view, terms)
    assert scene.width == rep.figures["moving-field"].width_px  # the page's figure is this scene
    return scene.axes


def _items(ax, kind: str) -> list:
    """A scene axes' primitives of one kind (``Line``, ``Rule``, ``Span``, ``Points`` …), in drawing order."""
    return [it for it in ax.items if type(it).__name__ == kind]


def test_state_lag_report_draws_each_estimated_columns_residual_against_its_lag(state_lag_fit):
    from support.internals import lag_text, moving_caption

    sim, cal, terms = state_lag_fit
    search = cal.fit["state_lag"]["columns"]["current_2"]
    tau, std = search["lag_s"], search["lag_std_s"]
    assert search["resolvable"] and abs(tau - 0.3) < 3 * std  # the truth, within 3σ
    rep = render_report(b_raw=sim.b_raw, calibrations=[cal], reference=sim.reference, t_s=sim.columns["t"], terms=terms)
    assert "moving-field" in rep.figures
    axes = _moving_axes(rep, terms)
    assert len(axes) == 4 + 1  # residual against each current, one lag panel (current_3's lag is given: no curve)
    ax = axes[-1]
    assert ax.xlabel == "lag τ of current_2 behind the magnetometer (ms)"  # the scan spans ±1 s: in ms
    assert search["curve"]["kind"].startswith("total field")  # the calibration held at the estimates
    assert "RMS |B| − F, calibration held (nT)" == ax.ylabel.replace("\n", " ")  # in two lines where it is long
    (line,) = _items(ax, "Line")
    curve = np.column_stack([line.x, line.y])
    np.testing.assert_allclose(curve[:, 0], 1e3 * np.asarray(search["curve"]["lag_s"]))
    np.testing.assert_allclose(curve[:, 1], search["curve"]["rmse"])
    assert curve[np.argmin(curve[:, 1]), 0] == pytest.approx(1e3 * tau, abs=100.0)  # the minimum at the estimate
    (rule,) = _items(ax, "Rule")
    assert rule.axis == "x" and rule.value == pytest.approx(1e3 * tau) and rule.dash  # the estimate, dashed
    (band,) = _items(ax, "Span")  # ±2σ shaded
    assert band.lo == pytest.approx(1e3 * (tau - 2 * std), rel=1e-6) and band.hi == pytest.approx(1e3 * (tau + 2 * std))
    span = max(abs(x) for x in search["curve"]["lag_s"])
    assert ax.title == f"τ = {lag_text(tau, std, span_s=span)} (1σ)"
    cap = moving_caption(rep.view)
    assert f"lag of current_2 τ = {lag_text(tau, std, span_s=span)} (1σ)" in cap
    assert "lag of current_3 τ = 100 ms (given)" in cap and "current_1 τ" not in cap
    assert "not resolvable" not in cap
    page = html.unescape(rep.html)
    assert cap in page
    # the parameter table: each column's lag (estimated ± σ, given, none) beside its coefficients
    rows = _parameter_rows(rep.html)
    # one unit per quantity: the table's lags in the unit of their figure panel (ms for a ±1 s scan)
    assert rows["lag τ of current_2 behind the magnetometer"] == ["ms", rep_pm(1e3 * tau, 1e3 * std)]
    assert rows["lag τ of current_3 behind the magnetometer"] == ["ms", "100 (given)"]
    assert rows["lag τ of current_1 behind the magnetometer"] == ["ms", "0 (none)"]
    c, sc = cal.state["coefficients"][1][0], cal.state["std"][1][0]
    assert rows["state cx of current_2"] == ["nT per column unit", rep_pm(c, sc)]
    assert not insignificant_numbers(_visible_text(rep.html))
    # the downloads: the verdict and the selected calibration file, which keeps the curve
    p = _parse(rep.html)
    doc = json.loads(_decode(p.downloads["verdict.json"]))
    assert doc["selected"] == "lm" and doc["decision"] == rep.verdict.decision
    kept = json.loads(_decode(p.downloads["lm.cal.json"]))["fit"]["state_lag"]["columns"]["current_2"]
    assert kept["curve"] == search["curve"] and kept["lag_s"] == tau


def rep_pm(value, std):
    from support.internals import pm

    return pm(value, std)


def _parameter_rows(page: str) -> dict[str, list[str]]:
    """The parameter table as ``{row label: [unit, value per method]}`` (text, markup removed)."""
    i = page.index('id="parameters"')
    table = page[i : page.index("</table>", i)]
    rows = {}
    for row in re.findall(r"<tr>(.*?)</tr>", table, re.S):
        cells = [html.unescape(re.sub(r"<[^>]+>", "", c)) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", row, re.S)]
        rows[cells[0]] = cells[1:]
    return rows


def test_state_lag_panel_without_a_curve_or_unresolvable(state_lag_fit):
    """A file from before the curves were kept has no panel (the caption keeps τ ± σ); an unresolvable lag says so."""
    from support.internals import moving_caption

    sim, cal, terms = state_lag_fit
    info = cal.fit["state_lag"]
    old = {k: v for k, v in info["columns"]["current_2"].items() if k != "curve"}
    older = cal.with_updates(fit={**cal.fit, "state_lag": {**info, "columns": {"current_2": old}}})
    rep = render_report(b_raw=sim.b_raw, calibrations=[older], reference=sim.reference, terms=terms)
    assert len(_moving_axes(rep, terms)) == 4
    assert "lag of current_2 τ = " in moving_caption(rep.view) and "Lag panels" not in moving_caption(rep.view)
    flat = {**info["columns"]["current_2"], "resolvable": False}
    unresolved = cal.with_updates(fit={**cal.fit, "state_lag": {**info, "columns": {"current_2": flat}}})
    rep = render_report(b_raw=sim.b_raw, calibrations=[unresolved], reference=sim.reference, terms=terms)
    ax = _moving_axes(rep, terms)[-1]
    assert ax.title.endswith("— not resolvable by this record") and ax.title_color != "black"
    assert "not resolvable by this record" in moving_caption(rep.view)
    assert _parameter_rows(rep.html)["lag τ of current_2 behind the magnetometer"][1].endswith(" (not resolvable)")


def test_magnetometer_lag_panel_and_row():
    from support.internals import lag_text, moving_caption

    sim = seamag.simulate("tumble", seed=4, duration_s=120, lag_s=0.25, rate_hz=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(
            sim.b_raw,
            method="vector",
            attitude=sim.attitude,
            field_ned=sim.field_ned[0],
            times=sim.columns["t"],
            lag="auto",
        )
    lag = cal.fit["lag"]
    rep = render_report(b_raw=sim.b_raw, calibrations=[cal], reference=sim.reference, attitude=sim.attitude)
    (ax,) = _moving_axes(rep, None)
    assert ax.xlabel == "lag τ of the magnetometer behind the attitude (ms)"
    np.testing.assert_allclose(_items(ax, "Line")[0].x, 1e3 * np.asarray(lag["curve"]["lag_s"]))
    assert _items(ax, "Rule")[0].value == pytest.approx(250.0, abs=10.0)
    assert f"lag τ of the magnetometer = {lag_text(lag['lag_s'], lag['lag_std_s'])} (1σ)" in moving_caption(rep.view)
    row = _parameter_rows(rep.html)["lag τ of the magnetometer behind the attitude"]
    assert row == ["ms", rep_pm(1e3 * lag["lag_s"], 1e3 * lag["lag_std_s"])]  # as its panel


def test_temperature_terms_in_the_parameter_table():
    sim = seamag.simulate("descent", seed=1, duration_s=300)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(sim.b_raw, reference=sim.reference, temperature=sim.columns["temperature"])
    terms = {"temperature": sim.columns["temperature"]}
    rep = render_report(b_raw=sim.b_raw, calibrations=[cal], reference=sim.reference, terms=terms)
    t = cal.temperature
    rows = _parameter_rows(rep.html)
    assert rows["temperature offset drift x"] == [
        "nT/°C",
        rep_pm(t["coefficients"]["offset_drift"][0], t["std"]["offset_drift"][0]),
    ]
    assert rows["temperature scale drift z"][0] == "1/°C"
    assert rows["temperature reference T0"] == ["°C", sig(t["reference"], 3)]
    page = html.unescape(rep.html)
    assert "lag τ" not in page  # no lag was fitted or given
    assert len(_moving_axes(rep, terms)) == 1  # the residual against the temperature


# --- the convergence figure's axis ---------------------------------------------------------------
def test_convergence_words_follow_the_axis(spin, spin_cals):
    from support.internals import fig_history

    for axis, words, other in (
        ("evaluations", "candidate evaluations", "after each iteration"),
        ("iterations", "after each iteration", "candidate evaluations"),
    ):
        rep = render_report(calibrations=spin_cals, convergence_axis=axis, **_record(spin))
        assert rep.figures["convergence"].notes["axis"] == axis
        assert words in rep.html and other not in rep.html
        per = "candidate evaluation" if axis == "evaluations" else "iteration"
        assert f"<h2>Convergence per {per}</h2>" in rep.html
        fig = fig_history(rep.view, x_axis=axis)
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        ga = next(t for t in labels if t.startswith("ga"))
        assert ga.endswith(" evaluations)" if axis == "evaluations" else " iterations)"), labels
        if axis == "evaluations":
            evals = spin_cals[1].fit["history"]["evaluations"]
            assert ga == f"ga ({evals[-1]} evaluations)" and "lm (final)" in labels
            assert not any("iteration" in t for t in labels)
            assert fig.axes[0].get_xlabel() == "candidate evaluations"


def test_cli_report_convergence_axis(tmp_path):
    csv, cal = tmp_path / "spin.csv", tmp_path / "cal.json"
    assert main(["simulate", "paper-spin", "--duration", "120", "-o", str(csv)]) == 0
    assert main(["-q", "calibrate", str(csv), "--reference", "37023.3", "-o", str(cal)]) == 0
    out = tmp_path / "r.html"
    base = ["-q", "report", str(cal), str(csv), "-o", str(out), "--overwrite"]
    assert main([*base, "--convergence-axis", "evaluations"]) == 0
    text = out.read_text(encoding="utf-8")
    assert "against the cumulative number of candidate evaluations" in text and "after each iteration" not in text
    assert main(base) == 0  # default: iterations
    assert "after each iteration" in out.read_text(encoding="utf-8")
    assert main([*base, "--convergence-axis", "seconds"]) == 2  # not a choice: usage error


# --- the batch overview (issue 23: batch --report) -------------------------------------------------
@pytest.fixture(scope="module")
def batch_run(tmp_path_factory):
    """Four short tumbles of one sensor; on the last the hard iron grew by 300 nT along x (a new battery)."""
    d = tmp_path_factory.mktemp("batch")
    inputs = []
    for name, seed in (("d1", 1), ("d2", 2), ("d3", 3), ("d4", 4)):
        sim = seamag.simulate("tumble", seed=seed, duration_s=120.0)
        columns = dict(sim.columns)
        if name == "d4":
            columns["x"] = columns["x"] + 300.0  # nT on the raw x readings: h_x moves by 300 nT
        path = d / f"{name}.csv"
        seamag.io.write_table(path, columns)
        inputs.append(path)
    out, page = d / "out", d / "out" / "overview.html"
    args = ["batch", *map(str, inputs), "--out", str(out), "--site", SITE, "--date", DATE, "--workers", "1",
            "--report", str(page)]  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(args)
    assert code == 0
    return out, page, args


def test_batch_overview_has_each_dives_verdict_and_flags_the_one_that_departs(batch_run):
    from support.internals import departures

    out, page = batch_run[:2]
    text = page.read_text(encoding="utf-8")
    parsed = _parse(text)
    outside = [v for v in parsed.links if not v.startswith(("data:", "#"))]
    assert outside and all((page.parent / v).is_file() for v in outside)  # only the dives' own files, beside it
    assert all(src.startswith("data:image/png;base64,") for src in re.findall(r'<img[^>]* src="([^"]+)"', text))
    assert re.search(r'<svg id="img-dives" class="fig"[^>]*viewBox=', text) and "<img" not in text  # inline SVG
    i = text.index('id="dives"')
    rows = re.findall(r"<tr>(.*?)</tr>", text[i : text.index("</table>", i)], re.S)[1:]
    assert len(rows) == 4
    for row, name in zip(rows, ("d1", "d2", "d3", "d4")):
        cells = [html.unescape(re.sub(r"<[^>]+>", "", c)) for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)]
        cal = seamag.load_calibration(out / f"{name}.cal.json")
        assert cells[0] == name and f'href="{name}.cal.json"' in row  # the link beside the page
        assert cells[2] == assess(cal).decision.value  # the trust rule's word, as calibrate prints it
        assert cells[4] == Numbers(cal.units, 37000.0).error(cal.rmse_after)
        departs = cells[-1]
        assert bool(departs) is (name == "d4"), (name, departs)  # one sensor: only d4's hard iron moved
        if name == "d4":
            assert departs.startswith("hard iron x ") and "hard iron y" not in departs and "scale" not in departs
            assert abs(cal.offset[0] - seamag.load_calibration(out / "d1.cal.json").offset[0] - 300.0) < 3.0
    assert "1 of 4 dives depart from the others: d4 (hard iron x" in text
    assert 'id="img-dives"' in text
    # the rule on its own: a step of 40σ departs, the spread of the others does not
    assert departures(np.array([1.0, 1.1, 0.9, 1.05, 5.0]), np.full(5, 0.1)).tolist() == [False] * 4 + [True]
    assert not departures(np.array([1.0, 5.0]), np.zeros(2)).any()  # two dives: no "others"
    # a rerun (the batch resumes: every dive skipped) rewrites its own page; another file is never replaced
    args = batch_run[2]
    before = page.stat().st_mtime_ns
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args) == 0
    assert page.stat().st_mtime_ns != before and "1 of 4 dives depart" in page.read_text(encoding="utf-8")
    mine = page.parent.parent / "mine.html"
    mine.write_text("<html>my notes</html>", encoding="utf-8")
    assert main([*args[:-1], str(mine)]) == 2  # refused before any file is read
    assert mine.read_text(encoding="utf-8") == "<html>my notes</html>"


def test_methods_table_ranks_only_applicable_methods_and_greys_the_rest():
    """The real gauss recording: the stitched segmented fit has the lowest RMSE on the record, but it is
    one correction per segment, not one to apply: unranked, greyed, after the ranked ones (issue 23)."""
    survey = seamag.io.read_table(SUNSIDED)
    cals = [_calibrate(survey.b, None, m, units=survey.units) for m in ("ellipsoid-segmented", "lm", "ellipsoid")]
    rep = render_report(b_raw=survey.b, calibrations=cals, reference=None, t_s=survey.t_s)
    seg = next(m for m in rep.view.methods if m.stitched)
    assert seg.rmse < min(m.rmse for m in rep.view.methods if not m.stitched)  # the trap: lowest in-sample
    i = rep.html.index('id="comparison"')
    body = rep.html[i : rep.html.index("</table>", i)]
    rows = re.findall(r"<tr( class=\"unranked\")?><td[^>]*>([^<]*)</td><td[^>]*>(.*?)</td>", body, re.S)
    labels = [(bool(grey), rank, re.sub(r"<[^>]+>", "", name)) for grey, rank, name in rows]
    assert [r for g, r, _ in labels] == ["1", "2", "—"] and [g for g, _, _ in labels] == [False, False, True]
    assert "ellipsoid-segmented" in labels[-1][2]
    selected = rep.view.methods[rep.selection.index].label
    assert any(name.startswith(selected) and "(selected)" in name for g, r, name in labels if r != "—")
    ranked = [m for m in rep.view.methods if not m.stitched]
    assert labels[0][2].startswith(min(ranked, key=lambda m: m.rmse).label)


# --- plain words (issue 23 item 10) -------------------------------------------------------------
@pytest.fixture(scope="module")
def level_spin_methods():
    """A 20-minute level spin (three heading turns): lm, the segmented fit (every segment fails), a short GA."""
    sim = seamag.simulate("paper-spin", seed=0, duration_s=1200.0)
    cals = [
        _calibrate(sim.b_raw, sim.reference, "lm"),
        _calibrate(sim.b_raw, sim.reference, "ellipsoid-segmented"),
        _calibrate(sim.b_raw, sim.reference, "ga", population=12, iterations=5, seed=0),
    ]
    return sim, cals


def test_a_methods_problem_is_said_once_in_plain_words(level_spin_methods):
    sim, (lm, seg, ga) = level_spin_methods
    message = seg.fit["message"]
    # the three failed segments share one reason: said once, each segment's own numbers in the file
    assert message.startswith("3 of 3 segments could not be fitted") and "segments 1, 2 and 3 (rows 0–" in message
    assert message.count("nearly planar") == 1 and message.count("tilt or tumble") == 1
    assert len({s["message"] for s in seg.fit["segments"]}) == 3  # per segment, with its numbers, in the JSON
    assert "singular-value ratio" not in message and "another ellipsoid fits them almost as well" in message
    one = _calibrate(sim.b_raw, sim.reference, "ellipsoid")
    assert "singular-value ratio" not in one.fit["message"] and "data units" not in one.fit["message"]
    assert one.fit["diagnostics"]["singular_gap"] > one.fit["diagnostics"]["limits"]["max_gap"]  # the number: JSON

    rep = render_report(calibrations=[lm, seg, ga], **_record(sim))
    assert rep.verdicts[2].words.startswith("stopped short of the best fit")
    text = _visible_text(re.sub(r"<details[^>]*>.*?</details>", " ", rep.html, flags=re.S))  # folded away
    for jargon in ("optimum", "singular-value ratio", "eq. 11", "linearis", "a minimum"):
        assert jargon not in text, (jargon, re.findall(rf".{{80}}{jargon}.{{40}}", text))
    # the segmented fit's reason, once on the whole page (folded under the methods compared)
    assert _visible_text(rep.html).count("nearly planar") == 1
    assert "the misalignment is not determined" in text and "In the paper's terms" in rep.html
    ga_reason = rep.verdicts[2].reasons[0]
    assert ga_reason.startswith("its search ended at an RMSE of") and "no ± is shown for it" in ga_reason
    assert "good: converged, or a search that reached the best fit" in text  # the scorecard's threshold
