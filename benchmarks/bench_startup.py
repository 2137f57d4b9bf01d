"""Start-up of the command line against an empty interpreter (issue 22: ``seamag --help`` ≤ 4×,
``seamag calibrate`` on a 600-sample file ≤ 8× ``python -c pass``).

Each case is a fresh process, timed around ``subprocess.run`` from outside (interpreter
start, imports, the run and exit); the cases are alternated round by round, so that a change in
the machine's load falls on all of them, and the best of ``--repeats`` is kept; the ratio is
against ``python -c pass`` measured in the same rounds. ``python -c 'import numpy'`` is the floor
of any command that computes. Python's bytecode cache is on (``PYTHONDONTWRITEBYTECODE`` removed
from the children's environment, one warm-up round first), as on a user's machine: without it
every run compiles seamag's ~200 modules again (0.3 s). ``--old SRC`` times another source tree
too (``PYTHONPATH=SRC``, e.g. ``git archive <commit> src | tar -x -C /tmp/old``) in the same rounds.

    .venv/bin/python benchmarks/bench_startup.py [--repeats 7] [--old /tmp/old/src]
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


def cases(csv: Path, out: Path) -> dict[str, list[str]]:
    """``{name: python arguments}``; the 600-sample calibration writes ``out``.

    ``seamag --help`` runs the console script pip installed beside the interpreter (what a user
    types; ``python -m seamag`` adds runpy's start-up).
    """
    calibrate = ["-m", "seamag", "calibrate", str(csv), "--reference", "38000", "-o", str(out), "--overwrite"]
    return {
        "python -c pass": ["-c", "pass"],
        "python -c 'import numpy'": ["-c", "import numpy"],
        "python -c 'import seamag'": ["-c", "import seamag"],
        "a bare click group's --help": ["-c", "import click; click.group()(lambda: None)(['--help'])"],
        "seamag --help": [str(Path(sys.executable).with_name("seamag")), "--help"],  # the console script
        "python -m seamag --help": ["-m", "seamag", "--help"],
        "seamag calibrate --help": ["-m", "seamag", "calibrate", "--help"],
        "seamag apply --help": ["-m", "seamag", "apply", "--help"],
        "seamag calibrate (600 samples)": calibrate,
    }


def run_once(args: list[str], env: dict[str, str]) -> float:
    """Wall time (s) of one ``python ARGS``."""
    t0 = time.perf_counter()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    subprocess.run([sys.executable, *args], env=env, check=True, **quiet)
    return time.perf_counter() - t0


def main() -> None:
    """Print one table: each case's best time and its ratio to ``python -c pass``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--old", default=None, help="another src folder to time the same way (PYTHONPATH)")
    args = parser.parse_args()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    trees = {"this tree": env}
    if args.old:
        trees["--old"] = dict(env, PYTHONPATH=args.old)
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "t600.csv"
        subprocess.run(
            [sys.executable, "-m", "seamag", "simulate", "tumble", "--seed", "1", "--duration", "60", "--rate", "10",
             "-o", str(csv)], env=env, check=True, capture_output=True,
        )  # fmt: skip
        table = cases(csv, Path(tmp) / "cal.json")
        runs = [(name, tree) for name in table for tree in trees if tree == "this tree" or name.startswith("seamag")]
        for name, tree in runs:  # warm-up: the bytecode caches written
            run_once(table[name], trees[tree])
        times: dict[tuple[str, str], list[float]] = {}
        for _ in range(args.repeats):
            for name, tree in runs:
                times.setdefault((name, tree), []).append(run_once(table[name], trees[tree]))
    base = min(times[("python -c pass", "this tree")])
    print(
        f"# start-up, best of {args.repeats} alternated rounds; python {platform.python_version()}, "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; bytecode cache on"
    )
    print(f"{'case':<32} {'tree':<10} {'best s':>8} {'× pass':>7}")
    for (name, tree), ts in times.items():
        print(f"{name:<32} {tree:<10} {min(ts):8.3f} {min(ts) / base:7.2f}")


if __name__ == "__main__":
    main()
