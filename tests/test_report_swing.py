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
from seamag._attitude import ned_to_body
from seamag._model import correction_from_error_model, forward_model, soft_iron_matrix
from seamag.report import render_report
from seamag.report._swing import compass_heading, fit_deviation, swing_table, wrap180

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
