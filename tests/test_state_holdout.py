"""Held-out time blocks and the prior with the vehicle's moving field (state, temperature, lag).

Every record here is synthetic, seeded, of known truth (seamag's simulator, per-axis white
noise 1.5 nT for ``thrusters``/``descent``, 3 nT for ``tumble``). docs/moving_field.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import seamag

CURRENTS = ["current_1", "current_2", "current_3", "current_4"]


@pytest.fixture(scope="module")
def thrusters():
    return seamag.simulate("thrusters", seed=1)  # 1200 s at 10 Hz, four thruster currents


@pytest.fixture(scope="module")
def descent():
    return seamag.simulate("descent", seed=1, duration_s=900)  # the sensor cools on the way down


def _state(sim):
    return {c: sim.columns[c] for c in CURRENTS}


def _cli(capsys, *args):
    from seamag.cli import main

    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


# --------------------------------------------------------------------------- holdout


def test_holdout_fits_each_block_with_the_state_terms(thrusters):
    noise = thrusters.truth["noise_nt"]
    res = seamag.holdout_check(thrusters.b_raw, thrusters.reference, blocks=5, state=_state(thrusters))
    assert res.failed == () and res.n_scored == 5
    assert abs(res.rmse / noise - 1.0) < 0.15
    assert res.optimism < 1.1
    # Without the terms each block's fit leaves the currents' fields: far above the noise floor.
    bare = seamag.holdout_check(thrusters.b_raw, thrusters.reference, blocks=5)
    assert bare.rmse > 20 * noise


def test_holdout_fits_each_block_with_the_temperature_drift(descent):
    noise = descent.truth["noise_nt"]
    temp = descent.columns["temperature"]
    res = seamag.holdout_check(descent.b_raw, descent.reference, blocks=5, temperature=temp)
    assert res.failed == ()
    # The first and last blocks are outside the training blocks' temperatures: extrapolated drift.
    assert abs(res.rmse / noise - 1.0) < 0.15
    assert max(b.rmse for b in res.blocks) < 1.15 * noise
    bare = seamag.holdout_check(descent.b_raw, descent.reference, blocks=5)
    assert bare.rmse > 10 * noise


def test_holdout_vector_method_with_the_lag():
    sim = seamag.simulate("tumble", seed=1, duration_s=300, lag_s=0.25)
    floor = np.sqrt(3) * sim.truth["noise_nt"]
    common = dict(method="vector", blocks=4, attitude=sim.attitude, field_ned=sim.field_ned[0])
    res = seamag.holdout_check(sim.b_raw, sim.reference, times=sim.columns["t"], lag="auto", **common)
    assert res.failed == ()
    assert abs(res.vector_rmse / floor - 1.0) < 0.15
    bare = seamag.holdout_check(sim.b_raw, sim.reference, **common)
    assert bare.vector_rmse > 20 * floor


def test_holdout_term_columns_must_have_one_value_per_reading(thrusters):
    with pytest.raises(seamag.errors.InputDataError, match="current_1"):
        seamag.holdout_check(
            thrusters.b_raw, thrusters.reference, blocks=3, state={"current_1": thrusters.columns["current_1"][:-1]}
        )


def test_cli_holdout_with_state_and_temperature(tmp_path, capsys):
    thr, desc = tmp_path / "thr.csv", tmp_path / "desc.csv"
    assert _cli(capsys, "simulate", "thrusters", "-o", thr, "--seed", 1, "--truth", tmp_path / "t.json")[0] == 0
    truth = json.loads((tmp_path / "t.json").read_text())
    noise, ref = truth["noise_nt"], truth["total_field_mean"]
    cols = ",".join(CURRENTS)
    code, out, err = _cli(capsys, "calibrate", thr, "--reference", ref, "--state", cols, "--holdout", 5, "--json")
    assert code == 0, err
    held = json.loads(out)["holdout"]
    assert held["n_scored"] == 5 and abs(held["rmse"] / noise - 1.0) < 0.15
    code, out, err = _cli(capsys, "calibrate", thr, "--reference", ref, "--holdout", 5, "--json")
    assert code == 0, err
    assert json.loads(out)["holdout"]["rmse"] > 20 * noise

    assert _cli(capsys, "simulate", "descent", "-o", desc, "--seed", 1, "--duration", 900)[0] == 0
    args = ("calibrate", desc, "--igrf-track", "--date", "2019-01-01", "--holdout", 5, "--json")
    code, out, err = _cli(capsys, *args, "--temperature", "temperature")
    assert code == 0, err
    held = json.loads(out)["holdout"]
    assert held["failed"] == [] and abs(held["rmse"] / noise - 1.0) < 0.15
    code, out, err = _cli(capsys, *args)
    assert code == 0, err
    assert json.loads(out)["holdout"]["rmse"] > 10 * noise


# --------------------------------------------------------------------------- prior


@pytest.fixture(scope="module")
def tumble_prior():
    tumble = seamag.simulate("tumble", seed=1, duration_s=300)  # the same sensor, turned through every direction
    return seamag.calibrate(tumble.b_raw, tumble.reference)


def test_prior_with_state_terms_is_the_posterior(thrusters, tumble_prior):
    plain = seamag.calibrate(thrusters.b_raw, thrusters.reference, state=_state(thrusters))
    cal = seamag.calibrate(thrusters.b_raw, thrusters.reference, state=_state(thrusters), prior=tumble_prior)
    assert cal.success and cal.fit["prior"] == "calibration"
    truth = thrusters.truth
    coef, std = np.array(cal.state["coefficients"]), np.array(cal.state["std"])
    assert np.all(np.abs(coef - np.array(truth["state"]["coefficients"])) < 3 * std)
    off_std = np.asarray(cal.uncertainty["offset_std"])
    assert np.all(np.abs(cal.offset - np.array(truth["h"])) < 3 * off_std)
    # The prior tightens the nine core parameters (a tumble determines the z offset the thrusters leave weak)…
    assert np.all(off_std < np.asarray(plain.uncertainty["offset_std"]))
    diag = np.diag(np.asarray(cal.uncertainty["matrix_std"]))
    assert np.all(diag < np.diag(np.asarray(plain.uncertainty["matrix_std"])))
    # …and carries none on the state terms: their σ shrink only through their correlation with the
    # core parameters (by up to 16 % here), never to the prior's size.
    ratio = std / np.array(plain.state["std"])
    assert np.all(ratio <= 1.0 + 1e-9) and np.all(ratio > 0.7)


def test_prior_fitted_with_state_terms_gives_its_core_parameters(thrusters):
    first = seamag.calibrate(thrusters.b_raw, thrusters.reference, state=_state(thrusters))
    held = seamag.simulate("thrusters", seed=2, duration_s=300)
    cal = seamag.calibrate(held.b_raw, held.reference, state=_state(held), prior=first)
    assert cal.success
    assert np.all(np.abs(cal.offset - np.array(held.truth["h"])) < 3 * np.asarray(cal.uncertainty["offset_std"]))


def test_tolerances_with_temperature_terms(descent):
    temp = descent.columns["temperature"]
    cal = seamag.calibrate(
        descent.b_raw, descent.reference, temperature=temp, tolerances={"scale": 0.2, "offset": 3000.0}
    )
    assert cal.success and cal.fit["prior"] == "tolerances"
    drift = np.array(cal.temperature["coefficients"]["offset_drift"])
    sigma = np.array(cal.temperature["std"]["offset_drift"])
    truth = np.array(descent.truth["temperature"]["offset_drift"])
    assert np.all(np.abs(drift - truth) < 3 * sigma)


def test_cli_prior_with_state(tmp_path, capsys, tumble_prior):
    thr, prior = tmp_path / "thr.csv", tmp_path / "prior.json"
    tumble_prior.save(prior)
    assert _cli(capsys, "simulate", "thrusters", "-o", thr, "--seed", 1, "--duration", 600)[0] == 0
    code, out, err = _cli(
        capsys, "calibrate", thr, "--reference", 37023, "--state", ",".join(CURRENTS), "--prior", prior, "--json"
    )
    assert code == 0, err
    doc = json.loads(out)
    assert doc["fit"]["prior"] == "calibration" and doc["state"]["names"] == CURRENTS
