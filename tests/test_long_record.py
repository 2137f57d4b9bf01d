"""A long record (more than one chunk) is fitted on a coverage-balanced subset, then polished on all samples.

The polish stops once the next Gauss–Newton step would move the parameters by less than 0.01σ; these
tests hold its answer against the full record's own minimum (lm iterated on every sample to its
tightest stop), in units of the calibration's own σ, on an even tumble and on a record that cruised
in a few directions most of the time (issue 22).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import seamag
from support.internals import ScalarProblem, lm_module

F = 36_000.0
N = 300_000  # just over one chunk (262 144): the long-record path
TRUE_W = np.array([[1.05, 0.02, -0.01], [0.0, 0.97, 0.015], [0.0, 0.0, 1.02]])
TRUE_H = np.array([420.0, -260.0, 610.0])


def _record(seed: int, cruise: float = 0.0) -> np.ndarray:
    """Raw readings of a tumble, or (``cruise`` > 0) that share of them within ±15° of one level heading."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(N, 3))
    k = int(cruise * N)
    if k:  # level cruising: the field at headings of ±15°, dip 60°
        heading = np.radians(rng.uniform(-15.0, 15.0, k))
        dip = np.radians(60.0 + rng.normal(0.0, 2.0, k))
        u[:k] = np.column_stack([np.cos(dip) * np.cos(heading), -np.cos(dip) * np.sin(heading), np.sin(dip)])
        u = u[rng.permutation(N)]  # the cruise spread through the record, as legs between turns
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    raw = (u * F) @ np.linalg.inv(TRUE_W).T + TRUE_H
    return raw + rng.normal(scale=3.0, size=raw.shape)


def _full_minimum(b: np.ndarray, cal) -> np.ndarray:
    """θ (normalised) of lm run on every sample to its own tightest stop, from the polished answer."""
    problem = ScalarProblem(b, np.full(b.shape[0], F), cost_kind="geometric")
    r, h = np.asarray(cal.matrix), np.asarray(cal.offset)
    res = lm_module.levenberg_marquardt(problem, problem.from_data_units(r, h), ftol=1e-15, xtol=1e-14, gtol=1e-15)
    assert res.status > 0
    return res.x, problem


def _sigmas_off(cal, b) -> float:
    """Largest |polished − full minimum| over the calibration's own σ, across the 9 parameters."""
    theta_full, problem = _full_minimum(b, cal)
    mine = problem.from_data_units(np.asarray(cal.matrix), np.asarray(cal.offset))
    r_full, h_full = problem.to_data_units(theta_full)
    _, h_mine = problem.to_data_units(mine)
    upper = np.triu_indices(3)
    std = np.concatenate([np.asarray(cal.uncertainty["matrix_std"])[upper], cal.uncertainty["offset_std"]])
    delta = np.concatenate([(np.asarray(cal.matrix) - r_full)[upper], h_mine - h_full])
    return float(np.max(np.abs(delta) / std))


@pytest.mark.parametrize("cruise", [0.0, 0.95], ids=["tumble", "uneven coverage"])
def test_polished_long_record_is_the_full_minimum(cruise):
    b = _record(3, cruise)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(b, reference=F)
    assert cal.fit["status"] > 0
    assert cal.fit["subset_samples"] <= 16_384
    # at most two passes over the whole record after the subset: its start, and one polished step or two
    phases = cal.fit["history"]["phase"]
    assert 1 <= phases.count("full") <= 2
    assert _sigmas_off(cal, b) < 0.01
    # and the correction is the truth's to its σ
    std_h = np.asarray(cal.uncertainty["offset_std"])
    assert np.all(np.abs(np.asarray(cal.offset) - TRUE_H) < 5 * std_h)


def test_uneven_coverage_subset_holds_every_visited_direction():
    from support.internals import balanced_rows, cell_of

    rng = np.random.default_rng(0)
    v = np.tile([[1.0, 0.0, 0.2]], (10_000, 1)) + rng.normal(scale=0.01, size=(10_000, 3))
    w = rng.normal(size=(300, 3))  # a short tumble among a long cruise
    both = np.vstack([v, w])
    rows = balanced_rows(both, 1_000)
    assert rows.size <= 1_000 and np.all(np.diff(rows) > 0)
    visited = set(cell_of(both).tolist())
    assert set(cell_of(both[rows]).tolist()) == visited  # every visited cell has its share
    # the cruise's own cell is cut to the equal share; the tumble keeps (nearly) all its samples
    assert np.count_nonzero(rows >= 10_000) >= 0.9 * 300 - 1


def test_score_sums_by_columns_are_the_row_sums():
    from support.internals import ScoreBlocks

    rng = np.random.default_rng(1)
    n = 70_001
    g = rng.normal(size=(n, 9))
    by_rows, by_columns = ScoreBlocks(n, 9, max_blocks=64), ScoreBlocks(n, 9, max_blocks=64)
    for i in range(0, n, 8_192):
        by_rows.add(g[i : i + 8_192])
        by_columns.add_transposed(np.ascontiguousarray(g[i : i + 8_192].T))
    assert by_columns.complete
    np.testing.assert_allclose(by_columns.sums, by_rows.sums, rtol=1e-12, atol=1e-12)


def test_median_without_a_copy_is_numpy_s():
    from support.internals import median_of

    rng = np.random.default_rng(2)
    for n in (1, 2, 3, 10, 11, 1_000, 1_001):
        x = np.round(rng.normal(size=n), 1)  # ties too
        before = x.copy()
        assert median_of(x) == np.median(x)
        np.testing.assert_array_equal(x, before)  # the caller's array is left as it was
    assert median_of(np.broadcast_to(7.5, (1_000,))) == 7.5


@pytest.mark.parametrize("with_times", [False, True], ids=["white", "with the reference's variation"])
def test_the_polish_s_score_sums_are_the_finish_s_own(monkeypatch, with_times):
    # lm's last pass over the record gathers the HAC score sums (and the variation's loadings); the
    # covariance from them is the one the finish's own pass over the record gives at the same θ
    b = _record(5)
    kw = {"times": np.arange(N) * 0.1} if with_times else {}  # 10 Hz: the variation prior applies
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gathered = seamag.calibrate(b, reference=F, **kw)
        monkeypatch.setattr(seamag.LMCalibrator, "_score_collector", lambda self, problem, free: None)
        own = seamag.calibrate(b, reference=F, **kw)
    np.testing.assert_array_equal(gathered.offset, own.offset)
    cov_g, cov_o = (np.asarray(c.uncertainty["covariance"]) for c in (gathered, own))
    np.testing.assert_allclose(cov_g, cov_o, rtol=1e-8, atol=1e-8 * np.abs(cov_o).max())
    assert gathered.uncertainty["correlation_factor"] == pytest.approx(own.uncertainty["correlation_factor"], rel=1e-8)


def test_the_model_check_reuses_the_fit_s_own_errors():
    # a long plain fit keeps |B_cal| − F (its spike test's); the model check takes them instead of
    # correcting the record again, and finds what it finds from its own correction, to rounding
    from support.internals import check_against_data, estimate

    b = _record(6)
    kept: list = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = estimate(b, F, errors_out=kept)
        assert len(kept) == 1 and kept[0].shape == (N,)
        np.testing.assert_allclose(kept[0], np.linalg.norm(cal.apply(b), axis=1) - F, rtol=0, atol=1e-9)
        reused = check_against_data(cal, b, reference=F, residual=kept[0]).metrics["model_check"]
        own = check_against_data(cal, b, reference=F).metrics["model_check"]
    for key in ("rmse", "ratio", "predicted_std", "autocorrelation", "n_effective"):
        assert reused[key] == pytest.approx(own[key], rel=1e-9), key
    assert [f["code"] for f in reused.get("findings") or []] == [f["code"] for f in own.get("findings") or []]
    # a record of one chunk keeps none: its check corrects the record itself, as before
    short: list = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        estimate(b[:50_000], F, errors_out=short)
    assert short == []


def test_a_real_recording_repeated_past_one_chunk_has_the_recording_s_own_minimum():
    # the sunsided HMC5883L full-sphere recording (tests/data, its README and licence) repeated 33
    # times: the repeated record's cost is 33 times the recording's, so its minimum is the recording's
    # own, which the long-record path (subset, polish) must find to well under its σ
    from pathlib import Path

    one = np.loadtxt(Path(__file__).parent / "data" / "sunsided_hmc5883l_full_sphere" / "mag.csv", delimiter=",",
                     skiprows=1)[:, 1:4]  # fmt: skip
    many = np.tile(one, (33, 1))
    assert many.shape[0] > 262_144
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        alone = seamag.calibrate(one)  # no reference: shape and offset (as the CLI without --site)
        repeated = seamag.calibrate(many)
    assert repeated.fit["subset_samples"] > 0 and repeated.fit["history"]["phase"].count("full") <= 2
    std = np.asarray(repeated.uncertainty["offset_std"])
    assert np.all(np.abs(np.asarray(repeated.offset) - np.asarray(alone.offset)) < 0.01 * std)
    assert repeated.rmse_after == pytest.approx(alone.rmse_after, rel=1e-6)


@pytest.mark.parametrize("scenario", ["paper-spin", "level-spin"])
def test_a_long_single_axis_record_has_its_short_record_s_minimum(scenario):
    # a spin (no subset: its valley is walked on all samples) repeated 27 times past one chunk: the
    # repeated cost is 27 times the short record's, so the minimum and the chosen offset root are its own
    sim = seamag.simulate(scenario, seed=2, duration_s=1000)
    ref = float(np.mean(sim.reference)) if np.ndim(sim.reference) else sim.reference
    many = np.tile(sim.b_raw, (27, 1))
    assert many.shape[0] > 262_144
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        short = seamag.calibrate(sim.b_raw, ref)
        long = seamag.calibrate(many, ref)
    assert long.fit["status"] > 0
    std = np.asarray(long.uncertainty["offset_std"])
    assert np.all(np.abs(np.asarray(long.offset) - np.asarray(short.offset)) < 0.01 * std)
    resolved = [c.identifiability.get("ambiguity", {}).get("resolved_by") for c in (short, long)]
    assert resolved[0] == resolved[1] and resolved[0] is not None
    assert long.fit.get("anchored") == short.fit.get("anchored")
