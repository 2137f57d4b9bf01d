"""Time and peak memory of ``seamag.calibrate`` (method lm) against the number of samples, up to 10 million.

Each size runs in a fresh subprocess: the readings (a noisy sphere, 3 nT noise, 36 000 nT) are
generated in place, a warm-up calibration on 50 000 of them loads what the first call imports,
then the growth of the peak resident set (``ru_maxrss``) during ``calibrate`` is what the
calibration itself needed beyond its (n, 3) input, and its wall time over n the µs per sample
(BLAS on one thread). The second table splits the peak by stage with tracemalloc (numpy reports
its buffers to it) at a smaller size. docs/benchmarks.md quotes the numbers.

    .venv/bin/python benchmarks/bench_calibrate_memory.py [--sizes 1000000,10000000] [--old SRC] [--repeats 3]
        [--scenario level-spin] [--stages 0]

``--old SRC`` runs each size with another tree's ``src/`` too (``git archive HEAD~3 src | tar -x -C
/tmp/old`` gives one), so that before and after are printed side by side in one run; with
``--repeats N`` the trees alternate N times per size and the best time of each is kept (the
machine is shared: the load average is printed before and after).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = """
import json, resource, sys, time, warnings
import numpy as np
import seamag
n = int(sys.argv[1])
with warnings.catch_warnings():  # warm: the first call's lazy imports and caches are not the record's cost
    warnings.simplefilter("ignore")
    _u = np.random.default_rng(1).normal(size=(50_000, 3))
    _u /= np.linalg.norm(_u, axis=1, keepdims=True)
    seamag.calibrate(_u * 36000.0 + [420.0, -260.0, 610.0], reference=36000.0)
    del _u
scenario = sys.argv[2] if len(sys.argv) > 2 else ""
reference = 36000.0
if scenario:  # a simulated manoeuvre (its simulation's own peak may hide part of the calibration's)
    sim = seamag.simulate(scenario, seed=0, duration_s=n / 10)
    b = np.ascontiguousarray(sim.b_raw)
    reference = float(np.mean(sim.reference))
    del sim
else:
    rng = np.random.default_rng(0)
    b = np.empty((n, 3))
    step = 100_000  # small blocks: their temporaries (10 MB) must not set the baseline's peak
    for i in range(0, n, step):  # in place, so the baseline holds the input and little else
        u = rng.normal(size=(min(step, n - i), 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        b[i : i + step] = u * 36000.0 @ np.diag([1.05, 0.98, 1.01]).T + [420.0, -260.0, 610.0]
        b[i : i + step] += rng.normal(scale=3.0, size=(min(step, n - i), 3))
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
t0 = time.perf_counter()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    cal = seamag.calibrate(b, reference=reference)
dt = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({"n": n, "input": b.nbytes, "base": base, "extra": peak - base, "s": dt, "nit": cal.fit["nit"],
                  "offset": [float(v) for v in cal.offset]}))
"""

STAGES = """
import functools, json, sys, tracemalloc, warnings
import numpy as np
import seamag
from seamag import _calibrate
from seamag.estimators import _anchor, _base, _lm, _objective, _pipeline, _scalar_finish
n = int(sys.argv[1])
rng = np.random.default_rng(0)
u = rng.normal(size=(n, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
b = u * 36000.0 + [420.0, -260.0, 610.0] + rng.normal(scale=3.0, size=(n, 3)); del u
peaks, stack = {}, []
def watch(owner, name, label):
    # tracemalloc has one peak: a stage's own peak survives the reset of a stage inside it
    # because every reset first hands the peak so far to the stages still open (the stack).
    f = getattr(owner, name)
    @functools.wraps(f)
    def g(*a, **k):
        cur, pk = tracemalloc.get_traced_memory()
        for frame in stack:
            frame[1] = max(frame[1], pk)
        stack.append([cur, cur]); tracemalloc.reset_peak()
        try:
            return f(*a, **k)
        finally:
            pk = tracemalloc.get_traced_memory()[1]
            start, top = stack.pop()
            for frame in stack:
                frame[1] = max(frame[1], pk)
            tracemalloc.reset_peak()
            peaks[label] = max(peaks.get(label, 0), max(top, pk) - start)
    setattr(owner, name, g)
watch(_base, "checked_readings", "input validation (checked_readings)")
watch(_objective.ScalarProblem, "residual_jacobian", "one residual + Jacobian (n, 9)")
watch(_lm, "levenberg_marquardt", "Levenberg-Marquardt loop")
watch(_scalar_finish, "_gram", "information matrix (chunked)")
watch(_anchor, "_gram", "information matrix (chunked)")  # the anchor's weak-direction test
watch(_base, "plane_of_rows", "corrected record's plane (chunked)")
watch(_scalar_finish, "spike_warning", "spike rows (one (n,) residual)")
watch(_scalar_finish, "residual_score_blocks", "HAC score blocks (chunked)")
watch(_pipeline, "total_field_metrics", "total-field metrics (chunked)")
watch(_scalar_finish, "_with_coverage", "coverage-gap profile")
watch(_scalar_finish.ScalarFinish, "_finish", "metrics + uncertainty (_finish)")
watch(_calibrate, "check_against_data", "model check after the fit")
watch(seamag, "calibrate", "whole calibrate")
tracemalloc.start()
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    seamag.calibrate(b, reference=36000.0)
print(json.dumps(peaks))
"""


def run(code: str, n: int, src: str | None = None, scenario: str = "") -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    if src is not None:  # another tree's seamag (``--old``): its src/ first on the path
        env["PYTHONPATH"] = os.pathsep.join(p for p in (src, env.get("PYTHONPATH", "")) if p)
    args = [sys.executable, "-c", code, str(n)] + ([scenario] if scenario else [])
    proc = subprocess.run(args, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-3000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100000,1000000,10000000")
    parser.add_argument("--stages", type=int, default=1_000_000, help="Samples for the per-stage split.")
    parser.add_argument(
        "--old",
        metavar="SRC",
        help="Another tree's src/ folder (e.g. an export of an earlier commit): each size runs with it too, "
        "side by side in the same run.",
    )
    parser.add_argument("--repeats", type=int, default=1, help="Runs per size and tree, alternating; best time kept.")
    parser.add_argument(
        "--scenario",
        default="",
        help="A seamag.simulate scenario (level-spin, paper-spin, ...) instead of the noisy sphere: its time; "
        "its memory is floored by the simulation's own peak.",
    )
    args = parser.parse_args()
    mb = 2**20
    trees = [("this tree", None)] + ([("old", os.path.abspath(args.old))] if args.old else [])
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())} ({os.cpu_count()} cores)")
    print(
        f"{'tree':>10}{'samples':>11}{'input MB':>10}{'calibrate peak MB':>19}{'bytes/sample':>14}"
        f"{'× input':>9}{'time s':>8}{'µs/sample':>11}{'nit':>5}"
    )
    for n in (int(s) for s in args.sizes.split(",")):
        best: dict[str, dict] = {}
        for rep in range(max(args.repeats, 1)):
            for name, src in trees[:: -1 if rep % 2 == 0 else 1]:  # alternate which tree runs first
                r = run(CHILD, n, src, args.scenario)
                kept = best.get(name)
                if kept is None:
                    best[name] = r
                else:  # the best time, the largest peak
                    kept["s"] = min(kept["s"], r["s"])
                    kept["extra"] = max(kept["extra"], r["extra"])
        for name, _ in trees[::-1]:
            r = best[name]
            print(
                f"{name:>10}{n:>11}{r['input'] / mb:10.0f}{r['extra'] / mb:19.0f}{r['extra'] / n:14.0f}"
                f"{r['extra'] / r['input']:9.1f}{r['s']:8.2f}{r['s'] / n * 1e6:11.3f}{r['nit']:>5}"
            )
        if len(trees) > 1:
            new, old = best["this tree"], best["old"]
            shift = max(abs(a - b) for a, b in zip(new["offset"], old["offset"]))
            print(
                f"{'':>10}{n:>11}  this tree / old: time {new['s'] / old['s']:.2f}x, peak "
                f"{new['extra'] / max(old['extra'], 1):.2f}x; offsets differ by at most {shift:.2e} (data units)"
            )
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    if args.stages <= 0:
        return
    peaks = run(STAGES, args.stages)
    print(
        f"\npeak by stage at {args.stages} samples (tracemalloc, beyond what was allocated before the stage; "
        "the chunks' fixed workspaces count too)"
    )
    for label, value in peaks.items():
        print(f"  {label:<36}{value / mb:8.0f} MB {value / args.stages:6.0f} B/sample")


if __name__ == "__main__":
    main()
