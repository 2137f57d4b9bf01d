"""Run every benchmark in this folder (``make bench``); each prints its own side-by-side table."""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

#: Command-line arguments per benchmark (the others run with their defaults).
ARGS = {
    # The experiment behind docs/paper_reproduction.md: 40 seeds per configuration, 1 440 fits
    # (about 11 minutes on 2 cores).
    "bench_paper_reproduction": ["--seeds", "40"],
}

here = Path(__file__).parent
names = sys.argv[1:] or sorted(p.stem for p in here.glob("bench_*.py"))
for name in names:
    print(f"\n=== {name} ===", flush=True)
    path = here / f"{name}.py"
    sys.argv = [str(path), *ARGS.get(name, [])]  # each benchmark parses its own arguments
    runpy.run_path(str(path), run_name="__main__")
