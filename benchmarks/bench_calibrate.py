"""seamag.calibrate end to end against scipy.optimize.least_squares on the same cost (issue 10).

seamag: the whole call — validation, start, lm on the geometric cost, uncertainty,
identifiability, coverage profile, mirror/anchor checks, the Calibration. scipy: only the
minimisation of the same residual with seamag's analytic Jacobian, from the identity start
(R = I, h = 0) with the parameter scales given (x_scale), trust-region reflective and lm.
Prints the ratio side by side in one run; no pass/fail. ``--old SRC`` measures another tree's
``src/`` in a subprocess too (each tree against its own least_squares runs, alternated, best of).
"""

from __future__ import annotations

import os

# One BLAS thread for both sides: on a shared 2-core machine a multi-threaded BLAS made trf's time
# swing between 46 and 650 ms from one run to the next (thread contention, not the algorithm).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import inspect  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

import seamag  # noqa: E402
from seamag.estimators._objective import ScalarProblem  # noqa: E402

N = 36_000


def best_of(fn, repeats=5):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def measure() -> dict:
    """This process's seamag (whichever ``src`` is first on the path) against least_squares, best of repeats."""
    warnings.simplefilter("ignore")
    sim = seamag.simulate("tumble", seed=0, duration_s=N / 10)
    b, ref = sim.b_raw, sim.reference
    for _ in range(3):  # warm: the first calls' lazy imports and caches
        seamag.calibrate(b, ref)
    problem = ScalarProblem(b, ref, cost_kind="geometric")
    x0 = problem.from_data_units(np.eye(3), np.zeros(3))
    scales = np.array([1, 1e-2, 1e-2, 1, 1e-2, 1, 1e-2, 1e-2, 1e-2])

    def run(method):
        return least_squares(
            problem.residual, x0, jac=lambda t: problem.residual_jacobian(t)[1], x_scale=scales, method=method
        )

    # alternate seamag and trf three times, so that a change of the machine's load falls on both
    t_seamag = t_trf = np.inf
    for _ in range(3):
        t, cal = best_of(lambda: seamag.calibrate(b, ref), repeats=5)
        t_seamag = min(t_seamag, t)
        t, sol_trf = best_of(lambda: run("trf"), repeats=2)
        t_trf = min(t_trf, t)
    t_lm, sol_lm = best_of(lambda: run("lm"), repeats=3)
    return {
        "seamag": t_seamag,
        "trf": t_trf,
        "lm": t_lm,
        "cost": problem.cost(problem.from_data_units(cal.matrix, cal.offset)),
        "cost_trf": 2 * sol_trf.cost,
        "cost_lm": 2 * sol_lm.cost,
    }


def stages(repeats: int = 7) -> list[tuple[str, float]]:
    """Where one warm ``seamag.calibrate`` of the 36 000 samples spends its time: each stage's best (s).

    Each stage is timed inclusively (what it calls counts in it) by wrapping the function where the
    pipeline looks it up; the best over ``repeats`` calls is kept per stage.
    """
    from seamag import _calibrate
    from seamag.estimators import _base, _lm, _pipeline, _scalar_finish

    warnings.simplefilter("ignore")
    sim = seamag.simulate("tumble", seed=0, duration_s=N / 10)
    b, ref = sim.b_raw, sim.reference
    spent: dict[str, float] = {}

    def watch(owner, name, label):
        f = getattr(owner, name)

        def g(*a, **k):
            t0 = time.perf_counter()
            try:
                return f(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0

        static = isinstance(inspect.getattr_static(owner, name), staticmethod)
        setattr(owner, name, staticmethod(g) if static else g)

    watch(_base.ScalarEstimator, "_validate", "input checks")
    watch(_base.ScalarEstimator, "_start", "closed-form start")
    watch(_lm.LMCalibrator, "_lm", "lm (subset, then the full record)")
    watch(_base, "_anchor", "anchor test (weak directions)")
    watch(_base.ScalarEstimator, "_corrected_plane", "corrected plane (mirror test)")
    watch(_scalar_finish, "_magnitude", "finish: corrected |B| (spike test)")
    watch(_scalar_finish, "spike_warning", "finish: spike test")
    watch(_scalar_finish.ScalarFinish, "_information", "finish: information matrix")
    watch(_scalar_finish.ScalarFinish, "_covariance", "finish: covariance (HAC scores, widening)")
    watch(_pipeline, "total_field_metrics", "finish: metrics")
    watch(_scalar_finish, "_with_coverage", "finish: coverage-gap profile")
    watch(_scalar_finish.ScalarFinish, "_finish", "finish, all")
    watch(_calibrate, "saturation_mask", "model check: saturation")
    watch(_calibrate, "check_against_data", "model check")
    best: dict[str, float] = {}
    for k in range(repeats + 2):
        spent.clear()
        t0 = time.perf_counter()
        seamag.calibrate(b, ref)
        spent["whole calibrate"] = time.perf_counter() - t0
        if k >= 2:  # warm
            for label, t in spent.items():
                best[label] = min(best.get(label, np.inf), t)
    return sorted(best.items(), key=lambda kv: -kv[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--old", metavar="SRC", help="Another tree's src/ (git archive HEAD~3 src | tar -x -C /tmp/old)."
    )
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(measure()))
        return
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} ({os.cpu_count()} cores)")
    trees = [("this tree", measure())]
    if args.old:
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(
                p for p in (os.path.abspath(args.old), os.environ.get("PYTHONPATH", "")) if p
            ),
        }
        proc = subprocess.run([sys.executable, __file__, "--child"], capture_output=True, text=True, env=env)
        if proc.returncode != 0:
            raise SystemExit(proc.stderr[-3000:])
        trees.append(("old", json.loads(proc.stdout.strip().splitlines()[-1])))
    print(f"calibrate vs least_squares, geometric cost, {N} samples (tumble), best of repeats, BLAS one thread")
    print(f"{'':50} {'time':>10} {'ratio':>8} {'cost':>14}")
    for name, r in trees:
        rows = [
            (f"seamag.calibrate (end to end), {name}", r["seamag"], r["cost"]),
            ("scipy least_squares (trf, minimisation only)", r["trf"], r["cost_trf"]),
            ("scipy least_squares (lm, minimisation only)", r["lm"], r["cost_lm"]),
        ]
        for label, t, cost in rows:
            print(f"{label:50} {t * 1e3:8.1f} ms {t / r['trf']:8.3f} {cost:14.6e}")
        ratios = f"{r['seamag'] / r['trf']:.3f}×; / least_squares(lm): {r['seamag'] / r['lm']:.3f}×"
        print(f"{name}: seamag / least_squares(trf): {ratios}")
    trf = trees[0][1]["trf"]
    print(f"\nwhere this tree's calibrate spends its time (best of 7 warm calls; share of trf's {trf * 1e3:.1f} ms)")
    for label, t in stages():
        print(f"  {label:<46}{t * 1e3:8.2f} ms {t / trf:8.3f}")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
