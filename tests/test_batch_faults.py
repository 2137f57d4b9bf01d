"""Faults a batch must survive (issue 20, item 3): a killed worker, a killed parent, a second batch.

The worker faults are injected through the documented test seam ``SEAMAG_BATCH_TEST_FAULT``
(``kill:NAME``: the worker that takes file NAME kills itself with SIGKILL, as the out-of-memory
killer would; ``hang:NAME``: it waits before the file). Every wait polls with a deadline.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import seamag
from seamag import batch
from seamag.cli import main
from seamag.io import write_table
from support.internals import FAULT_ENV, LOCK_NAME
from support.internals import batch_pool_module as _batch_pool

REFERENCE = 37023.26  # nT, the simulated tumble's field
POSIX = pytest.mark.skipif(sys.platform == "win32", reason="signals, flock and /proc are POSIX")


@pytest.fixture
def dives(tmp_path):
    folder = tmp_path / "dives"
    folder.mkdir()
    return [
        write_table(folder / f"dive{k}.csv", seamag.simulate("tumble", seed=20 + k, duration_s=30).columns)
        for k in range(4)
    ]


def wait_for(predicate, deadline_s: float, what: str):
    end = time.monotonic() + deadline_s
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    pytest.fail(f"not within {deadline_s} s: {what}")


def children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (Linux /proc)."""
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")  # a zombie is dead; only its parent's reaping is left


@POSIX
def test_a_killed_worker_fails_only_its_own_file(dives, tmp_path, monkeypatch):
    monkeypatch.setenv(FAULT_ENV, "kill:dive1")
    out = tmp_path / "out"
    result = batch(dives, out_dir=out, reference=REFERENCE, workers=2)
    status = {r["name"]: r["status"] for r in result.rows}
    assert status.pop("dive1") == "failed"
    assert set(status.values()) <= {"ok", "untrusted"}  # written (the trust rule's word is not this test's)
    bad = result.rows[1]
    assert "killed by SIGKILL" in bad["reason"] and "out of memory" in bad["reason"] and bad["exit_code"] == 1
    assert result.exit_code == 3
    for k in (0, 2, 3):
        assert (out / f"dive{k}.cal.json").is_file() and (out / f"dive{k}.corrected.csv").is_file()
    assert not (out / "dive1.cal.json").exists()
    monkeypatch.delenv(FAULT_ENV)
    again = batch(dives, out_dir=out, reference=REFERENCE, workers=2)  # the rerun does the one left
    assert [r["status"] for r in again.rows] == ["skipped", "ok", "skipped", "skipped"]


@POSIX
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc to find the workers")
def test_a_killed_parent_takes_its_workers_and_a_second_batch_is_refused(dives, tmp_path, capsys):
    out = tmp_path / "out"
    env = {**os.environ, FAULT_ENV: "hang:dive1", "OMP_NUM_THREADS": "1"}
    args = [sys.executable, "-m", "seamag", "batch", str(dives[0]), str(dives[1]), "--out", str(out)]
    parent = subprocess.Popen(
        [*args, "--reference", str(REFERENCE), "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        wait_for(lambda: b'"done"' in _read(out / "dive0.done.json"), 120, "dive0 finished")  # dive1's worker hangs
        workers = children(parent.pid)
        assert workers, "the batch has worker processes"
        # a second batch into the same folder: refused, naming the holder
        code = main(["batch", str(dives[2]), "--out", str(out), "--reference", str(REFERENCE), "--workers", "1"])
        err = capsys.readouterr().err
        assert code == 2 and "another seamag batch is writing into this folder" in err and f"pid {parent.pid}" in err
        assert not (out / "dive2.cal.json").exists()
        (out / ".dive1.cal.json.0badf00d.part").write_text("left by a killed run")  # what SIGKILL leaves
        (out / ".notes.txt.0badf00d.part").write_text("not ours")
        parent.kill()  # SIGKILL: no handler runs in the parent
        parent.wait(30)
        # a caller reading the parent's stdout/stderr gets end-of-file: nothing still holds them
        done = threading.Event()
        threading.Thread(target=lambda: (parent.stdout.read(), parent.stderr.read(), done.set()), daemon=True).start()
        assert done.wait(20), "a process still holds the dead batch's stdout/stderr"
        wait_for(lambda: not any(alive(p) for p in workers), 20, f"workers {workers} gone")
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait(30)
    # the lock died with its holder: the next batch runs, and removes the stale .part of its own pattern
    code = main(
        ["batch", str(dives[0]), str(dives[1]), "--out", str(out), "--reference", str(REFERENCE), "--workers", "1"]
    )
    assert code == 0, capsys.readouterr().err
    assert not (out / ".dive1.cal.json.0badf00d.part").exists() and (out / ".notes.txt.0badf00d.part").exists()
    assert (out / LOCK_NAME).exists()  # kept (removing it would race), empty when no batch holds it
    with open(out / "summary.csv", newline="") as fh:
        rows = {r["name"]: r["status"] for r in csv.DictReader(fh)}
    assert rows["dive0"] == "skipped" and rows["dive1"] in ("ok", "untrusted")


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError:
        return b""


@POSIX
def test_a_batch_holding_the_folder_refuses_a_second_in_process(dives, tmp_path):
    from seamag.errors import UsageError
    from support.internals import _OutLock

    out = tmp_path / "out"
    out.mkdir()
    with _OutLock(out):
        with pytest.raises(UsageError, match=rf"pid {os.getpid()}, started .*command:"):
            batch(dives[:1], out_dir=out, reference=REFERENCE, workers=1)
    assert batch(dives[:1], out_dir=out, reference=REFERENCE, workers=1).exit_code == 0  # released


@POSIX
def test_ctrl_c_still_stops_the_pool_at_once(dives, tmp_path, monkeypatch, warm_seamag):
    """SIGINT to the parent while a worker hangs: exit 130 quickly, the summary lists what finished.

    The parent is a warm ``seamag`` (tests/support/warm.py: forked from a process that has imported
    seamag; the signal passed on to it, its exit code passed back): the pool's handling is tested,
    not the interpreter's start.
    """
    out = tmp_path / "out"
    env = {**os.environ, FAULT_ENV: "hang:dive1", "OMP_NUM_THREADS": "1"}
    args = [str(warm_seamag / "seamag"), "batch", str(dives[0]), str(dives[1]), "--out", str(out)]
    proc = subprocess.Popen(
        [*args, "--reference", str(REFERENCE), "--workers", "2"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    lines: list[bytes] = []  # the parent's stderr; its progress line says it has dive0's row (not only the marker)
    reader = threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True)
    reader.start()
    try:
        wait_for(lambda: any(b"dive0" in line for line in lines), 120, "the batch reported dive0")
        proc.send_signal(signal.SIGINT)
        proc.wait(30)
        reader.join(30)
        err = b"".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)
    assert proc.returncode == 130, err
    with open(out / "summary.csv", newline="") as fh:
        rows = {r["name"]: r["status"] for r in csv.DictReader(fh)}
    assert rows["dive0"] in ("ok", "untrusted") and rows["dive1"] == "interrupted"


@POSIX
def test_the_pool_forks_a_lone_thread_and_serves_a_threaded_caller_from_a_fork_server(dives, tmp_path, monkeypatch):
    """Forked workers start with the parent's imports; a caller with threads is never forked (issue 22)."""
    methods = []
    real = _batch_pool.start_method
    monkeypatch.setattr(_batch_pool, "start_method", lambda: methods.append(real()) or methods[-1])
    # "lone" only where this process runs no other thread: earlier tests of a full run may have
    # left one (a Dask client's, a watchdog's), and then no caller may be forked either.
    lone_alone = threading.active_count() == 1
    lone = batch(dives[:2], out_dir=tmp_path / "lone", reference=REFERENCE, workers=2)
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    try:
        threaded = batch(dives[:2], out_dir=tmp_path / "threaded", reference=REFERENCE, workers=2)
    finally:
        stop.set()
        other.join(5)
    expected = "fork" if sys.platform.startswith("linux") and lone_alone else methods[0]
    assert methods[0] == expected and methods[1] in ("forkserver", "spawn")
    for result in (lone, threaded):
        assert len(result.rows) == 2 and {r["status"] for r in result.rows} <= {"ok", "untrusted"}
    assert [r["rmse_after"] for r in lone.rows] == [r["rmse_after"] for r in threaded.rows]  # the same work


@POSIX
def test_a_fork_server_started_by_an_earlier_batch_gives_workers_the_current_environment(dives, tmp_path, monkeypatch):
    """The fork server outlives the batch that started it; its workers read *this* batch's environment.

    Run after other tests, the first batch here started the fork server with the fault seam set,
    and the rerun's workers still killed themselves (the full suite's order, not a lone run).
    """
    monkeypatch.setattr(_batch_pool, "start_method", lambda: "forkserver")
    monkeypatch.setenv(FAULT_ENV, "kill:dive1")
    first = batch(dives[:2], out_dir=tmp_path / "out", reference=REFERENCE, workers=2)
    assert {r["name"]: r["status"] for r in first.rows}["dive1"] == "failed"
    monkeypatch.delenv(FAULT_ENV)
    again = batch(dives[:2], out_dir=tmp_path / "out", reference=REFERENCE, workers=2)
    assert [r["status"] for r in again.rows][1] in ("ok", "untrusted")
