"""Monte Carlo and timing of the terms of the vehicle's field that moves (issue 13).

* **Coverage**: ``--repeats`` records (default 100) of each kind, fresh noise, attitude and
  current schedules per repeat (the simulator's seed): the share of estimates within ±2 reported
  σ of the truth (target 90–98 %), and the bias in units of the mean σ, for
  - the 12 thruster coefficients ``c_j`` (``thrusters``, 4 thrusters, 600 s at 10 Hz, 1.5 nT), by lm
    and by the vector method;
  - the 6 temperature coefficients ``h₁``, ``s₁`` (``descent``, 1500 s, 20 → 11 °C);
  - the lag ``τ`` (``tumble`` with ``lag_s=0.25``, 300 s, vector method);
  - a state column's lag ``τ₂`` and the coefficients (``thrusters``, ``current_2`` logged 0.3 s late,
    600 s, lm, ``state_lag={"current_2": "auto"}``), with the fits each search took.
* **Time**: each term against the plain fit of its method (lm, or the vector method for the
  lag) and against plain lm, on the same 36 000-sample record, best of 9 with the fits
  interleaved (issue 13's target: ≤ 2×). Run with ``OPENBLAS_NUM_THREADS=1`` on a shared machine.

No pass/fail: ``docs/moving_field.md`` quotes the numbers.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

import seamag


def _coverage(errors: np.ndarray, stds: np.ndarray) -> tuple[float, float]:
    z = errors / stds
    return float(np.mean(np.abs(z) <= 2.0)), float(np.mean(errors) / np.mean(stds))


def thrusters(repeats: int) -> None:
    errs, stds = [], []
    for seed in range(repeats):
        sim = seamag.simulate("thrusters", seed=1000 + seed, duration_s=600)
        state = {k: sim.columns[k] for k in sim.truth["state"]["names"]}
        cal = seamag.calibrate(sim.b_raw, sim.reference, state=state)
        errs.append(np.array(cal.state["coefficients"]) - np.array(sim.truth["state"]["coefficients"]))
        stds.append(np.array(cal.state["std"]))
    e, s = np.array(errs).reshape(repeats, -1), np.array(stds).reshape(repeats, -1)
    cover = np.mean(np.abs(e / s) <= 2.0, axis=0)
    print(f"thrusters: {repeats} repeats × 12 coefficients (nT/A)")
    print(f"  ±2σ coverage, all coefficients: {100 * np.mean(np.abs(e / s) <= 2):.1f} %")
    print(f"  per coefficient: {100 * cover.min():.0f}–{100 * cover.max():.0f} %")
    print(f"  |bias| / mean σ: max {np.max(np.abs(e.mean(axis=0)) / s.mean(axis=0)):.2f}")
    print(f"  mean σ: {s.mean():.4f} nT/A; RMS error {np.sqrt(np.mean(e**2)):.4f} nT/A")


def vector_thrusters(repeats: int) -> None:
    errs, stds = [], []
    for seed in range(repeats):
        sim = seamag.simulate("thrusters", seed=4000 + seed, duration_s=600)
        state = {k: sim.columns[k] for k in sim.truth["state"]["names"]}
        cal = seamag.calibrate(
            sim.b_raw, method="vector", attitude=sim.attitude, field_ned=sim.field_ned[0], state=state
        )
        errs.append(np.array(cal.state["coefficients"]) - np.array(sim.truth["state"]["coefficients"]))
        stds.append(np.array(cal.state["std"]))
    e, s = np.array(errs).reshape(repeats, -1), np.array(stds).reshape(repeats, -1)
    cover = np.mean(np.abs(e / s) <= 2.0, axis=0)
    print(f"thrusters, vector method: {repeats} repeats × 12 coefficients (nT/A)")
    print(
        f"  ±2σ coverage {100 * np.mean(np.abs(e / s) <= 2):.1f} % ({100 * cover.min():.0f}–{100 * cover.max():.0f} %)"
    )
    print(f"  |bias| / mean σ: max {np.max(np.abs(e.mean(axis=0)) / s.mean(axis=0)):.2f}; mean σ {s.mean():.4f} nT/A")


def descent(repeats: int) -> None:
    errs, stds = [], []
    for seed in range(repeats):
        sim = seamag.simulate("descent", seed=2000 + seed, duration_s=1500)
        cal = seamag.calibrate(
            sim.b_raw, sim.reference, temperature=sim.columns["temperature"], temperature_reference=20.0
        )
        tr = sim.truth["temperature"]
        c = cal.temperature["coefficients"]
        errs.append(np.concatenate([np.subtract(c[k], tr[k]) for k in ("offset_drift", "scale_drift")]))
        stds.append(np.concatenate([cal.temperature["std"][k] for k in ("offset_drift", "scale_drift")]))
    e, s = np.array(errs), np.array(stds)
    z = e / s
    print(f"descent: {repeats} repeats × 6 coefficients (h₁ nT/°C, s₁ 1/°C)")
    for k, name in enumerate(["h1_x", "h1_y", "h1_z", "s1_x", "s1_y", "s1_z"]):
        bias = np.mean(e[:, k]) / np.mean(s[:, k])
        print(f"  {name}: ±2σ coverage {100 * np.mean(np.abs(z[:, k]) <= 2):5.1f} %, bias {bias:+.2f}σ")
    print(f"  all: {100 * np.mean(np.abs(z) <= 2):.1f} %")


def lag(repeats: int) -> None:
    errs, stds = [], []
    for seed in range(repeats):
        sim = seamag.simulate("tumble", seed=3000 + seed, duration_s=300, lag_s=0.25)
        cal = seamag.calibrate(
            sim.b_raw,
            method="vector",
            attitude=sim.attitude,
            field_ned=sim.field_ned[0],
            times=sim.columns["t"],
            lag="auto",
        )
        errs.append(cal.lag_s - 0.25)
        stds.append(cal.lag_std_s)
    e, s = np.array(errs), np.array(stds)
    cover, bias = _coverage(e, s)
    print(f"lag: {repeats} repeats, τ = 0.25 s at 10 Hz, tumble (≤ 30 °/s)")
    print(f"  ±2σ coverage {100 * cover:.1f} %, bias {bias:+.2f}σ, max |error| {np.max(np.abs(e)) * 1e3:.3f} ms")
    print(f"  mean σ {np.mean(s) * 1e3:.4f} ms")


def state_lag(repeats: int) -> None:
    errs, stds, c_err, c_std, fits, secs = [], [], [], [], [], []
    for seed in range(repeats):
        sim = seamag.simulate("thrusters", seed=5000 + seed, duration_s=600, state_lag={"current_2": 0.3})
        names = sim.truth["state"]["names"]
        state = {k: sim.columns[k] for k in names}
        t0 = time.perf_counter()
        cal = seamag.calibrate(
            sim.b_raw, sim.reference, state=state, times=sim.columns["t"], state_lag={"current_2": "auto"}
        )
        secs.append(time.perf_counter() - t0)
        errs.append(cal.state["lag_s"][1] - 0.3)
        stds.append(cal.state["lag_std_s"][1])
        c_err.append(np.array(cal.state["coefficients"]) - np.array(sim.truth["state"]["coefficients"]))
        c_std.append(np.array(cal.state["std"]))
        fits.append(cal.fit["state_lag"]["fits"])
    e, s = np.array(errs), np.array(stds)
    cover, bias = _coverage(e, s)
    ce, cs = np.array(c_err).reshape(repeats, -1), np.array(c_std).reshape(repeats, -1)
    per = np.mean(np.abs(ce / cs) <= 2.0, axis=0)
    print(f"state-column lag: {repeats} repeats, current_2 logged 0.3 s late (thrusters, 600 s at 10 Hz, lm)")
    print(
        f"  τ: ±2σ coverage {100 * cover:.1f} %, bias {bias:+.2f}σ, error std {1e3 * np.std(e):.2f} ms, "
        f"mean σ {1e3 * np.mean(s):.2f} ms, max |error| {1e3 * np.max(np.abs(e)):.2f} ms"
    )
    print(
        f"  coefficients: ±2σ coverage {100 * np.mean(np.abs(ce / cs) <= 2):.1f} % "
        f"({100 * per.min():.0f}–{100 * per.max():.0f} %), "
        f"|bias| ≤ {np.max(np.abs(ce.mean(axis=0)) / cs.mean(axis=0)):.2f}σ"
    )
    print(f"  fits per search: median {int(np.median(fits))}; time median {np.median(secs):.3f} s")


ROUNDS = 9


def _rounds(fs: dict, k: int = ROUNDS) -> dict:
    """Wall-clock times (s) of each callable over ``k`` rounds, run in turn within each round.

    Interleaved, so that load on a shared machine hits the fits of one round alike: the ratios are
    taken within each round, then their median.
    """
    times = {name: [] for name in fs}
    for _ in range(k):
        for name, f in fs.items():
            t0 = time.perf_counter()
            f()
            times[name].append(time.perf_counter() - t0)
    return {name: np.array(v) for name, v in times.items()}


def timing() -> None:
    print(
        f"time on 36 000 samples (best of {ROUNDS} rounds, interleaved; ratios: median over the rounds of "
        "the ratio within each round)"
    )
    print(f"  {'':34s} {'terms':>8s} {'plain':>8s} {'ratio':>7s} {'plain lm':>9s} {'ratio to lm':>12s}")

    def row(label, t, lm_key="plain"):
        terms, plain, lm = t["terms"], t["plain"], t[lm_key]
        print(
            f"  {label:34s} {terms.min():7.3f}s {plain.min():7.3f}s {np.median(terms / plain):6.2f}× "
            f"{lm.min():8.3f}s {np.median(terms / lm):11.2f}×"
        )

    thr = seamag.simulate("thrusters", seed=1, duration_s=3600)
    state = {k: thr.columns[k] for k in thr.truth["state"]["names"]}
    t = _rounds(
        {
            "plain": lambda: seamag.calibrate(thr.b_raw, thr.reference),
            "terms": lambda: seamag.calibrate(thr.b_raw, thr.reference, state=state),
        }
    )
    row("lm, 4 state columns (thrusters)", t)
    de = seamag.simulate("descent", seed=1, duration_s=3600)
    temp = de.columns["temperature"]
    t = _rounds(
        {
            "plain": lambda: seamag.calibrate(de.b_raw, de.reference),
            "terms": lambda: seamag.calibrate(de.b_raw, de.reference, temperature=temp),
        }
    )
    row("lm, linear temperature (descent)", t)
    tu = seamag.simulate("tumble", seed=1, duration_s=3600, lag_s=0.25)
    kw = dict(method="vector", attitude=tu.attitude, field_ned=tu.field_ned[0])
    t = _rounds(
        {
            "lm": lambda: seamag.calibrate(tu.b_raw, tu.reference),
            "plain": lambda: seamag.calibrate(tu.b_raw, **kw),
            "terms": lambda: seamag.calibrate(tu.b_raw, times=tu.columns["t"], lag="auto", **kw),
        }
    )
    row("vector, lag auto (tumble)", t, "lm")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--only", choices=["thrusters", "vector", "descent", "lag", "statelag", "timing"], default=None)
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    runs = (
        ("thrusters", thrusters),
        ("vector", vector_thrusters),
        ("descent", descent),
        ("lag", lag),
        ("statelag", state_lag),
    )
    for name, run in runs:
        if args.only in (None, name):
            run(args.repeats)
    if args.only in (None, "timing"):
        timing()


if __name__ == "__main__":
    main()
