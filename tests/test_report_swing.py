"""The compass swing table recovers a known heading deviation (a level spin built from the forward model).

Truth: the deviation a sensor with known errors shows, computed without noise from eq. (1)
(``seamag._model.forward_model``) at every degree of heading, projected on the five terms
A + B sin ψ + C cos ψ + D sin 2ψ + E cos 2ψ by least squares. The swing table is fitted to a
noisy level spin of the same sensor, with the attitude's (true) heading and the declination
of the field vector, and must give the same coefficients. For a hard iron alone the classic
first-order relations hold as well (Bowditch, ch. 6): B = p_x/H and C = p_y/H in radians,
with p the offset the hard iron puts on the readings and H the horizontal field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import seamag
from seamag import correction_from_error_model, forward_model, ned_to_body, soft_iron_matrix
from seamag.errors import IdentifiabilityWarning
from seamag.report import render_report
from support.internals import compass_heading, fit_deviation, swing_table, wrap180

FIELD_NED = np.array([19_000.0, 3_500.0, 31_000.0])  # nT; declination 10.4° east
DECLINATION = math.degrees(math.atan2(FIELD_NED[1], FIELD_NED[0]))
H = math.hypot(FIELD_NED[0], FIELD_NED[1])


def _level_spin(a_soft, h_hard, *, n=7200, turns=2, noise=3.0, seed=0):
    heading = np.linspace(0.0, 360.0 * turns, n, endpoint=False) % 360.0
    zeros = np.zeros(n)
    b_true = ned_to_body(FIELD_NED, zeros, zeros, heading)
    rng = np.random.default_rng(seed)
    raw = forward_model(b_true, a_soft, h_hard, noise=rng.normal(0.0, noise, (n, 3)))
    return raw, np.column_stack([zeros, zeros, heading])


def _true_coefficients(a_soft, h_hard):
    psi = np.arange(0.0, 360.0, 1.0)
    zeros = np.zeros(psi.size)
    raw = forward_model(ned_to_body(FIELD_NED, zeros, zeros, psi), a_soft, h_hard)
    magnetic = np.mod(psi - DECLINATION, 360.0)
    fit = fit_deviation(magnetic, wrap180(magnetic - compass_heading(raw)))
    return fit.coefficients


SENSORS = {
    "hard iron": (np.eye(3), np.array([150.0, -220.0, 400.0])),
    "paper's errors": (
        soft_iron_matrix([1.2, -1.4, 0.3], [1.2, 1.4, 0.3], [1.12, 1.01, 0.96]),
        np.array([420.0, -260.0, 610.0]),
    ),
}


@pytest.mark.parametrize("name", list(SENSORS))
def test_swing_table_recovers_the_deviation_coefficients(name):
    a_soft, h_hard = SENSORS[name]
    raw, attitude = _level_spin(a_soft, h_hard)
    w, h = correction_from_error_model(a_soft, h_hard)
    corrected = (raw - h) @ w.T
    sw = swing_table(raw, corrected, attitude=attitude, field_ned=FIELD_NED)
    assert sw is not None and abs(sw.declination_deg - DECLINATION) < 1e-9
    truth = _true_coefficients(a_soft, h_hard)
    got = sw.fit_before.coefficients
    assert np.max(np.abs(got - truth)) < 0.01, (got, truth)  # degrees; noise 3 nT on 19 000 nT
    assert np.all(np.abs(got - truth) < 5 * sw.fit_before.std + 1e-3)  # and within its own ±
    # The true correction removes the deviation.
    assert sw.fit_after.max_abs < 0.02 and np.max(np.abs(sw.after)) < 0.05
    assert list(sw.headings) == list(np.arange(0.0, 360.0, 15.0)) and sw.counts.sum() == raw.shape[0]
    if name == "hard iron":
        p = 2.0 * h_hard  # A_soft = I: the readings carry H_e + 2·H_hard
        b_expected, c_expected = math.degrees(p[0] / H), math.degrees(p[1] / H)
        assert got[1] == pytest.approx(b_expected, rel=0.03) and got[2] == pytest.approx(c_expected, rel=0.03)
        assert max(abs(got[0]), abs(got[3]), abs(got[4])) < 0.1  # second order: (p/H)² rad


def test_swing_table_in_the_report():
    """The report's table and coefficients are those of swing_table on the selected calibration."""
    a_soft, h_hard = SENSORS["paper's errors"]
    raw, attitude = _level_spin(a_soft, h_hard, n=1800, turns=1)
    with pytest.warns(Warning):
        cal = seamag.calibrate(raw, reference=float(np.linalg.norm(FIELD_NED)))
    ref = {**cal.reference, "field_ned": FIELD_NED.tolist()}
    cal = cal.with_updates(reference=ref)
    t = np.arange(raw.shape[0]) * 0.1
    rep = render_report(b_raw=raw, calibrations=[cal], reference=ref["total"], t_s=t, attitude=attitude)
    assert rep.swing is not None and "heading-deviation" in rep.figures
    direct = swing_table(raw, cal.apply(raw), attitude=attitude, field_ned=FIELD_NED)
    assert np.allclose(rep.swing.fit_before.coefficients, direct.fit_before.coefficients)
    assert 'id="swing"' in rep.html and 'id="swing-coefficients"' in rep.html
    assert ">000<" in rep.html and ">345<" in rep.html  # compass headings, three digits


def test_level_spin_without_attitude_uses_the_calibrations_heading():
    a_soft, h_hard = SENSORS["hard iron"]
    raw, _ = _level_spin(a_soft, h_hard, n=1800, turns=1)
    w, h = correction_from_error_model(a_soft, h_hard)
    sw = swing_table(raw, (raw - h) @ w.T)
    assert sw is not None and not sw.has_after and "own heading" in sw.reference
    p = 2.0 * h_hard
    assert sw.fit_before.coefficients[1] == pytest.approx(math.degrees(p[0] / H), rel=0.03)
    # A tumble without attitude has no heading reference: no table.
    tumble = seamag.simulate("tumble", seed=0, duration_s=60.0)
    assert swing_table(tumble.b_raw, tumble.b_raw) is None


# --- the curve and its maximum only where the record has samples (issue 23) ---------------------------------
def test_deviation_fit_is_drawn_and_maximised_only_over_visited_headings():
    """Headings 0–130° and 345–360° only (as BROAD trial 02): no curve, no maximum over the 215° without samples."""
    from support.internals import fig_heading_deviation, visited_headings

    rng = np.random.default_rng(3)
    psi = np.concatenate([rng.uniform(0.0, 130.0, 3000), rng.uniform(345.0, 360.0, 400)])
    truth = 1.0 - 6.0 * np.sin(np.radians(psi)) + 0.5 * np.cos(np.radians(2 * psi))  # 7.5° at 270°: unvisited
    fit = fit_deviation(psi, truth + rng.normal(0.0, 0.05, psi.size))
    visited = visited_headings(psi)
    assert visited[:138].all() and visited[338:].all() and not visited[138:338].any()  # ±7.5° around the samples
    assert fit.visited_deg == visited.sum() == 138 + 22
    grid = np.arange(0.0, 360.0, 1.0)
    expected = np.max(np.abs(fit(grid)[visited]))
    assert fit.max_abs == pytest.approx(expected) and fit.max_abs < np.max(np.abs(fit(grid))) - 0.5
    assert np.isnan(fit.on_visited(grid)[~visited]).all() and np.isfinite(fit.on_visited(grid)[visited]).all()
    # the figure: the A–E curve has no point over an unvisited heading; the gap is shaded
    sim = seamag.simulate("level-spin", seed=1, duration_s=120.0)
    with pytest.warns(IdentifiabilityWarning):  # a level spin: said, and beside the point here
        cal = seamag.calibrate(sim.b_raw, reference=sim.reference)
    keep = np.isin(np.floor(np.mod(sim.attitude[:, 2], 360.0)), np.flatnonzero(visited_headings(np.r_[0:131, 345:360])))
    rep = render_report(b_raw=sim.b_raw[keep], calibrations=[cal], reference=sim.reference[keep],
                        attitude=sim.attitude[keep], t_s=sim.columns["t"][keep])  # fmt: skip
    sw = rep.swing
    assert sw is not None and sw.fit_before.visited_deg < 200
    from support.internals import FigureContext, Numbers

    ctx = FigureContext(rep.view, rep.view.methods[0], {}, Numbers("nT", 37000.0), sw)
    ax = fig_heading_deviation(ctx).axes[0]
    unvisited = ~sw.fit_before.visited
    curves = [it for it in ax.items if type(it).__name__ == "Line"]
    assert curves, "the A–E fits are drawn"
    for line in curves:  # the fitted curves (the zero line is a rule)
        k = np.mod(np.round(line.x).astype(int), 360)
        assert np.isnan(line.y[unvisited[k]]).all() and np.isfinite(line.y[~unvisited[k]]).any()
    assert any(type(it).__name__ == "Span" for it in ax.items), "the unvisited headings are shaded"
    line = rep.verdict.heading["text"]
    assert f"over the {sw.fit_before.visited_deg:.0f}° of headings visited" in line
    assert "does not determine the sensor's rotation" in line and "--method vector" in line


def test_broad_trial02_deviation_maximum_over_its_visited_headings_only():
    """BROAD trial 02 (real, tests/data/broad_trial02): headings 0–150° and 330–360°; the maximum and the
    heading line keep to them (issue 23: the curve reached −69° at 225°, where there is no sample)."""
    pytest.importorskip("h5py")
    import sys
    from pathlib import Path

    root = Path(__file__).parents[1]
    sys.path.insert(0, str(root / "tools"))
    try:
        from broad_to_csv import read_broad
    finally:
        sys.path.pop(0)
    data = read_broad(next((root / "tests" / "data" / "broad_trial02").glob("*.hdf5")))
    pick = slice(None, None, 10)
    b, att, t = data["mag"][pick], data["attitude"][pick], data["t"][pick]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(b, units="uT")
    rep = render_report(b_raw=b, calibrations=[cal], reference=None, attitude=att, t_s=t)
    sw = rep.swing
    assert sw is not None and sw.fit_before.visited_deg < 220
    grid = np.arange(0.0, 360.0, 1.0)
    for fit in (sw.fit_before, sw.fit_after):
        assert fit.max_abs == pytest.approx(np.max(np.abs(fit(grid)[fit.visited])))
    assert f"over the {sw.fit_before.visited_deg:.0f}° of headings visited" in rep.verdict.heading["text"]
    assert "(shaded: no samples, so no curve and no maximum there)" in rep.html
    # units as a reader expects them: µT on the page (the files and their column names keep "uT")
    import re

    shown = re.sub(r"<(pre|code)\b.*?</\1>", "", re.sub(r'(src|href)="data:[^"]*"', "", rep.html), flags=re.S)
    assert "µT" in shown and not re.search(r"\buT\b", shown)


def test_heading_line_of_a_vector_fit_says_the_rotation_is_determined():
    """With attitude and the field vector the vector fit sees the rotation: no remedy, the deviation it leaves."""
    import warnings

    sim = seamag.simulate("tumble", seed=3, duration_s=120.0)
    fned = np.asarray(sim.field_ned)[0] if np.ndim(sim.field_ned) == 2 else np.asarray(sim.field_ned)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(sim.b_raw, method="vector", attitude=sim.attitude, field_ned=fned)
    rep = render_report(b_raw=sim.b_raw, calibrations=[cal], reference=sim.reference, attitude=sim.attitude,
                        t_s=sim.columns["t"], field_ned=fned)  # fmt: skip
    line = rep.verdict.heading
    assert (
        line["determined"] and not line["remedy"] and "the vector fit determines the sensor's rotation" in line["text"]
    )
    assert line["rms_deg"] < 0.2 * line["before_rms_deg"]  # the rotation corrected: far below the raw deviation
    assert not any("if the compass heading matters" in s for s in rep.verdict.next_steps)
