"""The paper's PSO (§3.2), adaptive GA (§3.3) and PSO-GA hybrid (§3.4)."""

import warnings

import numpy as np
import pytest

import seamag
from seamag import simulate
from seamag.errors import UsageError
from seamag.estimators import METHODS, GACalibrator, LMCalibrator, PSOCalibrator, PSOGACalibrator
from support.internals import (
    DEFAULT_VARIANT,
    PRESETS,
    VARIANTS,
    ScalarProblem,
    SearchSpace,
    _Evaluator,
    adaptive_probability,
    arithmetic_crossover,
    fit_sphere,
    fitness,
    inertia_weight,
    mutate,
    pso_velocity,
    seed_histories,
    sus_pointers,
    sus_select,
)

CLASSES = (PSOCalibrator, GACalibrator, PSOGACalibrator)


@pytest.fixture(scope="module")
def tumble():
    return simulate("tumble", seed=1, duration_s=200)  # 2000 samples, every parameter determined


@pytest.fixture(scope="module")
def spin():
    return simulate("paper-spin", seed=0)  # 36 000 samples, the paper's manoeuvre


def _fit(cls, sim, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return cls(**kw).fit(sim.b_raw, sim.reference)


def _space(n=9):
    lower = np.zeros(n)
    upper = np.arange(1.0, n + 1)
    return SearchSpace(lower, upper, (lower + upper) / 2)


# --- eq. (21): the inertia schedule --------------------------------------------------------------
def test_inertia_weight_linear_from_095_to_04():
    w = inertia_weight(np.arange(200), 200)
    assert w[0] == pytest.approx(0.95)
    assert w[-1] == pytest.approx(0.4)
    np.testing.assert_allclose(np.diff(w), -(0.95 - 0.4) / 199)
    assert inertia_weight(0, 1) == pytest.approx(0.95)


def test_pso_velocity_is_eq19_with_uniform_r_per_particle_and_dimension():
    rng = np.random.default_rng(3)
    x, v, pbest = rng.normal(size=(3, 5, 9))
    gbest = rng.normal(size=9)
    draws = np.random.default_rng(7)
    r1, r2 = draws.random((5, 9)), draws.random((5, 9))
    expected = 0.7 * v + 1.5 * r1 * (pbest - x) + 1.2 * r2 * (gbest - x)
    got = pso_velocity(np.random.default_rng(7), v.copy(), x, pbest, gbest, 0.7, 1.5, 1.2, np.full(9, np.inf))
    np.testing.assert_allclose(got, expected)
    clamped = pso_velocity(np.random.default_rng(7), v.copy(), x, pbest, gbest, 0.7, 1.5, 1.2, np.full(9, 0.1))
    np.testing.assert_allclose(clamped, np.clip(expected, -0.1, 0.1))


# --- eq. (23) and the GA operators ------------------------------------------------------------------
def test_fitness_is_one_over_one_plus_cost():
    f = np.array([0.0, 1.0, 3.0, 1e8])
    np.testing.assert_allclose(fitness(f), [1.0, 0.5, 0.25, 1 / (1 + 1e8)])


def test_ga_fitness_uses_cost_in_data_units_squared(tumble):
    est = GACalibrator()
    ev = _Evaluator(ScalarProblem(tumble.b_raw, tumble.reference), None)
    assert est._data_cost(ev, np.array([2.0]))[0] == pytest.approx(2.0 * ev.problem.scale**2)


def test_sus_pointers_random_start_fixed_step():
    np.testing.assert_allclose(sus_pointers(0.05, 0.25, 4), [0.05, 0.30, 0.55, 0.80])
    np.testing.assert_allclose(sus_pointers(0.7, 0.2, 5), [0.7, 0.9, 0.1, 0.3, 0.5])  # wraps around [0, 1)


def test_sus_select_takes_one_start_and_follows_cumulative_probability():
    g = np.array([4.0, 2.0, 1.0, 1.0])  # P_i1 = .5, .25, .125, .125; P_i2 = .5, .75, .875, 1
    start = np.random.default_rng(11).random()
    picks = sus_select(np.random.default_rng(11), g, 8, 1 / 8)
    pointers = sus_pointers(start, 1 / 8, 8)
    np.testing.assert_array_equal(picks, np.searchsorted([0.5, 0.75, 0.875, 1.0], pointers, side="right"))
    # With step 1/N every individual gets floor or ceil of its expected N·P_i copies.
    np.testing.assert_array_equal(np.bincount(picks, minlength=4), [4, 2, 1, 1])


def test_adaptive_probabilities_above_and_below_mean():
    g = np.array([0.2, 0.5, 0.8, 1.0])  # mean 0.625, max 1.0
    p = adaptive_probability(g, 1.0, 0.625, 0.9, 0.6)
    np.testing.assert_allclose(p[:2], 0.9)  # below the mean: p_max
    np.testing.assert_allclose(p[2], 0.9 - 0.3 * (0.8 - 0.625) / 0.375)
    assert p[3] == pytest.approx(0.6)  # the best: p_min
    # p_min = 0: Srinivas & Patnaik, k·(g_max − g)/(g_max − g_avg) above the mean.
    sp = adaptive_probability(g, 1.0, 0.625, 0.5, 0.0)
    np.testing.assert_allclose(sp[2:], 0.5 * (1.0 - g[2:]) / 0.375)


def test_adaptive_probability_guard_when_max_equals_mean():
    p = adaptive_probability(np.full(5, 0.3), 0.3, 0.3, 0.9, 0.6)
    np.testing.assert_array_equal(p, 0.9)


def test_arithmetic_crossover_is_linear_combination():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 6, 9))
    do = np.array([True, True, True, False, True, False])
    c, d = arithmetic_crossover(np.random.default_rng(1), a, b, do)
    np.testing.assert_allclose(c + d, a + b)  # λa + (1−λ)b and (1−λ)a + λb
    np.testing.assert_array_equal(c[~do], a[~do])
    lam = (c[do] - b[do]) / (a[do] - b[do])
    np.testing.assert_allclose(lam, lam[:, :1].repeat(9, axis=1))  # one λ per pair
    assert np.all((lam >= 0) & (lam <= 1))
    lam_ext = np.random.default_rng(1).random(6)[do] * 3 - 1
    c2, _ = arithmetic_crossover(np.random.default_rng(1), a, b, do, extension=1.0)
    np.testing.assert_allclose(c2[do], lam_ext[:, None] * a[do] + (1 - lam_ext[:, None]) * b[do])


def test_mutation_moves_one_free_gene_within_bounds():
    space = SearchSpace(np.r_[np.zeros(8), 5.0], np.r_[np.arange(1.0, 9.0), 5.0], np.zeros(9))  # gene 8 fixed
    x = space.sample(np.random.default_rng(0), 50)
    do = np.arange(50) % 2 == 0
    y = mutate(np.random.default_rng(1), x.copy(), do, space, 0.3, 3.0)
    changed = y != x
    np.testing.assert_array_equal(changed.sum(axis=1), do.astype(int))
    assert not changed[:, 8].any()
    assert np.all((y >= space.lower) & (y <= space.upper))
    end = mutate(np.random.default_rng(1), x.copy(), do, space, 1.0, 3.0)  # Δ → 0 at the end of the budget
    np.testing.assert_allclose(end, x)


def test_search_space_is_around_sphere_fit_and_respects_fixed(tumble):
    p = ScalarProblem(tumble.b_raw, tumble.reference)
    free = np.ones(9, bool)
    space = SearchSpace.around_sphere(p, np.zeros(9), free)
    truth = p.from_data_units(np.array(tumble.truth["R"]), tumble.truth["h"])
    assert np.all((truth > space.lower) & (truth < space.upper))
    free[:6] = False
    theta0 = np.r_[1.0, 0, 0, 1, 0, 1, 0.01, 0.02, 0.03]
    fixed = SearchSpace.around_sphere(p, theta0, free)
    np.testing.assert_array_equal(fixed.lower[:6], theta0[:6])
    np.testing.assert_array_equal(fixed.upper[:6], theta0[:6])
    np.testing.assert_allclose(fixed.centre[6:], theta0[6:])


# --- Fig. 4: the hybrid keeps the better half; the variants differ in the worse half ----------------
def _swarm(tumble, m=40):
    p = ScalarProblem(tumble.b_raw, tumble.reference)
    space = SearchSpace.around_sphere(p, np.zeros(9), np.ones(9, bool))
    rng = np.random.default_rng(5)
    x = space.sample(rng, m)
    x_old = space.sample(rng, m)
    ev = _Evaluator(p, None)
    return p, space, x, x - x_old, x_old, ev, ev.search(x)


def _step(tumble, variant, **kw):
    p, space, x, v, x_old, ev, f = _swarm(tumble)
    est = PSOGACalibrator(variant=variant, **kw)
    x2, v2, f2 = est._ga_step(np.random.default_rng(6), space, x, v, f, x_old, 0.5, ev, est._config())
    return p, x, v, x_old, f, x2, v2, f2, np.argsort(f)[:20]


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_psoga_ga_step_leaves_better_half_untouched(variant, tumble):
    p, x, v, _, f, x2, v2, f2, better = _step(tumble, variant)
    np.testing.assert_array_equal(x2[better], x[better])
    np.testing.assert_array_equal(v2[better], v[better])
    np.testing.assert_array_equal(f2[better], f[better])
    moved = np.flatnonzero(np.any(x2 != x, axis=1))
    assert moved.size > 0 and not np.isin(moved, better).any()
    np.testing.assert_allclose(f2[moved], p.population_cost(x2[moved]))  # offspring are scored


def test_worse_half_is_seamag_01_reading(tumble):
    """Mates within the worse half, greedy, velocity := the step that took it there (eq. 20 holds)."""
    _, x, _, x_old, f, x2, v2, f2, _ = _step(tumble, "worse-half")
    assert np.all(f2 <= f)
    moved = np.flatnonzero(np.any(x2 != x, axis=1))
    np.testing.assert_allclose(v2[moved], x2[moved] - x_old[moved])


def test_better_half_children_come_from_better_parents_and_restart_at_rest(tumble):
    # Without crossover and mutation every child is a copy of a better-half parent.
    off = dict(pc_max=0.0, pc_min=0.0, pm_max=0.0, pm_min=0.0)
    for variant in ("better-half", "better-half-always"):
        _, x, v, _, f, x2, v2, f2, better = _step(tumble, variant, **off)
        worse = np.setdiff1d(np.arange(40), better)
        replaced = worse[np.any(x2[worse] != x[worse], axis=1)]
        assert replaced.size > 0
        for i in replaced:
            assert np.any(np.all(x2[i] == x[better], axis=1))  # a copy of a better-half particle
        np.testing.assert_array_equal(v2[replaced], 0.0)
        if variant == "better-half":
            assert np.all(f2 <= f)
        else:
            assert replaced.size == worse.size  # every child replaces its particle
    _, x, v, _, f, x2, v2, f2, better = _step(tumble, "better-half")
    worse = np.setdiff1d(np.arange(40), better)
    assert np.all(f2 <= f)


def test_catastrophe_replaces_worse_half_whatever_the_cost_and_keeps_velocity(tumble):
    _, x, v, _, f, x2, v2, f2, better = _step(tumble, "catastrophe", pc_min=1.0, pc_max=1.0)
    worse = np.setdiff1d(np.arange(40), better)
    assert np.all(np.any(x2[worse] != x[worse], axis=1))  # all crossed (Pc = 1)
    assert np.any(f2[worse] > f[worse])  # accepted although worse
    np.testing.assert_array_equal(v2, v)
    # Parents are the worse half itself: without crossover and mutation nothing changes.
    _, x, v, _, f, x2, v2, f2, _ = _step(tumble, "catastrophe", pc_max=0.0, pc_min=0.0, pm_max=0.0, pm_min=0.0)
    np.testing.assert_array_equal(x2, x)


# --- the estimators -----------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", CLASSES)
def test_same_seed_bit_identical(cls, tumble):
    kw = dict(population=30, iterations=20)
    a = _fit(cls, tumble, seed=4, **kw).result_
    b = _fit(cls, tumble, seed=4, **kw).result_
    c = _fit(cls, tumble, seed=5, **kw).result_
    np.testing.assert_array_equal(a.theta, b.theta)
    assert a.history["cost"] == b.history["cost"]
    assert not np.array_equal(a.theta, c.theta)


@pytest.mark.parametrize("cls", CLASSES)
def test_history_nfev_and_callback(cls, tumble):
    calls = []
    est = _fit(cls, tumble, seed=0, population=20, iterations=15, callback=lambda k, info: calls.append(k))
    res, cal = est.result_, est.calibration_
    assert len(res.history["cost"]) == 16 and calls == list(range(16))
    assert np.all(np.diff(res.history["cost"]) <= 0)  # all 2000 samples scored: the best never gets worse
    p = ScalarProblem(tumble.b_raw, tumble.reference)
    assert res.history["cost"][-1] == pytest.approx(p.cost(res.theta), rel=1e-9)
    assert cal.fit["history"]["rmse"][-1] == pytest.approx(cal.rmse_after, rel=1e-9)
    per_iteration = 20 + (10 if cls is PSOGACalibrator else 0)  # the hybrid also scores 10 offspring
    assert res.nfev == 20 + 15 * per_iteration + 20  # start, iterations, final ranking
    assert cal.fit["search"]["samples_per_evaluation"] == 2000


def test_subset_is_an_even_stride_scaled_to_full_cost(spin):
    p = ScalarProblem(spin.b_raw, spin.reference)
    ev = _Evaluator(p, 2000)
    assert ev.idx == slice(0, None, 18) and ev.n_search == 2000
    theta = _fit(LMCalibrator, spin).result_.theta + 1e-3
    assert ev.search(theta[None])[0] == pytest.approx(p.cost(theta), rel=0.05)


@pytest.mark.parametrize("cls", CLASSES)
def test_fixed_matrix_stays_fixed(cls, tumble):
    w = np.array(tumble.truth["W"])
    est = _fit(cls, tumble, seed=0, population=20, iterations=30, fix_matrix=w)
    np.testing.assert_allclose(est.calibration_.matrix, w)
    assert est.calibration_.rmse_after < 0.2 * est.calibration_.rmse_before


def test_diagonal_model_searches_scales_and_offset_only(tumble):
    est = _fit(GACalibrator, tumble, seed=0, population=20, iterations=30, model="diagonal")
    m = est.calibration_.matrix
    assert m[0, 1] == m[0, 2] == m[1, 2] == 0.0
    search = est.calibration_.fit["search"]
    mid = (np.array(search["bounds_lower"][6:]) + np.array(search["bounds_upper"][6:])) / 2
    centre, _ = fit_sphere(ScalarProblem(tumble.b_raw, tumble.reference).b)
    np.testing.assert_allclose(mid, centre)  # the sphere fit, not the closed-form (ellipsoid) start


# Tolerances (docs/methods_stochastic.md): PSO and PSO-GA reach the LM optimum's RMSE within 1 %,
# the GA within 3 nT, on 2000 tumble samples at the paper's budget.
@pytest.mark.parametrize(
    ("cls", "rel", "abs_nt"), [(PSOCalibrator, 0.01, 0), (GACalibrator, 0, 3.0), (PSOGACalibrator, 0.01, 0)]
)
def test_reaches_lm_optimum_on_tumble(cls, rel, abs_nt, tumble):
    lm = _fit(LMCalibrator, tumble).calibration_.rmse_after
    rmse = _fit(cls, tumble, seed=0).calibration_.rmse_after
    assert rmse <= lm * (1 + rel) + abs_nt


@pytest.mark.parametrize("cls", CLASSES)
def test_paper_spin_below_papers_best(cls, spin):
    """36 000 samples, population 100 × 200 iterations: below Table 1's best PSOGA error, 30.5 nT."""
    cal = _fit(cls, spin, seed=0).calibration_
    assert cal.rmse_after < 30.5
    assert cal.rmse_before > 1000
    assert cal.fit["history"]["rmse"][0] > 10 * cal.rmse_after  # random start, not the ellipsoid fit


def test_polish_reaches_the_magnitude_optimum(tumble):
    """The polish is lm on the paper's cost, eq. (22): a stationary point, no worse than lm's fit."""
    lm = _fit(LMCalibrator, tumble).calibration_.rmse_after
    est = _fit(PSOCalibrator, tumble, seed=0, population=20, iterations=20, polish=True)
    assert est.calibration_.rmse_after <= lm * (1 + 1e-6)  # rmse_after is the magnitude RMSE eq. (22) minimises
    p = ScalarProblem(tumble.b_raw, tumble.reference)
    r, jac = p.residual_jacobian(est.result_.theta)
    assert np.linalg.norm(jac.T @ r) < 1e-6 * np.linalg.norm(jac, axis=0).max() * np.linalg.norm(r)
    assert est.calibration_.fit["polish"]["cost_after"] <= est.calibration_.fit["polish"]["cost_before"]


def test_registered_and_callable_through_calibrate(tumble):
    assert METHODS["pso"] is PSOCalibrator and METHODS["ga"] is GACalibrator
    assert METHODS["psoga"] is PSOGACalibrator
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(tumble.b_raw, tumble.reference, method="psoga", population=20, iterations=10, seed=0)
    assert cal.method == "psoga"
    assert cal.provenance["settings"]["population"] == 20


# --- variants, presets, bounds: selectable, seeded, validated ---------------------------------------
@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_variants_selectable_seeded_and_recorded(variant, tumble):
    kw = dict(population=20, iterations=10, variant=variant)
    a = _fit(PSOGACalibrator, tumble, seed=4, **kw)
    b = _fit(PSOGACalibrator, tumble, seed=4, **kw)
    c = _fit(PSOGACalibrator, tumble, seed=5, **kw)
    np.testing.assert_array_equal(a.result_.theta, b.result_.theta)
    assert a.result_.history["cost"] == b.result_.history["cost"]
    assert not np.array_equal(a.result_.theta, c.result_.theta)
    assert a.calibration_.fit["search"]["settings"]["variant"] == variant
    assert a.calibration_.provenance["settings"]["variant"] == variant


def test_variants_differ_and_default_is_documented_choice(tumble):
    thetas = {
        v: _fit(PSOGACalibrator, tumble, seed=1, population=20, iterations=10, variant=v).result_.theta
        for v in VARIANTS
    }
    assert len({t.tobytes() for t in thetas.values()}) == len(VARIANTS)
    assert PSOGACalibrator().variant == DEFAULT_VARIANT == "better-half"
    np.testing.assert_array_equal(
        _fit(PSOGACalibrator, tumble, seed=1, population=20, iterations=10).result_.theta, thetas[DEFAULT_VARIANT]
    )


@pytest.mark.parametrize("cls", CLASSES)
def test_paper_preset_resolves_unstated_constants_and_explicit_settings_win(cls, tumble):
    est = _fit(cls, tumble, seed=0, population=20, iterations=5, preset="paper")
    used = est.calibration_.fit["search"]["settings"]
    assert used["preset"] == "paper"
    for key in cls._preset_keys:
        expected = PRESETS["paper"][key]
        assert used[key] == (None if expected == np.inf else expected)
    key = "c1" if "c1" in cls._preset_keys else "crossover_extension"
    mine = _fit(cls, tumble, seed=0, population=20, iterations=5, preset="paper", **{key: 0.5})
    assert mine.calibration_.fit["search"]["settings"][key] == 0.5
    # The default preset is seamag's: settings left at None resolve to its table.
    assert (
        _fit(cls, tumble, seed=0, population=20, iterations=5).calibration_.fit["search"]["settings"][key]
        == (PRESETS["seamag"][key])
    )


def test_paper_preset_is_the_reconstruction_the_docs_describe():
    paper = PRESETS["paper"]
    assert paper["velocity_limit"] == np.inf and paper["c1"] == paper["c2"] == 2.0
    assert paper["crossover_extension"] == 0.0 and paper["pointer_step"] == 2.0
    assert paper["elitism"] is False and paper["answer"] == "last"


def test_ga_without_elitism_answers_with_its_last_generation(tumble):
    est = _fit(GACalibrator, tumble, seed=2, population=20, iterations=30, elitism=False, answer="last")
    hist = np.asarray(est.result_.history["cost"])
    assert np.any(np.diff(hist) > 0)  # each generation's best: the curve can rebound (paper Fig. 10)
    p = ScalarProblem(tumble.b_raw, tumble.reference)
    assert hist[-1] == pytest.approx(p.cost(est.result_.theta), rel=1e-9)
    kept = _fit(GACalibrator, tumble, seed=2, population=20, iterations=30)
    assert np.all(np.diff(kept.result_.history["cost"]) <= 0)


@pytest.mark.parametrize("cls", CLASSES)
def test_history_counts_evaluations(cls, tumble):
    res = _fit(cls, tumble, seed=0, population=20, iterations=8).result_
    ev = np.asarray(res.history["evaluations"])
    assert ev.size == len(res.history["cost"]) == 9
    per = 30 if cls is PSOGACalibrator else 20  # the hybrid scores 1.5× the candidates an iteration
    np.testing.assert_array_equal(np.diff(ev), per)  # 2000 samples: scored exactly, no re-scoring
    assert ev[0] == 20


def test_bounds_from_datasheet_tolerances(tumble):
    p = ScalarProblem(tumble.b_raw, tumble.reference)
    free = np.ones(9, bool)
    default = SearchSpace.around_sphere(p, np.zeros(9), free)
    tol = {"scale": 0.1, "nonorthogonality_deg": 2.0, "offset": 500.0}
    box = SearchSpace.around_sphere(p, np.zeros(9), free, tolerances=tol)
    np.testing.assert_allclose(box.centre, default.centre)  # same sphere-fit centre
    r0 = box.centre[0]
    np.testing.assert_allclose(box.width[[0, 3, 5]], 2 * 0.1 * r0)
    np.testing.assert_allclose(box.width[[1, 2, 4]], 2 * np.tan(np.deg2rad(2.0)) * r0)
    np.testing.assert_allclose(box.width[6:] * p.scale, 2 * 500.0)  # offset in data units
    partial = SearchSpace.around_sphere(p, np.zeros(9), free, tolerances={"scale": 0.1})
    np.testing.assert_allclose(partial.width[6:], default.width[6:])  # a key left out keeps its range
    est = _fit(PSOCalibrator, tumble, seed=0, population=20, iterations=5, bounds=tol)
    search = est.calibration_.fit["search"]
    assert search["bounds_from"] == "tolerances"
    np.testing.assert_allclose(search["bounds_lower"], box.lower)


@pytest.mark.parametrize(
    ("kw", "words"),
    [
        ({"bounds": {"scale": 0.1, "skew": 1}}, "unknown key"),
        ({"bounds": {"scale": -0.1}}, "bounds: scale"),
        ({"bounds": {"scale": 1.5}}, "bounds: scale"),
        ({"bounds": {"offset": float("nan")}}, "bounds: offset"),
        ({"bounds": {"nonorthogonality_deg": 60}}, "nonorthogonality_deg"),
        ({"bounds": [0.1, 2, 500]}, "not a mapping"),
        ({"variant": "hybrid"}, "variant"),
        ({"preset": "matlab"}, "preset"),
        ({"population": 3}, "population"),
        ({"iterations": 0}, "iterations"),
        ({"velocity_limit": -1.0}, "velocity_limit"),
        ({"pc_min": 0.9, "pc_max": 0.5}, "pc_min"),
        ({"c1": "two"}, "c1"),
        ({"seed": -3}, "seed"),
    ],
)
def test_settings_are_validated_in_fit(kw, words, tumble):
    est = PSOGACalibrator(**kw)  # stored unvalidated
    with pytest.raises(UsageError, match=words):
        est.fit(tumble.b_raw, tumble.reference)


def test_ga_settings_validated(tumble):
    for kw, words in (
        ({"elitism": "yes"}, "elitism"),
        ({"answer": "first"}, "answer"),
        ({"pointer_step": 0}, "pointer"),
    ):
        with pytest.raises(UsageError, match=words):
            GACalibrator(**kw).fit(tumble.b_raw, tumble.reference)


# --- the paper's claims on a paper-spin-like record (the 40-seed version: docs/paper_reproduction.md) -----
@pytest.fixture(scope="module")
def short_spin():
    return simulate("paper-spin", seed=0, duration_s=600)  # 6000 samples, the same level O-turn


FAST = dict(population=60, iterations=100)  # a fast budget; the paper's 100 × 200 is in the benchmark


_OVER_SEEDS: dict[tuple, tuple] = {}  # (method, record, settings) -> (the record, its 8 runs' RMSE): fitted once


def _rmse_over_seeds(cls, sim, **kw):
    key = (cls.method, id(sim), tuple(sorted(kw.items())))
    if key not in _OVER_SEEDS:  # the record is kept with its runs, so its id cannot be reused meanwhile
        runs = [_fit(cls, sim, seed=s, **FAST, **kw).calibration_.rmse_after for s in range(8)]
        _OVER_SEEDS[key] = sim, np.array(runs)
    return _OVER_SEEDS[key][1].copy()


def test_default_hybrid_beats_pso_on_a_paper_spin(short_spin):
    """8 seeds at a fast budget (40 seeds at the paper's: 6.0 against 10.9 nT, p = 8e-6, the page)."""
    pso = _rmse_over_seeds(PSOCalibrator, short_spin)
    psoga = _rmse_over_seeds(PSOGACalibrator, short_spin)
    assert np.median(psoga) < 0.6 * np.median(pso)
    assert np.sum(psoga < pso) >= 6


def test_paper_preset_reproduces_table1_ordering(short_spin):
    """PSOGA < GA < PSO, as Table 1 (43.9 < 57.4 < 71.8 nT mean |error|), with the paper preset."""
    med = {c.method: np.median(_rmse_over_seeds(c, short_spin, preset="paper")) for c in CLASSES}
    assert med["psoga"] < med["ga"] < med["pso"]
    # The unstated constants make the gap: without a velocity limit PSO ends far above seamag's.
    assert med["pso"] > 3 * np.median(_rmse_over_seeds(PSOCalibrator, short_spin))


# --- Fig. 10/11 over seeds, and the command line ---------------------------------------------------------
def test_convergence_figure_over_seeds_draws_median_and_iqr_band(tumble):
    from matplotlib.collections import PolyCollection

    from support.internals import fig_history, prepare

    cals = [_fit(cls, tumble, seed=s, population=20, iterations=6).calibration_ for cls in CLASSES for s in range(3)]
    runs = []
    for k in range(3):
        first = cals[3 * k]
        hist = {**first.fit["history"], "over_seeds": seed_histories(cals[3 * k : 3 * k + 3])}
        runs.append(first.with_updates(fit={**first.fit, "history": hist}))
    assert runs[0].fit["history"]["over_seeds"]["seeds"] == [0, 1, 2]
    view = prepare(tumble.b_raw, runs, tumble.reference)
    for axis in ("iterations", "evaluations"):
        fig = fig_history(view, "rmse", axis)
        ax = fig.axes[0]
        assert sum(isinstance(c, PolyCollection) for c in ax.collections) == 3  # one IQR band per method
        line = ax.get_lines()[2]  # the hybrid
        y = np.asarray(runs[2].fit["history"]["over_seeds"]["rmse"])
        np.testing.assert_allclose(line.get_ydata(), np.median(y, axis=0))
        x = np.median(np.asarray(runs[2].fit["history"]["over_seeds"]["evaluations"]), axis=0)
        np.testing.assert_allclose(line.get_xdata(), x if axis == "evaluations" else np.arange(7))
        assert "median of 3 seeds" in line.get_label()
    assert ax.get_xlabel() == "candidate evaluations"
    with pytest.raises(ValueError, match="x_axis"):
        fig_history(view, "rmse", "seconds")


def test_cli_variant_preset_bounds_and_seeds(tmp_path, tumble, capsys):
    import json

    from seamag.cli import main

    data = tmp_path / "tumble.csv"
    np.savetxt(data, tumble.b_raw[:600], delimiter=",", header="x,y,z", comments="")
    cal_path = tmp_path / "cal.json"
    args = ["calibrate", str(data), "--reference", f"{tumble.reference[0]:.3f}", "--method", "psoga"]
    args += ["--set", "population=12", "--set", "iterations=4", "--set", "variant=catastrophe"]
    args += ["--set", "preset=paper", "--set", "bounds=scale=0.2,offset=3000", "--set", "n_seeds=3"]
    args += ["--seed", "7", "-o", str(cal_path)]
    assert main(args) == 0, capsys.readouterr().err
    fit = json.loads(cal_path.read_text())["fit"]
    assert fit["search"]["settings"]["variant"] == "catastrophe"
    assert fit["search"]["settings"]["preset"] == "paper"
    assert fit["search"]["bounds_from"] == "tolerances"
    assert fit["history"]["over_seeds"]["seeds"] == [7, 8, 9]
    assert len(fit["history"]["over_seeds"]["rmse"]) == 3
    for extra, words in (
        (["--set", "bounds=scale=big"], "--set bounds"),
        (["--set", "bounds=skew=1"], "bounds: unknown key"),
        (["--method", "lm", "--set", "n_seeds=2"], "--set n_seeds"),
        (["--method", "pso", "--set", "variant=better-half"], "--set variant"),
        (["--set", "variant=hybrid"], "variant"),
    ):
        capsys.readouterr()
        assert main(args[:6] + extra) == 2
        assert words in capsys.readouterr().err
