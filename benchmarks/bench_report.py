"""The report's cost against the calibration it reports (issue 22: ``calibrate --report`` ≤ 1.5×).

One simulated tumble of ``--samples`` samples (36 000: an hour at 10 Hz) with attitude and the
IGRF site; ``seamag calibrate`` on it, with and without ``--report``, each a fresh process timed
from outside (interpreter start, imports, the fit, the outputs), the two alternated so that a
change in the machine's load falls on both; the best of ``--repeats`` each, and their ratio.
A second table times the report's steps in one warm process (``write_report``'s progress), to
show where the rest goes.

    .venv/bin/python benchmarks/bench_report.py [--samples 36000] [--repeats 5] [--old /tmp/old/src]

``--old SRC`` times another source tree the same way in the same run (``PYTHONPATH=SRC``, e.g.
``git archive 4fe82da src | tar -x -C /tmp/old``), for a before/after.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SITE, DATE = "-37.65,50.40,3000", "2019-01-01"


def _run(args: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "seamag", *args], env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"seamag {' '.join(args[:2])} failed ({done.returncode}): {done.stderr.strip()[-400:]}")
    return time.perf_counter() - t0


def _imports_matplotlib(args: list[str], env: dict[str, str]) -> bool:
    """Whether ``seamag ARGS`` imports matplotlib (the command run in-process, ``sys.modules`` after)."""
    code = (
        "import sys; from seamag.cli import main; main(" + repr(["-q", *args]) + "); "
        "print(any(m.split('.')[0] == 'matplotlib' for m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    return done.stdout.strip().splitlines()[-1:] == ["True"]


def _steps(csv: Path, cal_path: Path) -> list[tuple[str, float]]:
    """Seconds per step of the report in this process (matplotlib's import falls in the first figure)."""
    import numpy as np

    import seamag
    from seamag.report import render_report

    cal = seamag.load_calibration(cal_path)
    d = np.loadtxt(csv, delimiter=",", skiprows=1)
    marks: list[tuple[str, float]] = []
    rep = render_report(
        b_raw=d[:, 1:4],
        calibrations=[cal],
        reference=cal.reference["total"],
        t_s=d[:, 0],
        attitude=d[:, 4:7],
        progress=lambda step, done, total: marks.append((step, time.perf_counter())),
    )
    end = time.perf_counter()
    out = [(a[0], b[1] - a[1]) for a, b in zip(marks, marks[1:] + [("end", end)])]
    out.append((f"page ({len(rep.html) / 1e6:.1f} MB, {len(rep.figures)} figures)", 0.0))
    return out


def main() -> None:
    """Print the end-to-end ratio and the report's steps."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=36_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--old", default=None, help="another src folder to time the same way (PYTHONPATH)")
    args = parser.parse_args()
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    trees = {"this tree": env}
    if args.old:
        trees["--old"] = dict(env, PYTHONPATH=args.old)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        csv = d / "tumble.csv"
        duration = args.samples / 10.0
        subprocess.run(
            [sys.executable, "-m", "seamag", "simulate", "tumble", "--seed", "1", "--duration", f"{duration:g}",
             "-o", str(csv)], env=env, check=True, capture_output=True,
        )  # fmt: skip
        base = ["calibrate", str(csv), "--site", SITE, "--date", DATE, "-o", str(d / "cal.json"), "--overwrite"]
        times: dict[tuple[str, str], list[float]] = {}
        for _ in range(args.repeats):
            for tree, tree_env in trees.items():
                times.setdefault((tree, "calibrate"), []).append(_run(base, tree_env))
                report = [*base, "--report", str(d / "report.html")]
                times.setdefault((tree, "calibrate --report"), []).append(_run(report, tree_env))
        size = (d / "report.html").stat().st_size
        page = [*base, "--report", str(d / "report.html")]
        imported = {tree: _imports_matplotlib(page, tree_env) for tree, tree_env in trees.items()}
        print(
            f"# calibrate --report against calibrate, {args.samples} samples, best of {args.repeats} (fresh processes,"
            f" alternated); python {platform.python_version()}, {os.cpu_count()} cores,"
            f" load {os.getloadavg()[0]:.1f}"
        )
        print(f"{'case':<22} {'tree':<10} {'best s':>8} {'median s':>9} {'ratio':>6} {'report s':>9}")
        for tree in trees:
            plain, rep = times[(tree, "calibrate")], times[(tree, "calibrate --report")]
            b, r = min(plain), min(rep)
            for case, ts, ratio in (("calibrate", plain, 1.0), ("calibrate --report", rep, r / b)):
                extra = f"{r - b:9.2f}" if case != "calibrate" else ""
                print(f"{case:<22} {tree:<10} {min(ts):8.2f} {sorted(ts)[len(ts) // 2]:9.2f} {ratio:6.2f} {extra}")
        print(f"# the page (this tree): {size / 1e6:.2f} MB")
        print("# matplotlib imported by calibrate --report: " + ", ".join(f"{t} {'yes' if v else 'no'}"
                                                                        for t, v in imported.items()))  # fmt: skip
        print("# the report's steps in one warm process (s)")
        for step, seconds in _steps(csv, d / "cal.json"):
            print(f"  {step:<40} {seconds:6.3f}" if seconds else f"  {step}")


if __name__ == "__main__":
    main()
