"""Output safety (issue 11): no command destroys its input; signals leave no partial file.

- Every command that writes refuses an output that is one of its inputs (the same path, a
  symbolic link or a hard link to it) or another of its outputs: exit 2, one line naming
  both, the input untouched, even with ``--overwrite``.
- ``--overwrite`` through a symbolic link replaces the link's target and keeps the link.
- SIGTERM and SIGINT in the middle of a write leave no ``.NAME.*.part`` file; the exit codes
  are 143 (128 + SIGTERM) and 130 (Ctrl-C); a closed stdout ends quietly with 141.
- ``batch``: a dive named ``summary.csv`` is never replaced; Ctrl-C stops the pool at once
  and writes the summary of what finished; an interrupted file resumes on the next run.
- A target that is not a regular file (issue 20): a FIFO, a character device and ``/dev/fd/N``
  are written into as a stream and stay what they are, for every command with ``-o``; a
  socket and a block device are refused (exit 2).

The signal tests run seamag in a child process and wait for a condition (a ``.part`` file
holding rows, a file finishing), never for a time; a record being written comes through a FIFO
the test feeds without end, so the signal reaches it mid-write however fast the machine. The
child is the warm ``seamag`` of tests/support/warm.py (forked from a process that has imported
seamag; signals passed on, the exit code passed back) where the command's own handlers are
tested, ``python -m seamag`` where the process's start-up or inherited descriptors are.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import signal
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import seamag
from seamag.cli import main
from seamag.errors import UsageError
from seamag.io import atomic_write, plan_outputs, write_table
from support.internals import _LIVE_TEMPS, remove_live_temps

posix_only = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals, links and FIFOs")


REFERENCE = "37023.26"  # the simulated tumbles' field (nT): a batch without one lists its files 'untrusted'


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A 60-s tumble, its calibration, a frame file and a window file, in one folder."""
    d = tmp_path_factory.mktemp("outputs")
    sim = seamag.simulate("tumble", seed=3, duration_s=60)
    write_table(d / "dive.csv", sim.columns)
    seamag.calibrate(sim.b_raw, reference=float(sim.reference.mean())).save(d / "cal.json")
    assert main(["simulate", "tumble", "--duration", "20", "-o", str(d / "sim.csv"), "--frames", str(d / "t.bin")]) == 0
    (d / "windows.csv").write_text("start,end\n0,50\n")
    (d / "sensor.json").write_text("{}\n")
    # the commands that came later (issues 24, 25): a survey with its observatory day and calibration, a TL box
    survey = ["simulate", "anomaly-survey", "-o", str(d / "sv.csv"), "--duration", "120"]
    assert main([*survey, "--observatory", str(d / "obs.min")]) == 0
    assert main(["calibrate", str(d / "sv-manoeuvre.csv"), "--igrf-track", "-o", str(d / "sv.cal.json")]) == 0
    assert main(["simulate", "compensation-box", "-o", str(d / "box.csv"), "--seed", "1"]) == 0
    return d


def snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() and not p.is_symlink()}


def refused(capsys, argv, *names):
    """Run ``seamag argv``: exit 2, one line on stderr naming every path in ``names``."""
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    for name in names:
        assert name in err, err
    return err


# ---------------------------------------------------------------------------------------------
# Outputs onto inputs, every command
# ---------------------------------------------------------------------------------------------

CASES = {
    "calibrate -o": ["calibrate", "{d}/dive.csv", "-o", "{d}/dive.csv", "--overwrite"],
    "calibrate --report": ["calibrate", "{d}/dive.csv", "--report", "{d}/dive.csv", "--overwrite"],
    "calibrate --windows": ["calibrate", "{d}/dive.csv", "--windows", "{d}/windows.csv", "-o", "{d}/windows.csv"],
    "calibrate --fix-matrix": ["calibrate", "{d}/dive.csv", "--fix-matrix", "{d}/cal.json", "-o", "{d}/cal.json"],
    "calibrate, two dives": ["calibrate", "{d}/dive.csv", "{d}/sim.csv", "--reference", "5e4", "-o", "{d}/sim.csv"],
    "apply onto the calibration": ["apply", "{d}/cal.json", "{d}/dive.csv", "-o", "{d}/cal.json", "--overwrite"],
    "apply onto the data": ["apply", "{d}/cal.json", "{d}/dive.csv", "-o", "{d}/dive.csv", "--overwrite"],
    "report onto the data": ["report", "{d}/cal.json", "{d}/dive.csv", "-o", "{d}/dive.csv", "--overwrite"],
    "report onto the calibration": ["report", "{d}/cal.json", "{d}/dive.csv", "-o", "{d}/cal.json", "--overwrite"],
    "convert onto the SD-card log": ["convert", "{d}/t.bin", "-o", "{d}/t.bin", "--overwrite"],
    "convert onto its sensor file": ["convert", "{d}/t.bin", "--config", "{d}/sensor.json", "-o", "{d}/sensor.json"],
    "export onto the calibration": ["export", "{d}/cal.json", "--to", "ardupilot", "-o", "{d}/cal.json", "--overwrite"],
    "anomaly onto the survey": ["anomaly", "{d}/sv.cal.json", "{d}/sv.csv", "-o", "{d}/sv.csv", "--overwrite"],
    "anomaly onto the observatory": [
        "anomaly", "{d}/sv.cal.json", "{d}/sv.csv", "--variation", "{d}/obs.min", "-o", "{d}/obs.min", "--overwrite",
    ],
    "anomaly --report onto the calibration": [
        "anomaly", "{d}/sv.cal.json", "{d}/sv.csv", "-o", "{d}/an.csv", "--report", "{d}/sv.cal.json", "--overwrite",
    ],
    "compensate onto the box": ["compensate", "{d}/box.csv", "-o", "{d}/box.csv", "--overwrite"],
    "compensate --model-out onto the box": ["compensate", "{d}/box.csv", "--model-out", "{d}/box.csv", "--overwrite"],
    "live --record onto --config": [
        "live", "--port", "loop://", "--config", "{d}/sensor.json", "--record", "{d}/sensor.json", "--overwrite",
    ],
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(CASES))
def test_output_onto_an_input_is_refused(case, work, capsys):
    if case.startswith("live"):
        pytest.importorskip("serial")
    argv = [a.format(d=work) for a in CASES[case]]
    before = snapshot(work)
    err = refused(capsys, argv, "is an input", "--overwrite does not allow that")
    assert snapshot(work) == before  # nothing written, nothing replaced
    assert not list(work.glob(".*.part"))
    assert "Traceback" not in err


def test_two_outputs_of_one_command_must_differ(tmp_path, capsys):
    a = str(tmp_path / "a.csv")
    refused(capsys, ["simulate", "tumble", "-o", a, "--truth", a], "a.csv", "two outputs")
    refused(capsys, ["simulate", "tumble", "-o", a, "--frames", a], "two outputs")
    assert not list(tmp_path.iterdir())


@posix_only
@pytest.mark.parametrize("kind", ["symlink", "hardlink"])
def test_a_link_to_the_input_is_refused(kind, work, tmp_path, capsys):
    link = tmp_path / "link.json"
    (os.symlink if kind == "symlink" else os.link)(work / "dive.csv", link)
    before = (work / "dive.csv").read_bytes()
    words = "through a symbolic link" if kind == "symlink" else "a hard link"
    refused(
        capsys, ["calibrate", str(work / "dive.csv"), "-o", str(link), "--overwrite"], "link.json", "dive.csv", words
    )
    refused(capsys, ["apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", str(link), "--overwrite"], words)
    assert (work / "dive.csv").read_bytes() == before


@posix_only
def test_a_link_between_two_outputs_is_refused(tmp_path, capsys):
    """demo writes fixed names: a survey.csv that links to paper_spin.csv is one file twice."""
    out = tmp_path / "demo"
    out.mkdir()
    (out / "paper_spin.csv").write_text("old\n")
    os.symlink("paper_spin.csv", out / "survey.csv")
    refused(capsys, ["demo", "--out", str(out), "--overwrite"], "survey.csv", "paper_spin.csv", "two outputs")
    assert (out / "paper_spin.csv").read_text() == "old\n"


@posix_only
def test_overwrite_through_a_symlink_keeps_the_link(work, tmp_path, capsys):
    target = tmp_path / "store" / "real.json"
    target.parent.mkdir()
    target.write_text("old\n")
    os.chmod(target, 0o640)
    link = tmp_path / "cal.json"
    os.symlink(target, link)
    argv = ["calibrate", str(work / "dive.csv"), "-o", str(link), "--json"]
    refused(capsys, argv, "cal.json", "output exists")  # no --overwrite: untouched
    assert target.read_text() == "old\n"
    assert main([*argv, "--overwrite"]) == 0
    capsys.readouterr()
    assert link.is_symlink() and os.readlink(link) == str(target)
    assert seamag.load_calibration(link).matrix.shape == (3, 3)
    assert target.stat().st_mode & 0o777 == 0o640  # the replaced file keeps its permissions
    assert not list(target.parent.glob(".*.part")) and not list(tmp_path.glob(".*.part"))


@posix_only
def test_a_dangling_symlink_is_written_through(tmp_path):
    link = tmp_path / "out.txt"
    os.symlink(tmp_path / "made.txt", link)
    with atomic_write(link) as fh:
        fh.write("new")
    assert link.is_symlink() and (tmp_path / "made.txt").read_text() == "new"


def test_plan_outputs_rules(tmp_path):
    src = tmp_path / "in.csv"
    src.write_text("x\n")
    assert plan_outputs(inputs=[src, None, "-"], outputs=["-", None, tmp_path / "o.csv"], overwrite=False) == [
        tmp_path / "o.csv"
    ]
    with pytest.raises(UsageError, match="is the input .*in.csv; writing it would destroy the input"):
        plan_outputs(inputs=[src], outputs=[tmp_path / "sub" / ".." / "in.csv"], overwrite=True)
    with pytest.raises(UsageError, match="two outputs"):  # neither exists: compared by resolved path
        plan_outputs(inputs=[], outputs=[tmp_path / "n.csv", f"{tmp_path}/./n.csv"], overwrite=True)
    with pytest.raises(UsageError, match="output exists"):
        plan_outputs(inputs=[], outputs=[src], overwrite=False)


def test_live_temporary_files_are_registered_and_removed(tmp_path):
    """The second line of defence: what atexit and a stopped batch worker delete."""
    with pytest.raises(RuntimeError):
        with atomic_write(tmp_path / "a.csv") as fh:
            fh.write("partial")
            (part,) = tmp_path.glob(".a.csv.*.part")
            assert str(part) in _LIVE_TEMPS
            assert remove_live_temps() == 1 and not part.exists()
            raise RuntimeError("the writer fails after the cleanup")
    assert not _LIVE_TEMPS and not list(tmp_path.iterdir())


# ---------------------------------------------------------------------------------------------
# batch: its output folder
# ---------------------------------------------------------------------------------------------


def test_batch_never_replaces_a_dive_named_summary_csv(work, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    dive = out / "summary.csv"
    dive.write_bytes((work / "dive.csv").read_bytes())
    argv = ["batch", str(dive), "--out", str(out), "--workers", "1"]
    refused(capsys, argv, "summary.csv", "is an input")
    refused(capsys, [*argv, "--overwrite"], "summary.csv", "is an input")
    # Not an input, but not a summary either: kept unless --overwrite.
    refused(capsys, ["batch", str(work / "dive.csv"), "--out", str(out), "--workers", "1"], "not a seamag batch")
    assert dive.read_bytes() == (work / "dive.csv").read_bytes()
    assert sorted(p.name for p in out.iterdir() if p.name != ".seamag-batch.lock") == ["summary.csv"]


def test_batch_resumes_a_file_interrupted_mid_write(work, tmp_path, monkeypatch):
    """Ctrl-C after the calibration was written, while the corrected file was: the rerun resumes."""
    from support.internals import apply_module as workflow
    from support.internals import batch_module as b

    out = tmp_path / "out"

    def interrupted(src, dst, *args, **kwargs):
        with atomic_write(dst) as fh:
            fh.write("half a file")
            raise KeyboardInterrupt

    monkeypatch.setattr(workflow, "append_columns", interrupted)  # what apply_file writes with
    with pytest.raises(KeyboardInterrupt):
        b.batch([work / "dive.csv"], out_dir=out, workers=1, reference=float(REFERENCE))
    assert (out / "dive.cal.json").is_file() and not (out / "dive.corrected.csv").exists()
    assert json.loads((out / "dive.done.json").read_text())["state"] == "started"
    assert not list(out.glob(".*.part"))
    assert read_summary(out)["dive"]["status"] == "interrupted"
    monkeypatch.undo()
    result = b.batch([work / "dive.csv"], out_dir=out, workers=1, reference=float(REFERENCE))  # no overwrite needed
    assert [r["status"] for r in result.rows] == ["ok"], result.rows
    assert json.loads((out / "dive.done.json").read_text())["state"] == "done"
    assert "resuming" in (out / "dive.log").read_text()
    assert [
        r["status"] for r in b.batch([work / "dive.csv"], out_dir=out, workers=1, reference=float(REFERENCE)).rows
    ] == ["skipped"]


def read_summary(out: Path) -> dict[str, dict]:
    with open(out / "summary.csv", newline="") as fh:
        return {row["name"]: row for row in csv.DictReader(fh)}


# ---------------------------------------------------------------------------------------------
# Signals and pipes (child processes)
# ---------------------------------------------------------------------------------------------


def seamag_cmd(*args: str) -> list[str]:
    """A real interpreter: for what the process itself does (its streams at start-up, inherited descriptors)."""
    return [sys.executable, "-m", "seamag", *args]


def warm_seamag_cmd(folder: Path):
    """The warm ``seamag`` (tests/support/warm.py): the command's own handlers, without an interpreter start."""
    return lambda *args: [str(folder / "seamag"), *args]


def wait_for(condition, proc: subprocess.Popen, what: str, limit_s: float = 60.0) -> None:
    """Poll ``condition()`` until true; fail if the child ends first (a hang guard, not a timing)."""
    start = time.monotonic()
    while not condition():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"seamag ended (exit {proc.returncode}) before {what}: {err.decode()[-800:]}")
        if time.monotonic() - start > limit_s:
            proc.kill()
            pytest.fail(f"waited {limit_s} s for {what}")
        time.sleep(0.002)


def finish(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=60)  # a guard against a hang only
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("seamag did not stop after the signal")
    return proc.returncode, err.decode()


def feed(fifo: Path, header: bytes, block: bytes, stop: threading.Event) -> threading.Thread:
    """Write ``header`` and then ``block`` after ``block`` into ``fifo`` until ``stop`` or its reader is gone.

    The input never ends while the reader runs, so seamag is in the middle of its output
    whenever a signal reaches it, however fast it reads and writes.
    """

    def run() -> None:
        with contextlib.suppress(BrokenPipeError), open(fifo, "wb") as fh:  # the reader gone: the writer ends
            fh.write(header)
            while not stop.is_set():
                fh.write(block)
                fh.flush()

    writer = threading.Thread(target=run, daemon=True)
    writer.start()
    return writer


def started_writing(folder: Path, name: str) -> bool:
    """Whether a ``.NAME.*.part`` file in ``folder`` holds some of its output already."""
    for part in folder.glob(f".{name}.*.part"):
        with contextlib.suppress(FileNotFoundError):
            if part.stat().st_size > 0:
                return True
    return False


@posix_only
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_a_signal_mid_write_leaves_no_part_file(signum, code, work, tmp_path, warm_seamag):
    """apply reads a FIFO the test feeds without end: signalled once its output holds rows.

    A warm ``seamag`` (the command's own handlers at work, not the start-up's).
    """
    fifo = tmp_path / "record.csv"
    os.mkfifo(fifo)
    out = tmp_path / "corrected.csv"
    proc = subprocess.Popen(
        [str(warm_seamag / "seamag"), "apply", str(work / "cal.json"), str(fifo), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    stop = threading.Event()
    writer = feed(fifo, b"t,x,y,z\n", b"0.1,20000.5,1000.25,-30000.75\n" * 5000, stop)
    try:
        wait_for(lambda: started_writing(tmp_path, out.name), proc, "the first corrected rows were written")
        proc.send_signal(signum)
        rc, err = finish(proc)
    finally:
        stop.set()
        with contextlib.suppress(OSError):  # a writer still waiting for its reader to open the FIFO
            os.close(os.open(fifo, os.O_RDONLY | os.O_NONBLOCK))
        writer.join(10)
    assert rc == code, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [fifo.name]  # no output, no .part
    assert err.strip().splitlines()[-1].startswith("seamag: interrupted (")
    assert "Traceback" not in err


@posix_only
def test_sigterm_mid_file_in_batch_then_the_rerun_resumes(work, tmp_path, warm_seamag):
    """The issue's case: after a SIGTERM the rerun must not say 'cal.json exists … pass --overwrite'."""
    seamag_cmd = warm_seamag_cmd(warm_seamag)
    lines = (work / "dive.csv").read_text().splitlines(keepends=True)
    big = tmp_path / "big.csv"
    big.write_text(lines[0] + "".join(lines[1:]) * 100)  # 60 000 rows: the same tumble, many times
    out = tmp_path / "out"
    argv = ["batch", str(work / "dive.csv"), str(big), "--out", str(out), "--workers", "1", "--reference", REFERENCE]
    # paused in the middle of big's corrected file (seamag._startup.fault_point): the signal lands there
    # however fast the file is written, synchronised on the line the pause prints, never on a delay
    env = {**os.environ, "SEAMAG_TEST_PAUSE": "writing big.corrected.csv"}
    proc = subprocess.Popen(seamag_cmd(*argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(ln.decode() for ln in proc.stderr), daemon=True)
    reader.start()
    paused = "seamag-test-pause: writing big.corrected.csv\n"
    wait_for(lambda: paused in lines, proc, "big's corrected file is being written")
    assert any(out.glob(".big.corrected.csv.*.part"))
    proc.send_signal(signal.SIGTERM)
    try:
        rc = proc.wait(timeout=60)  # a guard against a hang only
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("seamag batch did not stop after the signal")
    reader.join(10)
    err = "".join(lines)
    assert rc == 143, err
    assert not list(out.glob(".*.part"))
    summary = read_summary(out)
    assert summary["dive"]["status"] == "ok" and summary["big"]["status"] == "interrupted"
    assert "summary.csv lists the files that finished" in err
    rerun = subprocess.run(seamag_cmd(*argv), capture_output=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr.decode()
    summary = read_summary(out)
    # big is one tumble repeated 100 times: its noise repeats with the direction, which the model check
    # rightly calls structure ("use with care"); what matters here is that it was finished, not skipped
    assert summary["dive"]["status"] == "skipped" and summary["big"]["status"] in ("ok", "untrusted")


@posix_only
def test_ctrl_c_stops_the_batch_pool_and_writes_the_summary(work, tmp_path, warm_seamag):
    """A FIFO with no writer blocks its worker for ever: only stopping the pool ends the run."""
    seamag_cmd = warm_seamag_cmd(warm_seamag)
    fifo = tmp_path / "stuck.csv"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    argv = [
        "-v",
        "batch",
        str(work / "dive.csv"),
        str(fifo),
        str(work / "sim.csv"),
        "--out",
        str(out),
        "--workers",
        "2",
        "--reference",
        REFERENCE,
    ]
    proc = subprocess.Popen(seamag_cmd(*argv), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(ln.decode() for ln in proc.stderr), daemon=True)
    reader.start()

    # Each file is logged as its result reaches the parent ("seamag: [k/3] dive: ok"): wait for both readable ones.
    def finished() -> set[str]:
        return {ln.split("] ", 1)[-1] for ln in lines if ln.startswith("seamag: [")}

    # (sim is 20 s of tumble: too short to determine every parameter, so the trust rule lists it 'untrusted')
    wait_for(lambda: {"dive: ok\n", "sim: untrusted\n"} <= finished(), proc, "two files finished")
    proc.send_signal(signal.SIGINT)
    try:
        rc = proc.wait(timeout=60)  # a guard against a hang only
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("seamag batch did not stop after Ctrl-C")
    reader.join(10)
    err = "".join(lines)
    assert rc == 130, err
    summary = read_summary(out)
    assert [summary[n]["status"] for n in ("dive", "stuck", "sim")] == ["ok", "interrupted", "untrusted"]
    assert not list(out.glob(".*.part")) and "Traceback" not in err


@posix_only
@pytest.mark.parametrize("args", [["igrf", "--lat", "10", "--lon", "20", "--date", "2020-01-01"], ["--help"]])
def test_a_closed_stdout_ends_quietly(args):
    """``seamag igrf ... | head -c0``: the reader is gone before the first write."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run(seamag_cmd(*args), stdout=write_end, stderr=subprocess.PIPE, timeout=60)
    finally:
        os.close(write_end)
    assert proc.returncode == 141
    assert proc.stderr == b""


def test_the_numbers_of_the_exit_codes():
    from seamag.errors import Interrupted

    assert Interrupted(signal.SIGTERM).exit_code == 143 and Interrupted(signal.SIGTERM).signal_name == "SIGTERM"
    assert isinstance(Interrupted(signal.SIGTERM), KeyboardInterrupt)  # `except Exception` lets it through


# ---------------------------------------------------------------------------------------------
# Targets that are not regular files (issue 20): streamed into, never replaced
# ---------------------------------------------------------------------------------------------

STREAM_CASES = {
    "simulate -o": (["simulate", "tumble", "--duration", "5", "-o", "{out}"], b"t,"),
    "simulate --truth": (["simulate", "tumble", "--duration", "5", "-o", "{d2}/s.csv", "--truth", "{out}"], b"{"),
    "simulate --frames": (["simulate", "tumble", "--duration", "5", "-o", "{d2}/s.csv", "--frames", "{out}"], b""),
    "calibrate -o": (["calibrate", "{d}/dive.csv", "--reference", REFERENCE, "-o", "{out}"], b"{"),
    "apply -o": (["apply", "{d}/cal.json", "{d}/dive.csv", "-o", "{out}"], b"t,"),
    "convert -o": (["convert", "{d}/t.bin", "-o", "{out}"], b"t,"),
    "report -o": (["report", "{d}/cal.json", "{d}/dive.csv", "-o", "{out}"], b"<!"),
    "export -o": (["export", "{d}/cal.json", "--to", "px4", "-o", "{out}"], b"#"),
    "anomaly -o": (["anomaly", "{d}/sv.cal.json", "{d}/sv.csv", "-o", "{out}"], b"#"),
    "compensate -o": (["compensate", "{d}/box.csv", "-o", "{out}"], b"t,"),
}


class FifoReader:
    """A thread reading everything written into the FIFO ``path``; :meth:`result` after the command."""

    def __init__(self, path: Path) -> None:
        self.path, self.data = path, b""
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        with open(self.path, "rb") as fh:  # blocks until the writer opens it
            self.data = fh.read()

    def result(self) -> bytes:
        self.thread.join(0.5)
        if self.thread.is_alive():  # the command never opened it: let the reader go (EOF)
            os.close(os.open(self.path, os.O_WRONLY | os.O_NONBLOCK))
        self.thread.join(10)
        return self.data


@posix_only
@pytest.mark.parametrize("case", sorted(STREAM_CASES))
def test_a_fifo_output_stays_a_fifo_and_its_reader_gets_the_output(case, work, tmp_path, capsys):
    argv, start = STREAM_CASES[case]
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    reader = FifoReader(fifo)
    code = main([a.format(d=work, d2=tmp_path, out=fifo) for a in argv])
    data = reader.result()
    err = capsys.readouterr().err
    assert code == 0, err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)  # never replaced by a regular file
    assert len(data) > 0 and data.startswith(start), data[:80]
    assert not list(tmp_path.glob(".*.part"))


@pytest.mark.parametrize("case", sorted(STREAM_CASES))
def test_an_existing_regular_file_is_still_refused_without_overwrite(case, work, tmp_path, capsys):
    argv, _ = STREAM_CASES[case]
    out = tmp_path / "existing"
    out.write_bytes(b"keep me")
    refused(capsys, [a.format(d=work, d2=tmp_path, out=out) for a in argv], str(out), "--overwrite")
    assert out.read_bytes() == b"keep me"


@posix_only
def test_the_same_fifo_gets_the_output_of_a_second_run_without_overwrite(work, tmp_path, capsys):
    """A stream never "exists": writing into it twice needs no --overwrite (as -o - does not)."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for _ in range(2):
        reader = FifoReader(fifo)
        assert main(["apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", str(fifo)]) == 0
        assert reader.result().startswith(b"t,")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@posix_only
def test_dev_fd_of_a_pipe_is_written_as_a_stream(work, capsys):
    """``-o >(cmd)``: the shell passes ``/dev/fd/N`` on a pipe; the descriptor is written into."""
    r, w = os.pipe()
    got = []
    reader = threading.Thread(target=lambda: got.append(b"".join(iter(lambda: os.read(r, 65536), b""))))
    reader.start()
    try:
        code = main(["apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", f"/dev/fd/{w}"])
    finally:
        os.close(w)
    reader.join(10)
    os.close(r)
    assert code == 0, capsys.readouterr().err
    assert got[0].startswith(b"t,") and got[0].count(b"\n") == (work / "dive.csv").read_bytes().count(b"\n")


@posix_only
def test_dev_fd_from_a_shell_process_substitution(work, tmp_path):
    """The real ``-o >(cmd)`` in bash, from a fresh process (it failed with FileNotFoundError)."""
    bash = "/bin/bash"
    if not os.path.exists(bash):
        pytest.skip("needs bash")
    out = tmp_path / "copy.csv"
    cmd = " ".join(seamag_cmd("apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", f">(cat > {out})"))
    proc = subprocess.run([bash, "-c", f"{cmd}; wait"], capture_output=True, timeout=120)
    assert proc.returncode == 0, proc.stderr.decode()
    start = time.monotonic()
    while not (out.exists() and out.read_bytes().endswith(b"\n")):  # the substituted process may end after seamag
        assert time.monotonic() - start < 60, "cat did not write the copy"  # a hang guard, not a timing
        time.sleep(0.01)
    assert out.read_bytes().startswith(b"t,")


@posix_only
def test_a_character_device_is_written_into_never_replaced(work, tmp_path, capsys):
    """A device node of /dev/null's numbers made in tmp_path (root only; no test touches /dev/null)."""
    node = tmp_path / "null"
    try:
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (PermissionError, AttributeError, OSError):
        pytest.skip("making a device node needs root (and a file system that allows it)")
    argv = ["apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", str(node), "--overwrite"]
    assert main(argv) == 0, capsys.readouterr().err
    assert stat.S_ISCHR(os.lstat(node).st_mode) and os.stat(node).st_rdev == os.makedev(1, 3)
    assert main(argv[:-1]) == 0  # without --overwrite too: a device is never "an existing output"
    assert not list(tmp_path.glob(".*.part"))


def test_what_each_kind_of_target_gets():
    """The decision on ``os.stat`` results, for kinds a test cannot make everywhere."""
    from support.internals import kind_of_mode

    assert kind_of_mode(stat.S_IFREG | 0o644) == "file"
    assert kind_of_mode(stat.S_IFIFO | 0o644) == "stream"
    assert kind_of_mode(stat.S_IFCHR | 0o666) == "stream"
    assert kind_of_mode(stat.S_IFDIR | 0o755) == "folder"
    assert kind_of_mode(stat.S_IFSOCK | 0o755) == "socket"
    assert kind_of_mode(stat.S_IFBLK | 0o660) == "block device"


@posix_only
def test_a_socket_is_refused(work, tmp_path, capsys):
    import socket

    path = tmp_path / "s.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        sock.bind(str(path))
        err = refused(capsys, ["apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", str(path)], str(path))
    finally:
        sock.close()
    assert "is a socket" in err and stat.S_ISSOCK(os.lstat(path).st_mode)


@posix_only
def test_a_block_device_is_refused(work, tmp_path, capsys, monkeypatch):
    """No real disk is touched: ``os.stat`` of the output path says "block device"."""
    from support.internals import atomic_module as _atomic

    out = tmp_path / "disk"
    out.write_bytes(b"a file system")
    real_stat = os.stat

    def fake_stat(path, *args, **kwargs):
        st = real_stat(path, *args, **kwargs)
        if os.fspath(path) == str(out):
            return os.stat_result((stat.S_IFBLK | 0o660, *st[1:]))
        return st

    monkeypatch.setattr(_atomic.os, "stat", fake_stat)
    err = refused(capsys, ["apply", str(work / "cal.json"), str(work / "dive.csv"), "-o", str(out), "--overwrite"])
    assert "block device" in err and out.read_bytes() == b"a file system"


@posix_only
def test_live_record_into_a_fifo_without_overwrite(tmp_path):
    """``live --record FIFO``: the raw bytes go into the pipe (it was FileExistsError, exit 1)."""
    from support.internals import _recording

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    reader = FifoReader(fifo)
    with _recording(fifo, False) as fh:
        fh.write(b"\xaa\x55raw frames")
    assert reader.result() == b"\xaa\x55raw frames"
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    existing = tmp_path / "rec.bin"
    existing.write_bytes(b"keep")
    with pytest.raises(FileExistsError), _recording(existing, False):
        pass  # a regular file is still never truncated without --overwrite
    assert existing.read_bytes() == b"keep"
