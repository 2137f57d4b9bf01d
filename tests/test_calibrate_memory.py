"""The finishing stages' block-by-block forms (issue 22: calibrate in bounded memory) give the
whole-array numbers on records longer than one block (seeded synthetic records, known truth)."""

from __future__ import annotations

import numpy as np
import pytest

from support.internals import (
    METRICS_CHUNK,
    PLANE_CHUNK,
    SPIKE_SIGMAS,
    checked_readings,
    corrected_moments,
    mirror_roots,
    off_axis_radius,
    plane_of,
    plane_of_moments,
    plane_of_rows,
    spike_rows,
    total_field_metrics,
    validate_reference,
)

N = METRICS_CHUNK + 37_123  # two blocks, the second partial


def _record(n: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    raw = u * 36000.0 @ np.diag([1.05, 0.98, 1.01]).T + [420.0, -260.0, 610.0] + rng.normal(scale=3.0, size=(n, 3))
    matrix = np.diag([1 / 1.05, 1 / 0.98, 1 / 1.01])
    offset = np.array([420.0, -260.0, 610.0])
    return raw, matrix, offset


def _whole(raw, corrected, reference):  # the metrics as they were computed on whole arrays
    f_raw, f_cal = np.linalg.norm(raw, axis=1), np.linalg.norm(corrected, axis=1)
    before, after = f_raw - reference, f_cal - reference
    return {
        "rmse_before": float(np.sqrt(np.mean(before**2))),
        "rmse_after": float(np.sqrt(np.mean(after**2))),
        "max_abs_error_before": float(np.max(np.abs(before))),
        "max_abs_error_after": float(np.max(np.abs(after))),
        "mean_error_after": float(np.mean(after)),
        "relative_std_before": float(np.std(f_raw) / np.mean(f_raw)),
        "relative_std_after": float(np.std(f_cal) / np.mean(f_cal)),
    }


@pytest.mark.parametrize("n", [5_000, N])
def test_metrics_block_by_block_match_the_whole_arrays(n):
    raw, matrix, offset = _record(n)
    reference = np.full(n, 36000.0)
    corrected = (raw - offset) @ matrix.T
    want = _whole(raw, corrected, reference)
    got_array = total_field_metrics(raw, corrected, reference)
    got_rows = total_field_metrics(raw, lambda rows: (raw[rows] - offset) @ matrix.T, reference)
    for key, value in want.items():
        assert got_array[key] == pytest.approx(value, rel=1e-12), key
        assert got_rows[key] == got_array[key], key
    assert got_rows["n_samples"] == n
    # a long record's metrics from the spike test's errors |B_cal| − F (no correction formed again)
    errors = np.linalg.norm(corrected, axis=1) - reference
    got_errors = total_field_metrics(raw, lambda rows: (raw[rows] - offset) @ matrix.T, reference, error_after=errors)
    for key, value in want.items():
        assert got_errors[key] == pytest.approx(value, rel=1e-12), key
    # the corrected field is a sphere of 36 000 with 3 nT noise: the truth the numbers must show
    assert 2.5 < got_rows["rmse_after"] < 3.5
    assert got_rows["rmse_before"] > 100.0


def test_spike_rows_block_by_block_finds_the_planted_spikes():
    rng = np.random.default_rng(5)
    after = rng.normal(scale=3.0, size=N)
    planted = np.array([7, METRICS_CHUNK - 1, METRICS_CHUNK, N - 1])
    after[planted] += 500.0
    centre = np.median(after)
    sigma = 1.4826 * np.median(np.abs(after - centre))
    want = np.flatnonzero(np.abs(after - centre) > max(SPIKE_SIGMAS * sigma, 1e-6 * 36000.0))
    got = spike_rows(after, 36000.0)
    np.testing.assert_array_equal(got, planted)
    np.testing.assert_array_equal(got, want[np.isin(want, planted)])
    assert got.dtype == np.intp


def test_plane_of_rows_matches_plane_of():
    rng = np.random.default_rng(11)
    n = PLANE_CHUNK + 5_001
    angle = rng.uniform(0, 2 * np.pi, n)
    pts = np.column_stack([np.cos(angle), np.sin(angle), 0.01 * rng.normal(size=n)]) * 36000.0 + [5.0, -3.0, 40.0]
    whole = plane_of(pts)
    rows = plane_of_rows(lambda r: pts[r], n)
    assert rows.planar and whole.planar
    np.testing.assert_allclose(rows.normal, whole.normal, atol=1e-12)
    np.testing.assert_allclose(rows.centre, whole.centre, rtol=1e-12)
    assert rows.ratio == pytest.approx(whole.ratio, rel=1e-9)
    np.testing.assert_allclose(rows.normal, [0.0, 0.0, 1.0], atol=1e-3)  # the truth: the circle's axis
    small = pts[:1000]
    one_block, direct = plane_of_rows(lambda r: small[r], 1000), plane_of(small)  # one block: plane_of itself
    np.testing.assert_array_equal(one_block.normal, direct.normal)
    assert one_block.ratio == direct.ratio


def test_one_reference_value_is_a_view_not_a_copy():
    raw, _, _ = _record(2_000)
    ref = validate_reference(36000.0, 2_000, raw)
    assert ref.shape == (2_000,) and np.all(ref == 36000.0)
    assert ref.strides == (0,) and not ref.flags.writeable


def test_the_checks_moments_give_the_plane_and_the_corrected_plane():
    rng = np.random.default_rng(12)
    n = PLANE_CHUNK + 9_001  # two blocks: the checks' moments in one pass about a shift
    angle = rng.uniform(0, 2 * np.pi, n)
    tilt = 0.2 * rng.normal(size=n)
    pts = np.column_stack([np.cos(angle), np.sin(angle), tilt]) * 36000.0 + [420.0, -260.0, 610.0]
    found = checked_readings(pts)
    assert found.values is pts  # the caller's array, not a copy
    direct = plane_of(pts)
    mine = plane_of_moments(found.mean, found.cov)
    np.testing.assert_allclose(mine.normal, direct.normal, atol=1e-12)
    np.testing.assert_allclose(mine.centre, direct.centre, rtol=1e-12)
    assert mine.ratio == pytest.approx(direct.ratio, rel=1e-9)
    # the affine image R·(b − h): its plane from the moments mapped through the correction
    r = np.array([[1.05, 0.02, -0.01], [0.0, 0.97, 0.015], [0.0, 0.0, 1.02]])
    h = np.array([400.0, -250.0, 600.0])
    image = plane_of((pts - h) @ r.T)
    mapped = plane_of_moments(r @ (found.mean - h), r @ found.cov @ r.T)
    np.testing.assert_allclose(mapped.normal, image.normal, atol=1e-12)
    assert mapped.ratio == pytest.approx(image.ratio, rel=1e-9)
    # and the median magnitude the reference check uses, computed once
    assert found.magnitude_median == pytest.approx(float(np.median(np.linalg.norm(pts, axis=1))), rel=1e-15)


def test_the_mirror_roots_from_moments_are_those_of_the_corrected_readings():
    # a long record's mirror-root test works from the readings' moments, not (n, 3) corrected copies
    rng = np.random.default_rng(13)
    n = 20_000
    heading = rng.uniform(0, 2 * np.pi, n)
    tilt = np.radians(2.0) * rng.normal(size=n)
    field = np.column_stack([0.5 * np.cos(heading), 0.5 * np.sin(heading), 0.866 + tilt]) * 1.0
    r = np.array([[1.04, 0.01, 0.0], [0.0, 0.97, 0.02], [0.0, 0.0, 1.01]])
    b = field @ np.linalg.inv(r).T + [0.01, -0.02, 0.03]
    h = np.array([0.012, -0.018, 0.02])
    f = np.broadcast_to(1.0, (n,))
    found = checked_readings(b)
    direct = mirror_roots(r, h, b, f)
    mine = mirror_roots(r, h, b, f, moments=(found.mean, found.cov))
    for a, c in zip(direct, mine):
        np.testing.assert_allclose(c, a, rtol=1e-9, atol=1e-12)
    p = (b - h) @ r.T
    normal = direct[3]
    want = float(np.sqrt(np.mean(np.sum(p * p, axis=1) - (p @ normal) ** 2)))
    got = off_axis_radius(corrected_moments(r, h, (found.mean, found.cov)), normal)
    assert got == pytest.approx(want, rel=1e-10)
    assert float(normal @ corrected_moments(r, h, (found.mean, found.cov))[0]) == pytest.approx(
        float(np.mean(p @ normal)), rel=1e-10
    )
