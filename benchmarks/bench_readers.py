"""Time and peak memory of delimited-text readers on one large magnetometer log.

Generates ``benchmarks/_data/readers_<N>.csv`` (t, x, y, z, roll, pitch, heading;
git-ignored, reused when present) and reads it with each candidate reader in a
fresh subprocess, so that import cost, timing and peak memory do not leak between
readers.  Every reader must produce the same (n, 7) float64 array.  Prints one
table with ratios to the fastest / leanest reader, all measured side by side in
this one run.

    .venv/bin/python benchmarks/bench_readers.py [--rows 1000000] [--repeats 3]

CPU s is user + system time of the read (all threads), less disturbed by other load than
the wall time.  Memory is the growth of the subprocess's peak resident set (``ru_maxrss``)
during the read (imports excluded), so it also counts memory that tracemalloc
cannot see (pyarrow's allocator).  Readers that are not installed are skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE / "_data"
COLUMNS = ["t", "x", "y", "z", "roll", "pitch", "heading"]


def make_file(n_rows: int, seed: int = 0, folder: Path | None = None) -> Path:
    """Write (once) a realistic survey log: 100 Hz, |B| ~ 48 000 nT, 3 decimals (in ``folder``, default ``_data``)."""
    import numpy as np

    folder = DATA if folder is None else Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"readers_{n_rows}.csv"
    if path.exists():
        return path
    rng = np.random.default_rng(seed)
    t = np.arange(n_rows) * 0.01
    heading = np.mod(t * 3.0 + rng.normal(0, 0.5, n_rows), 360.0)
    roll = 5 * np.sin(t / 7.0) + rng.normal(0, 0.2, n_rows)
    pitch = 3 * np.sin(t / 11.0) + rng.normal(0, 0.2, n_rows)
    h = np.radians(heading)
    x = 20000 * np.cos(h) + 150 + rng.normal(0, 5, n_rows)
    y = -20000 * np.sin(h) - 320 + rng.normal(0, 5, n_rows)
    z = 43000 + 400 * np.sin(np.radians(roll)) + rng.normal(0, 5, n_rows)
    data = np.column_stack([t, x, y, z, roll, pitch, heading])
    tmp = path.with_suffix(".part")
    with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        step = 100_000
        for i in range(0, n_rows, step):
            np.savetxt(fh, data[i : i + step], fmt="%.3f", delimiter=",")
    os.replace(tmp, path)
    return path


# Each reader: (imports, code that reads `path`, [code run after the measurement that sets
# `arr`, the (n, 7) float64 array, when the read itself does not]).  Converting a reader's
# table to arrays counts; seamag's Survey already holds arrays, so stacking them does not.
READERS: dict[str, tuple[str, ...]] = {
    "numpy.loadtxt": (
        "import numpy as np",
        "arr = np.loadtxt(path, delimiter=',', skiprows=1, comments=None, ndmin=2)",
    ),
    "numpy.genfromtxt": (
        "import numpy as np",
        "arr = np.genfromtxt(path, delimiter=',', skip_header=1, comments=None)",
    ),
    "pandas.read_csv(c)": (
        "import numpy as np, pandas as pd",
        "arr = pd.read_csv(path, engine='c', float_precision='round_trip').to_numpy(np.float64)",
    ),
    "pandas.read_csv(pyarrow)": (
        "import numpy as np, pandas as pd",
        "arr = pd.read_csv(path, engine='pyarrow').to_numpy(np.float64)",
    ),
    "pyarrow.csv.read_csv": (
        "import numpy as np, pyarrow.csv as pc",
        "tb = pc.read_csv(path)\narr = np.column_stack([c.to_numpy() for c in tb.columns]).astype(np.float64)",
    ),
    "csv module": (
        "import csv, numpy as np",
        "with open(path, newline='') as fh:\n"
        "    r = csv.reader(fh); next(r)\n"
        "    arr = np.array([[float(v) for v in row] for row in r], dtype=np.float64)",
    ),
    "seamag.read_table(numpy)": (
        "import numpy as np; from seamag.io import read_table",
        "s = read_table(path, _engine='numpy')",
        "arr = np.column_stack([s.t_s, s.b, s.attitude])",
    ),
}

CHILD = r"""
import json, resource, sys, time
t0 = time.perf_counter()
{imports}
t_import = time.perf_counter() - t0
path = {path!r}
ru0 = resource.getrusage(resource.RUSAGE_SELF)
rss0 = ru0.ru_maxrss
t0 = time.perf_counter()
{code}
elapsed = time.perf_counter() - t0
ru1 = resource.getrusage(resource.RUSAGE_SELF)
rss1 = ru1.ru_maxrss
cpu = ru1.ru_utime + ru1.ru_stime - ru0.ru_utime - ru0.ru_stime
{post}
import hashlib, numpy as np
arr = np.ascontiguousarray(arr, dtype=np.float64)
print(json.dumps({{"import_s": t_import, "read_s": elapsed, "cpu_s": cpu, "peak_mb": (rss1 - rss0) / 1024,
                  "shape": list(arr.shape), "digest": hashlib.sha256(arr.tobytes()).hexdigest()}}))
"""


def run_reader(name: str, path: Path) -> dict | None:
    imports, code, *post = READERS[name]
    src = CHILD.format(imports=imports, code=code, post="\n".join(post), path=str(path))
    for _attempt in range(3):
        proc = subprocess.run([sys.executable, "-c", src], capture_output=True, text=True)
        if proc.returncode >= 0:
            break
        # killed by a signal (seen once with pyarrow on a loaded machine): say so and retry
        print(f"#   {name}: child died with signal {-proc.returncode}, retrying", file=sys.stderr)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["?"])[-1]
        if "ModuleNotFoundError" in last or "ImportError" in last:
            return None
        raise RuntimeError(f"{name} failed (exit status {proc.returncode}): {last}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    ap.add_argument("--repeats", type=int, default=3, help="runs per reader (best time, median memory)")
    ap.add_argument("--small-rows", type=int, default=12_000, help="second, small file (0: skip)")
    ap.add_argument("--only", nargs="*", help="reader names to run (default: all)")
    args = ap.parse_args(argv)

    names = args.only or list(READERS)
    sizes = [args.rows] + ([args.small_rows] if args.small_rows else [])
    print(
        f"# {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        file=sys.stderr,
    )
    load0 = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    results: dict[int, dict[str, dict]] = {}
    for n in sizes:
        path = make_file(n)
        size_mb = path.stat().st_size / 1e6
        print(f"# {path.name}: {n} rows, {size_mb:.1f} MB", file=sys.stderr)
        results[n] = {}
        for name in names:
            runs = []
            for _ in range(args.repeats):
                r = run_reader(name, path)
                if r is None:
                    break
                runs.append(r)
            if not runs:
                print(f"# {name}: not installed, skipped", file=sys.stderr)
                continue
            digests = {r["digest"] for r in runs}
            best = min(runs, key=lambda r: r["read_s"])
            best["cpu_s"] = min(r["cpu_s"] for r in runs)
            mem = sorted(r["peak_mb"] for r in runs)[len(runs) // 2]
            results[n][name] = dict(best, peak_mb=mem, consistent=len(digests) == 1)
            print(f"#   {name}: {best['read_s']:.3f} s", file=sys.stderr)

    big = results[args.rows]
    ref_digest = big.get("numpy.loadtxt", next(iter(big.values())))["digest"]
    fastest = min(r["read_s"] for r in big.values())
    leanest = max(min(r["peak_mb"] for r in big.values()), 1.0)
    small = results.get(args.small_rows, {})
    load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
    print(
        f"{os.cpu_count()} CPUs, Python {platform.python_version()}, load average before/after: "
        f"{load0} / {load}; best of {args.repeats} runs, each in a fresh process"
    )
    print()
    print(
        f"| reader | import s | {args.rows:,} rows: read s | × fastest | CPU s | peak MB | × leanest "
        f"| {args.small_rows:,} rows: read s | same values |"
    )
    print("|---|--:|--:|--:|--:|--:|--:|--:|---|")
    for name, r in sorted(big.items(), key=lambda kv: kv[1]["read_s"]):
        same = "yes" if r["digest"] == ref_digest and r["consistent"] else "NO"
        small_s = f"{small[name]['read_s']:.4f}" if name in small else "-"
        print(
            f"| {name} | {r['import_s']:.3f} | {r['read_s']:.3f} | {r['read_s'] / fastest:.1f} | {r['cpu_s']:.2f} "
            f"| {r['peak_mb']:.0f} | {max(r['peak_mb'], 1.0) / leanest:.1f} | {small_s} | {same} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
