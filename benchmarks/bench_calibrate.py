"""seamag.calibrate end to end against scipy.optimize.least_squares on the same cost (issue 10).

seamag: the whole call — validation, start, lm on the geometric cost, uncertainty,
identifiability, coverage profile, mirror/anchor checks, the Calibration. scipy: only the
minimisation of the same residual with seamag's analytic Jacobian, from the identity start
(R = I, h = 0) with the parameter scales given (x_scale), trust-region reflective and lm.
Prints the ratio side by side in one run; no pass/fail.
"""

from __future__ import annotations

import os

# One BLAS thread for both sides: on a shared 2-core machine a multi-threaded BLAS made trf's time
# swing between 46 and 650 ms from one run to the next (thread contention, not the algorithm).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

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


def main() -> None:
    warnings.simplefilter("ignore")
    sim = seamag.simulate("tumble", seed=0, duration_s=N / 10)
    b, ref = sim.b_raw, sim.reference
    t_seamag, cal = best_of(lambda: seamag.calibrate(b, ref), repeats=9)
    problem = ScalarProblem(b, ref, cost_kind="geometric")
    x0 = problem.from_data_units(np.eye(3), np.zeros(3))
    scales = np.array([1, 1e-2, 1e-2, 1, 1e-2, 1, 1e-2, 1e-2, 1e-2])

    def run(method):
        return least_squares(
            problem.residual, x0, jac=lambda t: problem.residual_jacobian(t)[1], x_scale=scales, method=method
        )

    rows = [
        (
            "seamag.calibrate (end to end)",
            t_seamag,
            problem.cost(problem.from_data_units(cal.matrix, cal.offset)),
        )
    ]
    for method in ("trf", "lm"):
        t, sol = best_of(lambda m=method: run(m), repeats=3)
        rows.append((f"scipy least_squares ({method}, minimisation only)", t, 2 * sol.cost))
    print(f"calibrate vs least_squares, geometric cost, {N} samples (tumble), best of repeats")
    print(f"{'':50} {'time':>10} {'ratio':>8} {'cost':>14}")
    for name, t, cost in rows:
        print(f"{name:50} {t * 1e3:8.1f} ms {t / rows[1][1]:8.3f} {cost:14.6e}")
    print(
        f"seamag / least_squares(trf): {t_seamag / rows[1][1]:.3f}×; / least_squares(lm): {t_seamag / rows[2][1]:.3f}×"
    )


if __name__ == "__main__":
    main()
