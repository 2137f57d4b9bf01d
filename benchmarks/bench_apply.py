"""Throughput of ``seamag apply`` against the same job done in memory with pyarrow and with numpy.

"The same job" is the whole pipeline each needs: read the CSV, ``(B − h) @ W.T`` and ``|B_cal|``,
write every input column plus the four new ones. Issue 22's baseline is pyarrow's: its
multi-threaded CSV reader into a table, the matmul in numpy, its CSV writer (shortest round-trip
floats, like seamag's); numpy's is ``np.loadtxt`` + ``np.savetxt`` (``%.17g``). ``seamag apply``
streams the file in chunks and copies the input lines unchanged. Each side runs in a fresh
subprocess, timed around the work, with its peak resident memory; the runs alternate, best of
``--repeats``. The baselines import numpy and pyarrow before their clock starts, so seamag's
"work" is timed the same way (the command's modules and pyarrow imported first, the import timed
apart: "+ imports" is what a fresh ``seamag apply`` pays on top, the interpreter's start aside).
Prints one table with the ratios, measured side by side in this run (goals: seamag ≥ 100 % of
pyarrow's rows/s at ≤ 200 MiB; ≥ 50 % of numpy's), and the load average.

    .venv/bin/python benchmarks/bench_apply.py [--rows 1000000] [--repeats 3] [--no-numpy]
        [--old SRC] [--data DIR]

``--old SRC`` runs another tree's ``src/`` beside this one (``git archive HEAD src | tar -x -C
/tmp/old`` gives one, then ``--old /tmp/old/src``) and checks that both write the same bytes.
The input is ``bench_readers.py``'s survey log (``readers_<N>.csv`` in ``--data``, default
``benchmarks/_data``: t, x, y, z, roll, pitch, heading at 100 Hz, 3 decimals), generated once and
reused; the 10⁷-row file is about 600 MB (``--data /tmp/...``, and delete it after).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from bench_readers import make_file  # noqa: E402 - the same survey log, generated once for both

#: Every child script starts with this: its peak resident set, MiB.
HWM = """
def hwm():  # peak resident set of this process, MiB (VmHWM: unlike ru_maxrss, not inherited across exec)
    return [int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM")][0] / 1024
"""

SEAMAG = (
    HWM
    + """
import json, sys, time
t0 = time.perf_counter()
from seamag.cli import main
import seamag.cli._apply, seamag.workflow  # the command's modules, as the baselines import theirs first
try:
    import pyarrow, pyarrow.csv, pyarrow.compute  # what apply imports on its first block
except ImportError:
    pass
t1 = time.perf_counter()
rss0 = hwm()
code = main(["-q", "apply", sys.argv[1], sys.argv[2], "-o", sys.argv[3], "--overwrite"])
dt = time.perf_counter() - t1
assert code == 0
print(json.dumps({"s": dt, "import_s": t1 - t0, "rss_mb": hwm(), "import_rss_mb": rss0}))
"""
)

NUMPY = (
    HWM
    + """
import json, sys, time
t00 = time.perf_counter()
import numpy as np
import_s = time.perf_counter() - t00
import_rss_mb = hwm()
cal = json.load(open(sys.argv[1]))
w, h = np.array(cal["matrix"]), np.array(cal["offset"])
t0 = time.perf_counter()
data = np.loadtxt(sys.argv[2], delimiter=",", skiprows=1)
t1 = time.perf_counter()
corrected = (data[:, 1:4] - h) @ w.T
f = np.linalg.norm(corrected, axis=1)
t2 = time.perf_counter()
out = np.column_stack([data, corrected, f])
header = open(sys.argv[2]).readline().strip() + ",x_cal,y_cal,z_cal,f_cal"
np.savetxt(sys.argv[3], out, fmt="%.17g", delimiter=",", header=header, comments="")
t3 = time.perf_counter()
print(json.dumps({"s": t3 - t0, "load_s": t1 - t0, "matmul_s": t2 - t1, "save_s": t3 - t2,
                  "import_s": import_s, "import_rss_mb": import_rss_mb,
                  "rss_mb": hwm()}))
"""
)


PYARROW = (
    HWM
    + """
import json, sys, time
class _NoPandas:  # pyarrow's numpy conversions would import pandas (0.3-0.8 s), which the job does not need
    def find_spec(self, name, path=None, target=None):
        if name == "pandas" or name.startswith("pandas."):
            raise ImportError("pandas left out of the baseline")
sys.meta_path.insert(0, _NoPandas())
t00 = time.perf_counter()
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import_s = time.perf_counter() - t00
import_rss_mb = hwm()
cal = json.load(open(sys.argv[1]))
w, h = np.array(cal["matrix"]), np.array(cal["offset"])
t0 = time.perf_counter()
table = pacsv.read_csv(sys.argv[2])
t1 = time.perf_counter()
b = np.column_stack([table.column(c).to_numpy() for c in ("x", "y", "z")])
corrected = (b - h) @ w.T
f = np.linalg.norm(corrected, axis=1)
t2 = time.perf_counter()
for i, name in enumerate(("x_cal", "y_cal", "z_cal")):
    table = table.append_column(name, pa.array(corrected[:, i]))
table = table.append_column("f_cal", pa.array(f))
pacsv.write_csv(table, sys.argv[3])
t3 = time.perf_counter()
print(json.dumps({"s": t3 - t0, "load_s": t1 - t0, "matmul_s": t2 - t1, "save_s": t3 - t2,
                  "import_s": import_s, "import_rss_mb": import_rss_mb,
                  "rss_mb": hwm()}))
"""
)


def make_calibration(data: Path, folder: Path) -> Path:
    import warnings

    import numpy as np

    import seamag

    b = np.loadtxt(data, delimiter=",", skiprows=1, max_rows=20000)[:, 1:4]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cal = seamag.calibrate(b, reference=float(np.median(np.linalg.norm(b, axis=1))))
    path = folder / "cal.json"
    cal.save(path, overwrite=True)
    return path


def run(code: str, *args: Path, src: str | None = None) -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    if src is not None:  # another tree's seamag (``--old``): its src/ first on the path
        env["PYTHONPATH"] = os.pathsep.join(p for p in (src, env.get("PYTHONPATH", "")) if p)
    proc = subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-3000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for piece in iter(lambda: fh.read(1 << 20), b""):
            h.update(piece)
    return h.hexdigest()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-numpy", action="store_true", help="leave numpy's loadtxt/savetxt out (slow at 10^7)")
    parser.add_argument("--old", default=None, help="another tree's src/ folder, run beside this one")
    parser.add_argument("--data", default=None, help="folder of the input file (default benchmarks/_data)")
    args = parser.parse_args()

    data = make_file(args.rows, folder=None if args.data is None else Path(args.data))
    mb = data.stat().st_size / 2**20
    load0 = os.getloadavg()
    digests: dict[str, set[str]] = {}
    with tempfile.TemporaryDirectory(dir=args.data) as d:
        folder = Path(d)
        cal = make_calibration(data, folder)
        cases: dict[str, tuple[str, str | None]] = {"seamag apply": (SEAMAG, None)}
        if args.old:
            cases["seamag apply, --old tree"] = (SEAMAG, os.path.abspath(args.old))
        cases["pyarrow read+numpy+write"] = (PYARROW, None)
        if not args.no_numpy:
            cases["numpy loadtxt+matmul+savetxt"] = (NUMPY, None)
        results: dict[str, list[dict]] = {name: [] for name in cases}
        for _ in range(args.repeats):  # interleaved, so drifting load hits all alike
            for name, (code, src) in cases.items():
                out = folder / "out.csv"
                results[name].append(run(code, cal, data, out, src=src))
                if name.startswith("seamag"):
                    digests.setdefault(name, set()).add(sha256(out))
                out.unlink(missing_ok=True)
    load1 = os.getloadavg()
    best = {k: min(v, key=lambda r: r["s"]) for k, v in results.items()}
    seamag_s = best["seamag apply"]["s"]
    print(
        f"{args.rows} rows, {mb:.1f} MB; best of {args.repeats}; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores; load average {load0[0]:.1f} before, {load1[0]:.1f} after"
    )
    print(
        f"{'pipeline':<32}{'time s':>9}{'rows/s':>12}{'MB/s':>8}{'peak RSS MB':>13}{'seamag vs it':>14}"
        f"{'+ imports s':>13}{'imports RSS MB':>16}"
    )
    for name, r in best.items():
        print(
            f"{name:<32}{r['s']:9.2f}{args.rows / r['s']:12.0f}{mb / r['s']:8.1f}{r['rss_mb']:13.0f}"
            f"{r['s'] / seamag_s:13.0%} {r['import_s']:13.2f}{r['import_rss_mb']:16.0f}"
        )
    for name in cases:
        if not name.startswith("seamag"):
            n = best[name]
            print(
                f"{name} parts: read {n['load_s']:.2f} s, (B − h)·Wᵀ and |B| {n['matmul_s'] * 1e3:.1f} ms, "
                f"write {n['save_s']:.2f} s"
            )
    base = best["pyarrow read+numpy+write"]
    ratio = base["s"] / seamag_s
    me = best["seamag apply"]
    print(
        f"seamag apply throughput = {ratio:.0%} of pyarrow's in-memory pipeline (goal ≥ 100 %), "
        f"peak {me['rss_mb']:.0f} MiB (goal ≤ 200 MiB); with both sides' imports "
        f"{(base['s'] + base['import_s']) / (seamag_s + me['import_s']):.0%} (seamag's imports "
        f"{me['import_s']:.2f} s, {me['import_s'] / (seamag_s + me['import_s']):.0%} of its time, "
        f"{me['import_rss_mb']:.0f} MiB)"
    )
    if args.old:
        old = best["seamag apply, --old tree"]["s"]
        print(f"against the --old tree: {old / seamag_s:.2f}× its throughput")
    if "numpy loadtxt+matmul+savetxt" in best:
        print(f"and {best['numpy loadtxt+matmul+savetxt']['s'] / seamag_s:.0%} of numpy's (goal ≥ 50 %)")
    same = len(set().union(*digests.values())) == 1
    print(f"outputs: {'the same bytes' if same else 'DIFFERENT'} in every seamag run ({len(digests)} trees)")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
