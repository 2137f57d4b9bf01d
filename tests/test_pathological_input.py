"""Pathological inputs fail fast in bounded memory (issue 11, "inputs users have").

A logger that loses power pads its file with NUL bytes (the issue measured 21 GB of RAM and
255 s on 2 GB of padding); a file with no line ends is one giant line. Both are refused
(exit 3, one line naming the file and line) after reading at most one block, whatever their
size. Memory is measured with tracemalloc (allocations, not time): the bound is far below
the size of the bad part of the file, which every reader used to hold at least once.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import seamag
from seamag.cli import main
from seamag.errors import InputDataError
from seamag.io import iter_chunks, read_table, write_table

GOOD = "t,x,y,z\n" + "".join(f"{0.1 * k:.1f},{20000 + k},{1000 - k},-30000.5\n" for k in range(300))
BAD_BYTES = 24 << 20  # 24 MiB of padding or of one line
BOUND = 16 << 20  # peak traced memory allowed: below the bad part's size (one 8 MiB block + change)


@pytest.fixture(scope="module")
def nul_padded(tmp_path_factory):
    p = tmp_path_factory.mktemp("bad") / "power_loss.csv"
    with open(p, "wb") as fh:
        fh.write(GOOD.encode()[:-9])  # the last row cut in the middle, as a power loss leaves it
        fh.write(b"\0" * BAD_BYTES)
    return p


@pytest.fixture(scope="module")
def giant_line(tmp_path_factory):
    p = tmp_path_factory.mktemp("bad") / "one_line.csv"
    with open(p, "wb") as fh:
        fh.write(b"t,x,y,z\n")
        fh.write(b"1," * (BAD_BYTES // 2))
    return p


def peak_while(fn) -> int:
    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


def read_all(path):
    return lambda: read_table(path)


def stream_all(path):
    return lambda: sum(len(c) for c in iter_chunks(path))


@pytest.mark.parametrize("reader", [read_all, stream_all], ids=["read_table", "iter_chunks"])
def test_nul_padding_fails_fast_in_bounded_memory(reader, nul_padded):
    holder = {}

    def run():
        with pytest.raises(InputDataError) as info:
            reader(nul_padded)()
        holder["msg"] = str(info.value)

    peak = peak_while(run)
    msg = holder["msg"]
    # Line 301 is the cut row where the padding starts; the 300 lines before it are whole.
    assert "power_loss.csv: line 301: NUL bytes" in msg and "head -n 300" in msg, msg
    assert peak < BOUND, f"peak {peak / 2**20:.1f} MiB"


@pytest.mark.parametrize("reader", [read_all, stream_all], ids=["read_table", "iter_chunks"])
def test_one_giant_line_fails_fast_in_bounded_memory(reader, giant_line):
    holder = {}

    def run():
        with pytest.raises(InputDataError) as info:
            reader(giant_line)()
        holder["msg"] = str(info.value)

    peak = peak_while(run)
    assert "one_line.csv: line 2 is longer than 1 MiB without a line end" in holder["msg"], holder["msg"]
    assert peak < BOUND, f"peak {peak / 2**20:.1f} MiB"


def test_a_header_with_no_line_end_and_carriage_return_line_ends(tmp_path, capsys):
    old_mac = tmp_path / "old_mac.csv"
    old_mac.write_bytes(b"t,x,y,z\r" + b"0.1,1,2,3\r" * 120_000)  # 1.2 MB, lines ended by \r alone
    assert main(["calibrate", str(old_mac)]) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "old_mac.csv: line 1 is longer than 1 MiB" in err and "ended by \\r alone" in err, err


def test_nul_padding_from_the_command_line_is_exit_3(nul_padded, tmp_path, capsys):
    cal = tmp_path / "cal.json"
    seamag.Calibration(matrix=np.eye(3), offset=np.zeros(3), units="nT").save(cal)
    out = tmp_path / "o.csv"
    assert main(["apply", str(cal), str(nul_padded), "-o", str(out)]) == 3
    err = capsys.readouterr().err.strip()
    assert err.startswith("seamag: error: ") and "line 301: NUL bytes" in err and len(err.splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".*.part"))


# --- 200 MB of NUL padding under a memory limit (the case), in a child process ---------

PADDED_BYTES = 200 * 10**6  # the 200 MB file: 8 s and 2.1 GB before
HEADROOM = 64 << 20  # address space allowed beyond the child's own baseline: under a third of the file
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MALLOC_ARENA_MAX": "2"}
CHILD = """
import sys
from seamag.cli import main
code = main(sys.argv[1:])
peak = [int(l.split()[1]) * 1024 for l in open("/proc/self/status") if l.startswith("VmPeak")][0]
print("VMPEAK", peak, file=sys.stderr)
sys.exit(code)
"""
READ_WHOLE = """
import sys
from seamag.cli import main
main(sys.argv[2:])  # the same imports and a small run first, then the file at once
try:
    open(sys.argv[1], "rb").read()
except MemoryError:
    sys.exit(42)
"""


def _limited(args, limit=None, code=CHILD):
    def set_limit():
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    return subprocess.run(
        [sys.executable, "-c", code, *map(str, args)],
        capture_output=True,
        text=True,
        env=ENV,
        preexec_fn=set_limit,
        timeout=300,
    )


def _vm_peak(proc) -> int:
    return int([ln for ln in proc.stderr.splitlines() if ln.startswith("VMPEAK")][-1].split()[1])


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc for VmPeak")
@pytest.mark.parametrize("command", ["apply", "calibrate"])
def test_200_mb_of_nul_padding_under_a_memory_limit(tmp_path, command):
    padded = tmp_path / "power_loss.csv"
    with open(padded, "wb") as fh:
        fh.write(GOOD.encode()[:-9])
        fh.truncate(PADDED_BYTES)  # sparse: the rest reads as NUL bytes, and costs no disk
    good = tmp_path / "good.csv"  # the baseline run: a record that calibrates
    write_table(good, seamag.simulate("tumble", seed=3, duration_s=60).columns)
    cal = tmp_path / "cal.json"
    seamag.Calibration(matrix=np.eye(3), offset=np.zeros(3), units="nT").save(cal)
    if command == "apply":
        run = lambda src, out: ["apply", cal, src, "-o", out]  # noqa: E731
    else:
        run = lambda src, out: ["calibrate", src, "--reference", "37000", "-o", out]  # noqa: E731

    base = _limited(run(good, tmp_path / "base.out"))
    assert base.returncode == 0, base.stderr[-2000:]
    limit = _vm_peak(base) + HEADROOM
    control = _limited([padded, *run(good, tmp_path / "control.out")], limit=limit, code=READ_WHOLE)
    assert control.returncode == 42, "the limit should refuse holding the file"

    out = tmp_path / "padded.out"
    proc = _limited(run(padded, out), limit=limit)
    errors = [ln for ln in proc.stderr.splitlines() if not ln.startswith("VMPEAK")]
    assert proc.returncode == 3, proc.stderr[-2000:]
    assert len(errors) == 1 and "power_loss.csv: line 301: NUL bytes" in errors[0], errors
    assert _vm_peak(proc) <= limit
    assert not out.exists() and not list(tmp_path.glob(".*.part"))
