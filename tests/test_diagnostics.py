"""The model-check diagnostics (issue 19) on synthetic records with known truth.

Every record is made here: a tumbling vehicle (heading turning once a minute, pitch ±50° and roll
±40° at incommensurate periods) in a field of 49 260 nT, a known correction W, h, and white noise of
3 nT per axis at 10 Hz unless a test says otherwise. A disturbance is added to the readings (a
hard-iron step) or to the residual of the true correction (drift, a column's field, a heading
harmonic), so each test knows what the check must find.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

import seamag
from seamag.diagnostics import (
    CODES,
    Finding,
    ModelCheck,
    NoiseLevel,
    check_model,
    find_saturation,
    gain_change,
    gain_finding,
    is_clock_like,
    noise_level,
    predicted_residual_std,
    reference_check,
)

W_TRUE = np.array([[1.02, 0.01, -0.02], [0.0, 0.97, 0.015], [0.0, 0.0, 1.04]])
H_TRUE = np.array([300.0, -150.0, 420.0])
FIELD_NED = np.array([20_000.0, 1_000.0, 45_000.0])
F_TRUE = float(np.linalg.norm(FIELD_NED))


def _c_nb(att_deg: np.ndarray) -> np.ndarray:
    """Body-to-NED rotations, Z-Y-X (docs/conventions.md), (n, 3, 3)."""
    r, p, y = np.deg2rad(att_deg).T
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    c = np.empty((len(r), 3, 3))
    c[:, 0] = np.c_[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr]
    c[:, 1] = np.c_[sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr]
    c[:, 2] = np.c_[-sp, cp * sr, cp * cr]
    return c


def tumble(n: int, seed: int, *, dt: float = 0.1, sigma: float = 3.0, step_at: float | None = None, step=None):
    """A tumble record: readings, the true correction's residual and corrected vectors, attitude."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    att = np.c_[40 * np.sin(2 * np.pi * t / 41 + 1), 50 * np.sin(2 * np.pi * t / 97), (360 * t / 60) % 360]
    body = np.einsum("nji,j->ni", _c_nb(att), FIELD_NED)
    raw = np.linalg.solve(W_TRUE, body.T).T + H_TRUE + rng.normal(0, sigma, (n, 3))
    if step_at is not None:
        raw[t >= step_at] += step
    corrected = (raw - H_TRUE) @ W_TRUE.T
    residual = np.linalg.norm(corrected, axis=1) - F_TRUE
    return {"t": t, "att": att, "raw": raw, "corrected": corrected, "residual": residual, "rng": rng}


def check(d: dict, residual=None, *, matrix=W_TRUE, corrected=None, **kw) -> ModelCheck:
    """check_model on a record with the true correction (9 parameters), time and attitude."""
    kw.setdefault("t_s", d["t"])
    kw.setdefault("attitude", d["att"])
    return check_model(
        d["residual"] if residual is None else residual,
        corrected=d["corrected"] if corrected is None else corrected,
        raw=d["raw"],
        matrix=matrix,
        noise=noise_level(d["raw"]),
        n_parameters=9,
        **kw,
    )


def unit(d: dict) -> np.ndarray:
    return d["corrected"] / np.linalg.norm(d["corrected"], axis=1, keepdims=True)


# --- the noise level -------------------------------------------------------------------------


def test_noise_level_recovers_sigma_on_a_rotating_signal():
    d = tumble(6000, 0)
    est = noise_level(d["raw"])
    assert est.source == "readings" and est.reliable, est.reason
    np.testing.assert_allclose(est.std, 3.0, rtol=0.05)
    assert all(k >= 2 for k in est.order)  # the rotation enters the first differences


def test_noise_level_given_nan_rows_and_too_few_samples():
    given = noise_level(np.zeros((5, 3)), given=[1.0, 2.0, 3.0])
    assert given.source == "given" and given.reliable and list(given.std) == [1.0, 2.0, 3.0]
    d = tumble(3000, 1)
    raw = d["raw"].copy()
    raw[::50, 1] = np.nan
    raw[1::97] = np.nan
    est = noise_level(raw)
    assert est.reliable and np.all(np.isfinite(est.std))
    np.testing.assert_allclose(est.std, 3.0, rtol=0.06)
    few = noise_level(d["raw"][:12])
    assert not few.reliable and "12 finite rows" in few.reason
    with pytest.raises(seamag.errors.UsageError, match="positive"):
        noise_level(raw, given=-1.0)


def test_noise_level_sparse_samples_are_an_upper_bound():
    d = tumble(600, 2, dt=3.0)  # 3 s between samples: the tumble dominates every order
    est = noise_level(d["raw"])
    assert not est.reliable and est.upper_bound and "sparse" in est.reason
    assert np.all(est.std > 3.0)


def test_noise_level_filtered_noise_is_not_reliable():
    rng = np.random.default_rng(3)
    e = rng.normal(0, 3.0, (6003, 3))
    filtered = (e[:-3] + e[1:-2] + e[2:-1] + e[3:]) / 2  # a 4-sample moving sum: coloured noise
    est = noise_level(tumble(6000, 3, sigma=0.0)["raw"] + filtered)
    assert not est.reliable and "not white" in est.reason


def test_held_and_interpolated_readings():
    d = tumble(6000, 18)
    held = np.repeat(d["raw"][::3], 3, axis=0)  # a sensor at a third of the log's rate, held
    est = noise_level(held)
    assert "rows repeat" in est.reason and np.all(np.abs(est.std / 3.0 - 1) < 0.1)
    fine = np.arange(0, 2000, 1 / 3)
    interp = np.column_stack([np.interp(fine, np.arange(2000), d["raw"][:2000, j]) for j in range(3)])
    est = noise_level(interp)  # linearly interpolated between updates: no estimate
    assert not est.reliable and "interpolated" in est.reason and np.all(np.isnan(est.std))


def test_quantised_readings_get_the_quantisation_floor():
    d = tumble(4000, 4, sigma=0.05)
    est = noise_level(np.round(d["raw"] / 10.0) * 10.0)  # 10 nT steps, noise far below
    assert np.all(est.std >= 10 / math.sqrt(12) * 0.99)


def test_predicted_residual_std_is_the_projected_noise():
    assert predicted_residual_std(3.0, np.eye(3), [[0, 0, 5.0]]) == pytest.approx(3.0)
    # only z is noisy and the field lies along z: the whole of it enters |B|
    assert predicted_residual_std([0, 0, 2.0], 2 * np.eye(3), [[0, 0, 1.0]]) == pytest.approx(4.0)
    assert predicted_residual_std([0, 0, 2.0], np.eye(3), [[1.0, 0, 0]]) == pytest.approx(0.0)


# --- white noise: nothing found --------------------------------------------------------------


def test_white_noise_after_a_real_fit_gives_no_finding():
    d = tumble(6000, 5)
    cal = seamag.calibrate(d["raw"], reference=F_TRUE, method="lm")
    corrected = cal.apply(d["raw"])
    residual = np.linalg.norm(corrected, axis=1) - F_TRUE
    mc = check(d, residual, matrix=cal.matrix, corrected=corrected)
    assert mc.findings == (), [f.message for f in mc.findings]
    assert mc.ratio == pytest.approx(1.0, abs=0.1)
    assert mc.predicted_std == pytest.approx(3.0, rel=0.1)
    assert mc.n_effective > 0.5 * 6000


def test_false_positive_rate_on_white_noise():
    """50 seeds, 2 000–36 000 samples: at 10⁻³ family-wise, one finding in 50 would already be rare."""
    fired = []
    for seed in range(50):
        n = (2000, 5000, 12000, 36000)[seed % 4]
        d = tumble(n, 100 + seed)
        cols = {"current_1": d["rng"].normal(0, 1, n), "throttle": np.cumsum(d["rng"].normal(0, 0.1, n))}
        mc = check(d, columns=cols)
        fired += [(seed, f.code) for f in mc.findings]
        assert 0.93 < mc.ratio < 1.07
    assert len(fired) <= 1, fired


# --- each disturbance is found ---------------------------------------------------------------


@pytest.mark.parametrize("amplitude", [5.0, 20.0])
def test_diurnal_variation_is_a_time_drift(amplitude):
    d = tumble(36000, 6, dt=0.2)  # two hours at 5 Hz
    drift = amplitude * np.sin(2 * np.pi * d["t"] / 86_400 + 0.3)
    mc = check(d, d["residual"] + drift - drift.mean())
    f = mc.finding("time-drift")
    assert f is not None, [t.message for t in mc.tests]
    assert f.rms == pytest.approx(np.std(drift), rel=0.25)
    assert "base-station" in f.remedy and f.p_value < mc.alpha


def test_a_column_that_drives_the_residual_is_named():
    d = tumble(8000, 7)
    rng = d["rng"]
    current = 2 + np.convolve(rng.normal(0, 1, 8000), np.ones(50) / 50, mode="same") * 10
    k = np.array([8.0, -5.0, 3.0])  # nT per A in the corrected frame
    residual = d["residual"] + (unit(d) @ k) * current
    cols = {
        "current_2": current,
        "pump": rng.normal(0, 1, 8000),
        "time_ms": d["t"] * 1000 + 17,  # a clock: skipped
        "lat": 43.2 + rng.normal(0, 1e-5, 8000),  # a position: skipped
    }
    mc = check(d, residual, columns=cols)
    named = [f for f in mc.findings if f.code == "unused-column"]
    assert [f.subject for f in named] == ["current_2"]
    f = named[0]
    assert f.numbers["r2"] > 0.5 and "current_2" in f.message and "add --state" not in f.message
    assert f.remedy == "add --state current_2"
    assert {t.subject for t in mc.tests if t.code == "unused-column"} == {"current_2", "pump"}
    assert is_clock_like("time_ms", cols["time_ms"]) and is_clock_like("lat", cols["lat"])
    assert not is_clock_like("current_2", current)


def test_hard_iron_step_is_found_and_located():
    n, dt = 9000, 0.1
    duration = (n - 1) * dt
    step = np.array([60.0, -40.0, 30.0])
    d = tumble(n, 8, step_at=0.6 * duration, step=step)
    cal = seamag.calibrate(d["raw"], reference=F_TRUE, method="lm")  # the fit takes a compromise offset
    corrected = cal.apply(d["raw"])
    residual = np.linalg.norm(corrected, axis=1) - F_TRUE
    mc = check(d, residual, matrix=cal.matrix, corrected=corrected)
    f = mc.finding("hard-iron-step")
    assert f is not None, [t.message for t in mc.tests]
    assert abs(f.numbers["t_s"] - 0.6 * duration) < 0.02 * duration
    found = np.array([f.numbers["step_x"], f.numbers["step_y"], f.numbers["step_z"]])
    np.testing.assert_allclose(found, step, atol=10.0)
    assert "--windows" in f.remedy and "misfit" in mc.codes


def test_heading_harmonic_is_direction_structure():
    d = tumble(6000, 9)
    psi = np.deg2rad(d["att"][:, 2])
    mc = check(d, d["residual"] + 4 * np.cos(psi) + 3 * np.sin(2 * psi))
    f = mc.finding("direction-structure")
    assert f is not None and f.rms > 2.0 and "--state" in f.remedy
    assert mc.finding("unused-column") is None


def test_a_wrong_fixed_matrix_is_a_misfit_with_direction_structure():
    d = tumble(6000, 10)
    wrong = W_TRUE @ np.array([[1.0, 0.02, 0.0], [0.0, 0.98, 0.0], [0.01, 0.0, 1.0]])
    corrected = (d["raw"] - H_TRUE) @ wrong.T
    residual = np.linalg.norm(corrected, axis=1) - F_TRUE
    mc = check(d, residual - residual.mean(), matrix=wrong, corrected=corrected)
    assert "misfit" in mc.codes and "direction-structure" in mc.codes
    misfit = mc.finding("misfit")
    assert misfit.numbers["ratio"] > 10 and misfit.rms == pytest.approx(math.sqrt(mc.rmse**2 - mc.predicted_std**2))


def test_correlated_residual_gives_a_small_effective_sample_size():
    d = tumble(6000, 11)
    e = np.zeros(6000)
    z = d["rng"].normal(0, 2.0, 6000)
    for i in range(1, 6000):
        e[i] = 0.98 * e[i - 1] + z[i]
    mc = check(d, d["residual"] + e, t_s=None, attitude=None)
    f = mc.finding("correlated-residual")
    assert f is not None and mc.n_effective < 6000 / 4 and mc.autocorrelation > 0.9
    assert mc.finding("time-drift") is not None  # on the sample index, with no time


def test_residual_proportional_to_a_varying_reference():
    d = tumble(6000, 12)
    field = F_TRUE + 2000 * np.sin(2 * np.pi * np.arange(6000) / 1500)  # a track across a gradient
    mc = check(d, d["residual"] + 0.002 * (field - field.mean()), field_magnitude=field)
    f = mc.finding("field-magnitude")
    assert f is not None and f.numbers["slope"] == pytest.approx(0.002, rel=0.05)


# --- saturation ------------------------------------------------------------------------------


def test_a_clipped_axis_is_found():
    t = np.arange(20_000) * 0.05
    rng = np.random.default_rng(13)
    b = np.c_[20_000 * np.sin(0.3 * t), 20_000 * np.cos(0.3 * t), 40_000 + 5_000 * np.sin(0.11 * t)]
    b = np.round(b + rng.normal(0, 3, b.shape))
    b[:, 2] = np.minimum(b[:, 2], 40_000 + 0.9 * 5_000)  # z clipped at 90 % of its swing
    s = find_saturation(b)
    assert [(a["axis"], a["side"], a["value"]) for a in s.axes] == [("z", "max", 44_500.0)]
    assert s.mask.sum() == s.axes[0]["count"] > 0.1 * len(b)
    assert "z at its maximum 44 500" in s.message


def test_a_smooth_quantised_signal_is_not_saturated():
    t = np.arange(20_000) * 0.05
    rng = np.random.default_rng(14)
    b = np.c_[20_000 * np.sin(0.3 * t), 20_000 * np.cos(0.3 * t), 40_000 + 5_000 * np.sin(0.11 * t)]
    assert not find_saturation(np.round(b + rng.normal(0, 3, b.shape))).found
    # integer counts whose maximum repeats a few times at a slow turning point
    peak = np.round(1000 * np.sin(np.linspace(0, np.pi, 301)))
    counts = np.c_[peak, np.arange(301), -np.arange(301)]
    assert 2 <= np.sum(peak == peak.max()) <= 7
    assert not find_saturation(counts).found


# --- the reference and the gain --------------------------------------------------------------


def test_reference_check():
    b = np.tile([43_210.0, 0.0, 0.0], (50, 1))
    f = reference_check(b, 50_100.0)
    assert f.code == "reference-mismatch" and "14 % below the reference 50 100 nT" in f.message
    assert reference_check(b, 44_000.0) is None  # within 5 %
    assert reference_check(b / 1000, 44_000.0) is None  # µT against nT: the unit checks' business
    assert reference_check(b, np.full(50, 38_000.0)).numbers["percent"] == pytest.approx(13.7, abs=0.1)


def test_gain_change_and_finding():
    assert gain_change(np.diag([1.11, 1.11, 1.11])) == pytest.approx(0.11)
    assert gain_finding(np.eye(3) * 1.02) is None
    f = gain_finding(np.eye(3) * 1.11)
    assert f.code == "gain-change" and "+11 %" in f.message and "reference" in f.message


# --- the results' form -----------------------------------------------------------------------


def test_results_round_trip_through_json():
    d = tumble(3000, 15)
    mc = check(d, d["residual"] + np.linspace(-10, 10, 3000), columns={"amps": d["rng"].normal(size=3000)})
    assert mc.findings and all(f.code in CODES for f in mc.findings)
    text = json.dumps(mc.to_dict(), allow_nan=False)
    back = ModelCheck.from_dict(json.loads(text))
    assert back.codes == mc.codes and back.ratio == pytest.approx(mc.ratio)
    np.testing.assert_allclose(back.noise.std, mc.noise.std)
    assert back.findings[0].numbers == mc.findings[0].numbers
    assert NoiseLevel.from_dict(mc.noise.to_dict()).order == mc.noise.order
    f = Finding("saturation", "m", "c", "r", math.nan, math.nan)
    assert Finding.from_dict(json.loads(json.dumps(f.to_dict(), allow_nan=False))).rms != f.rms  # NaN ≠ NaN
    with pytest.raises(ValueError, match="unknown finding code"):
        Finding("nonsense", "m", "c", "r", 0.0, 0.0)


def test_check_model_on_36000_samples_records_its_time():
    d = tumble(36_000, 16)
    mc = check(d)
    assert mc.findings == () and 0 < mc.elapsed_s


def test_bad_shapes_are_one_clear_error():
    d = tumble(100, 17)
    with pytest.raises(seamag.errors.InputDataError, match="corrected must have shape"):
        check_model(
            d["residual"],
            corrected=d["corrected"][:50],
            raw=d["raw"],
            matrix=W_TRUE,
            noise=noise_level(d["raw"]),
            n_parameters=9,
        )


def test_the_effective_sample_size_is_worded_with_the_autocorrelation_time_it_comes_from():
    # QA F9: "lag-1 autocorrelation 0.10: 53.4 independent samples" — a slow part holding a tenth of the
    # variance leaves lag-1 near 0.1 yet few independent samples; the message names the integrated time
    d = tumble(6000, 12)
    rng = np.random.default_rng(5)
    slow = np.zeros(6000)
    z = rng.normal(0, 1.0, 6000)
    for i in range(1, 6000):
        slow[i] = 0.995 * slow[i - 1] + z[i]
    e = slow * 2.0 * math.sqrt(1 - 0.995**2)  # std 2 nT beside the residual's own white noise
    mc = check(d, d["residual"] + e, t_s=None, attitude=None)
    f = mc.finding("correlated-residual")
    assert f is not None and mc.autocorrelation < 0.3, (mc.autocorrelation, mc.n_effective)
    m = re.search(r"integrated autocorrelation time (\d+) samples, lag-1 autocorrelation ([\d.]+)\): about (\d+) "
                  r"independent samples of (\d+)", f.message)  # fmt: skip
    assert m is not None, f.message
    tau, kept, n = int(m[1]), int(m[3]), int(m[4])
    assert kept == round(mc.n_effective) and n == 6000
    assert abs(kept * tau - n) <= max(kept, tau)  # the two numbers agree: n_eff = n / τ
    assert f.numbers["autocorrelation_time"] == pytest.approx(6000 / mc.n_effective)


# --- remedies that fit what the user did (QA F13/F21) ------------------------------------------


def test_a_vector_fit_with_attitude_is_not_told_to_use_a_vector_fit_with_attitude():
    d = tumble(6000, 9)
    psi = np.deg2rad(d["att"][:, 2])
    r = d["residual"] + 4 * np.cos(psi) + 3 * np.sin(2 * psi)
    vector = check(d, r, mode="vector").finding("direction-structure")
    assert vector is not None and "--method vector" not in vector.remedy and "--state" in vector.remedy
    scalar = check(d, r).finding("direction-structure")
    assert "--method vector (the record has attitude)" in scalar.remedy
    blind = check(d, r, attitude=None).finding("direction-structure")
    assert blind is not None and "record attitude" in blind.remedy


def test_a_drift_with_temperature_in_the_fit_is_not_told_to_add_temperature():
    d = tumble(36000, 6, dt=0.2)
    drift = 20 * np.sin(2 * np.pi * d["t"] / 86_400 + 0.3)
    r = d["residual"] + drift - drift.mean()
    assert "add --temperature COL" in check(d, r).finding("time-drift").remedy
    f = check(d, r, temperature=True).finding("time-drift")
    assert "--temperature" not in f.remedy and "temperature is in the fit already" in f.remedy
    assert "base-station" in f.remedy


def test_a_descent_under_one_sites_reference_is_pointed_to_igrf_track():
    # F21: --site at one depth on a record whose depth runs 0–3000 m: the reference is wrong along the track
    d = tumble(36000, 6, dt=0.2)
    depth = np.linspace(0, 3000, 36000)
    position = np.column_stack([np.full(36000, -37.65), np.full(36000, 50.40), depth])
    r = d["residual"] + 0.023 * (depth - depth.mean())  # the main field's vertical gradient, ≈ 0.023 nT/m
    f = check(d, r, position=position, field_magnitude=F_TRUE).finding("time-drift")
    assert f is not None and f.remedy.startswith("the record's depth runs 0–3 000 m: use --igrf-track"), f.remedy
    moving = check(d, r, position=position, field_magnitude=F_TRUE + 0.023 * depth)  # the track's own field
    assert all("--igrf-track" not in t.remedy for t in moving.tests)
    still = position.copy()
    still[:, 2] = 3000.0
    assert all("--igrf-track" not in t.remedy for t in check(d, r, position=still).tests)


def test_a_label_column_is_not_suggested_as_a_state_regressor():
    # F13: a boolean "is moving" label follows the residual; it is not a field source to fit
    d = tumble(8000, 8)
    moving = (np.sin(2 * np.pi * d["t"] / 120) > 0).astype(float)
    residual = d["residual"] + (unit(d) @ np.array([8.0, -5.0, 3.0])) * moving * 3
    f = check(d, residual, columns={"movement": moving}).finding("unused-column")
    assert f is not None and f.subject == "movement"
    assert "--state movement" not in f.remedy and "takes only 2 values" in f.remedy


def test_a_step_in_a_long_record_is_named_by_the_record_s_sample():
    """The structure tests of a long record see every k-th sample: the step is still named by the record's own.

    9 000 samples at 10 Hz with the time column: the check (``seamag.calibrate(times=...)``) runs its
    structure tests on every 3rd sample (``STRUCTURE_ROWS`` is 4 000); the step, 60 % of the way in, is
    reported at sample ≈ 5 400 of the record, not ≈ 1 800 of the rows the tests saw.
    """
    n, dt = 9000, 0.1
    step = np.array([60.0, -40.0, 30.0])
    d = tumble(n, 8, step_at=0.6 * (n - 1) * dt, step=step)
    t = np.arange(n) * dt
    cal = seamag.calibrate(d["raw"], reference=F_TRUE, method="lm", times=t)
    findings = {f["code"]: f for f in cal.metrics["model_check"]["findings"]}
    assert cal.metrics["model_check"]["structure_rows"]["every"] == 3
    found = findings["hard-iron-step"]
    assert abs(found["numbers"]["sample"] - 0.6 * n) < 0.02 * n, found["numbers"]
    assert f"(sample {int(found['numbers']['sample'])})" in found["message"]


def test_fft_length_is_scipys_next_fast_len():
    """The 2·3·5-smooth length numpy's FFT is padded to, the same as scipy.fft's for real input."""
    from scipy.fft import next_fast_len

    from seamag.diagnostics import fft_length

    sizes = list(range(1, 3000)) + [10_007, 65_537, 262_145, 1_000_003, 19_999_999]
    assert [fft_length(n) for n in sizes] == [next_fast_len(n, real=True) for n in sizes]
