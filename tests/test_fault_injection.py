"""Fault injection (issue 20): outputs as a set, the environment's errors, signals at set moments.

- A command's outputs land together or not at all (:func:`seamag.io.output_set`): a failure
  while placing them (the rename step made to fail in process), an exception while rendering
  the report, or a signal between the two renames leaves none of them, and an output that
  ``--overwrite`` was replacing keeps its earlier content.
- The machine's errors are exit 5 and one line naming the file and the cause, never "please
  report it": a full disk (``RLIMIT_FSIZE`` in a child process, the write gets ``EFBIG``), a
  symbolic link loop, permission denied, not enough memory.
- Signals: at start-up (before click and the commands are imported), with an output set's
  files written and none placed, and between its renames; 143 for SIGTERM, 130 for SIGINT,
  one line, no traceback.
- A ``.part`` file a SIGKILL left is removed by the next write to the same target; one whose
  writer is alive (it holds the file's lock) is not.

The subprocess tests synchronise on a line the child writes at a named point
(``SEAMAG_TEST_PAUSE``, :func:`seamag._startup.fault_point`), never on a delay. Those of the
process itself (start-up, a full disk by ``RLIMIT_FSIZE``, SIGKILL) start a real interpreter;
those of the command's own handlers (between the outputs) a warm ``seamag``
(tests/support/warm.py: a process forked from one that has imported seamag, the signal passed
on to it, its exit code passed back).
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

import seamag
from seamag.cli import main
from seamag.io import atomic_write, output_set, write_table
from support.internals import atomic_module as _atomic

posix_only = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals, limits and locks")
REFERENCE = "37023.26"


@pytest.fixture(scope="module")
def dive(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("faults")
    sim = seamag.simulate("tumble", seed=5, duration_s=40)
    write_table(d / "dive.csv", sim.columns)
    return d / "dive.csv"


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".part"))


def cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "seamag", *args]


@pytest.fixture
def quick_report(monkeypatch):
    """write_report without the figures (seconds of matplotlib): the HTML is one line."""
    from support.internals import render_module as _render

    monkeypatch.setattr(_render, "render_report", lambda **kw: SimpleNamespace(html="<!doctype html>\n", figures={}))


def fail_on_placing(monkeypatch, which: int, exc: BaseException) -> list[str]:
    """Make the ``which``-th rename of this run raise ``exc``; the list gets every target placed."""
    real = _atomic._place
    placed: list[str] = []

    def place(staged):
        if len(placed) + 1 == which:
            placed.append("(failed)")
            raise exc
        real(staged)
        placed.append(staged.target.name)

    monkeypatch.setattr(_atomic, "_place", place)
    return placed


# ---------------------------------------------------------------------------------------------
# Output sets, in process
# ---------------------------------------------------------------------------------------------


def test_a_failed_second_rename_takes_back_the_first(dive, tmp_path, monkeypatch, capsys, quick_report):
    cal, html = tmp_path / "cal.json", tmp_path / "r.html"
    placed = fail_on_placing(monkeypatch, 2, OSError(errno.ENOSPC, "No space left on device"))
    code = main(["calibrate", str(dive), "--reference", REFERENCE, "-o", str(cal), "--report", str(html)])
    err = capsys.readouterr().err.strip().splitlines()
    assert placed == ["cal.json", "(failed)"]  # the first was placed, then taken back
    assert code == 5, err
    assert not cal.exists() and not html.exists() and not leftovers(tmp_path)
    assert "no space left on device" in err[-1] and f"none of {cal}, {html} was written" in err[-1]
    assert "please report" not in err[-1]
    # and the same command then runs: nothing is in its way
    monkeypatch.undo()
    quick = SimpleNamespace(html="<!doctype html>\n", figures={})
    from support.internals import render_module

    monkeypatch.setattr(render_module, "render_report", lambda **kw: quick)
    assert main(["calibrate", str(dive), "--reference", REFERENCE, "-o", str(cal), "--report", str(html)]) == 0
    assert cal.is_file() and html.is_file()


def test_overwrite_keeps_the_earlier_outputs_when_placing_fails(dive, tmp_path, monkeypatch, capsys, quick_report):
    cal, html = tmp_path / "cal.json", tmp_path / "r.html"
    cal.write_text("old calibration")
    html.write_text("old report")
    os.chmod(cal, 0o640)
    fail_on_placing(monkeypatch, 2, OSError(errno.EIO, "Input/output error"))
    argv = ["calibrate", str(dive), "--reference", REFERENCE, "-o", str(cal), "--report", str(html), "--overwrite"]
    assert main(argv) == 5
    assert cal.read_text() == "old calibration" and html.read_text() == "old report"
    assert os.stat(cal).st_mode & 0o777 == 0o640
    assert not leftovers(tmp_path)  # nor the hard-link backups
    assert "earlier content is back in place" in capsys.readouterr().err


def test_an_exception_while_rendering_the_report_writes_no_calibration(dive, tmp_path, monkeypatch, capsys):
    from support.internals import render_module as _render

    def broken(**kw):
        raise RuntimeError("a figure failed")

    monkeypatch.setattr(_render, "render_report", broken)
    cal, html = tmp_path / "cal.json", tmp_path / "r.html"
    code = main(["calibrate", str(dive), "--reference", REFERENCE, "-o", str(cal), "--report", str(html)])
    err = capsys.readouterr().err
    assert code == 1 and "a figure failed" in err  # a bug: it says so
    assert "no output was written" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # the staged calibration file is gone too


def test_simulate_writes_all_three_or_none(tmp_path, monkeypatch, capsys):
    paths = [tmp_path / "s.csv", tmp_path / "truth.json", tmp_path / "s.bin"]
    argv = ["simulate", "tumble", "--duration", "5", "-o", str(paths[0]), "--truth", str(paths[1])]
    argv += ["--frames", str(paths[2])]
    fail_on_placing(monkeypatch, 3, OSError(errno.ENOSPC, "No space left on device"))
    assert main(argv) == 5
    assert not any(p.exists() for p in paths) and not leftovers(tmp_path)
    capsys.readouterr()
    monkeypatch.undo()
    assert main(argv) == 0
    assert all(p.is_file() for p in paths)


def test_an_interrupt_while_placing_is_held_then_undoes_the_set(tmp_path, monkeypatch):
    """A signal handler raising between two renames would split the set: the signal is held."""
    real = _atomic._place
    calls = []

    def place(staged):
        real(staged)
        calls.append(staged.target.name)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)  # arrives between the renames

    monkeypatch.setattr(_atomic, "_place", place)
    with pytest.raises(seamag.errors.Interrupted) as info, _atomic.signals_as_interrupts():
        with output_set():
            for name in ("a.txt", "b.txt"):
                with atomic_write(tmp_path / name) as fh:
                    fh.write(name)
    assert calls == ["a.txt", "b.txt"]  # both renames ran: the signal did not cut between them
    assert list(tmp_path.iterdir()) == []  # then both were taken back
    assert "none of" in info.value.__notes__[-1]


def test_an_output_that_appears_meanwhile_stops_the_whole_set(tmp_path):
    with pytest.raises(seamag.errors.OutputExistsError):
        with output_set():
            with atomic_write(tmp_path / "a.txt") as fh:
                fh.write("a")
            with atomic_write(tmp_path / "b.txt") as fh:
                fh.write("b")
            (tmp_path / "b.txt").write_text("someone else's")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt"]
    assert (tmp_path / "b.txt").read_text() == "someone else's"


# ---------------------------------------------------------------------------------------------
# The environment's errors: exit 5, one line naming the file
# ---------------------------------------------------------------------------------------------


def _limit_file_size(limit: int, ignore_sigxfsz: bool):
    def setup():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
        if ignore_sigxfsz:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return setup


@posix_only
@pytest.mark.parametrize("ignore_sigxfsz", [True, False], ids=["SIGXFSZ ignored", "default SIGXFSZ"])
def test_a_full_disk_is_one_line_naming_the_file(tmp_path, ignore_sigxfsz):
    """RLIMIT_FSIZE of 64 kB: the write gets EFBIG (seamag ignores SIGXFSZ itself too)."""
    pytest.importorskip("resource")
    out = tmp_path / "big.csv"
    proc = subprocess.run(
        cmd("simulate", "tumble", "--duration", "120", "-o", str(out)),
        capture_output=True,
        timeout=120,
        preexec_fn=_limit_file_size(64_000, ignore_sigxfsz),
    )
    err = proc.stderr.decode().strip()
    assert proc.returncode == 5, err
    assert err.splitlines() == [err] and str(out) in err and "file too large" in err, err
    assert "please report" not in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # no output, no .part


def test_a_link_loop_is_an_environment_error_and_no_link_is_replaced(dive, tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    a.symlink_to(b)
    b.symlink_to(a)
    assert main(["simulate", "tumble", "--duration", "5", "-o", str(a), "--overwrite"]) == 5
    assert "symbolic links" in capsys.readouterr().err
    assert a.is_symlink() and b.is_symlink()  # writing "through" the loop replaced a link before
    assert main(["apply", str(a), str(dive), "-o", str(tmp_path / "c.csv")]) == 5
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"seamag: error: {a}: too many levels of symbolic links"), err


@pytest.mark.parametrize(
    ("exc", "words"),
    [
        (PermissionError(errno.EACCES, "Permission denied", "/data/dive.csv"), "/data/dive.csv: permission denied"),
        (OSError(errno.ENOSPC, "No space left on device", "/data/out.csv"), "/data/out.csv: no space left"),
        (OSError(errno.EMFILE, "Too many open files"), "too many open files"),
        (MemoryError(), "not enough memory"),
    ],
)
def test_the_translation_of_environment_errors(exc, words, monkeypatch, capsys):
    """The CLI's one translation point, for errors a test cannot cause as root or cheaply."""
    from support.internals import app_module as _app

    def raising(*args, **kwargs):
        raise exc

    monkeypatch.setattr(_app.cli, "main", raising)
    assert main(["igrf"]) == 5
    err = capsys.readouterr().err.strip()
    assert err.startswith("seamag: error: ") and words in err and len(err.splitlines()) == 1, err
    assert "please report" not in err


def test_a_real_bug_still_asks_for_a_report(monkeypatch, capsys):
    from support.internals import app_module as _app

    def raising(*args, **kwargs):
        raise OSError(errno.EBADF, "Bad file descriptor")  # not the machine's: ours

    monkeypatch.setattr(_app.cli, "main", raising)
    assert main(["igrf"]) == 1
    assert "please report it" in capsys.readouterr().err


@posix_only
@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root reads and writes anything")
def test_permission_denied_on_the_input(dive, tmp_path, capsys):
    locked = tmp_path / "locked.csv"
    locked.write_bytes(dive.read_bytes())
    locked.chmod(0)
    code = main(["calibrate", str(locked), "--reference", REFERENCE])
    err = capsys.readouterr().err
    assert code == 5 and f"{locked}: permission denied" in err, err


def test_random_bytes_and_monstrous_json_are_bad_input_naming_the_file(dive, tmp_path, capsys):
    rng = __import__("numpy").random.default_rng(0)
    noise = tmp_path / "noise.bin"
    noise.write_bytes(rng.integers(0, 256, 4096, dtype="uint8").tobytes())
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    digits = tmp_path / "digits.json"
    digits.write_text('{"format": "seamag-calibration", "version": 1, "matrix": ' + "7" * 100_000 + "}")
    out = tmp_path / "o.csv"
    for argv, name in [
        (["calibrate", str(noise), "--reference", REFERENCE], noise),
        (["apply", str(noise), str(dive), "-o", str(out)], noise),
        (["apply", str(deep), str(dive), "-o", str(out)], deep),
        (["apply", str(digits), str(dive), "-o", str(out)], digits),
    ]:
        code = main(argv)
        err = capsys.readouterr().err.strip()
        assert code == 3, err
        assert err.startswith(f"seamag: error: {name}: ") and len(err.splitlines()) == 1, err
        assert "please report" not in err
    assert not out.exists()


def test_monstrous_json_in_options_and_sensor_files_is_one_line(dive, tmp_path, capsys):
    """The other JSON readers: ``convert --config``, ``--fix-matrix`` inline (they were exit 1)."""
    sim_bin = tmp_path / "t.bin"
    assert main(["simulate", "tumble", "--duration", "5", "-o", str(tmp_path / "t.csv"), "--frames", str(sim_bin)]) == 0
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    digits = tmp_path / "digits.json"
    digits.write_text('{"lsb_nt": ' + "7" * 100_000 + "}")
    capsys.readouterr()
    fix = ["calibrate", str(dive), "--reference", REFERENCE, "--fix-matrix"]
    for argv, code, name in [
        (["convert", str(sim_bin), "--config", str(deep), "-o", str(tmp_path / "o.csv")], 3, str(deep)),
        (["convert", str(sim_bin), "--config", str(digits), "-o", str(tmp_path / "o.csv")], 3, str(digits)),
        ([*fix, "[[" + "1" * 5000 + "]]"], 2, "--fix-matrix"),
        ([*fix, "[" * 100_000], 2, "--fix-matrix"),
    ]:
        got = main(argv)
        err = capsys.readouterr().err.strip()
        assert got == code, err
        assert err.startswith(f"seamag: error: {name}") and len(err.splitlines()) == 1
        assert "please report" not in err
    assert not (tmp_path / "o.csv").exists()


# ---------------------------------------------------------------------------------------------
# Signals at named moments (a child process pauses there; the test waits for its line)
# ---------------------------------------------------------------------------------------------


#: What the ``seamag`` console script runs (pyproject's ``seamag.__main__:run``), as pip writes it.
CONSOLE_SCRIPT = "import sys; from seamag.__main__ import run; sys.argv[0] = 'seamag'; sys.exit(run())"


def paused(argv: list[str], point: str, cwd: Path, launcher: list[str] | None = None) -> subprocess.Popen:
    """Start ``seamag argv`` (``launcher``, or ``python -m seamag``); return once it has reached ``point``."""
    env = {**os.environ, "SEAMAG_TEST_PAUSE": point}
    command = cmd(*argv) if launcher is None else [*launcher, *argv]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=cwd)
    line = proc.stderr.readline().decode()  # blocks until the child is there (or ends)
    if line.strip() != f"seamag-test-pause: {point}":
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"seamag did not reach {point}: {line}{err.decode()[-800:]}")
    return proc


def ended(proc: subprocess.Popen) -> tuple[int, str]:
    try:
        _, err = proc.communicate(timeout=60)  # a guard against a hang only
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail("seamag did not stop after the signal")
    return proc.returncode, err.decode()


@posix_only
@pytest.mark.parametrize("launcher", ["python -m seamag", "console script"])
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGHUP, 129)])
def test_a_signal_during_start_up(signum, code, launcher, tmp_path):
    how = None if launcher == "python -m seamag" else [sys.executable, "-c", CONSOLE_SCRIPT]
    proc = paused(["igrf", "--lat", "10", "--lon", "20", "--date", "2020-01-01"], "startup", tmp_path, how)
    proc.send_signal(signum)
    rc, err = ended(proc)
    assert rc == code, err
    assert err.strip().startswith("seamag: interrupted (") and "while starting" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


SIMULATE = ["simulate", "tumble", "--duration", "5", "-o", "s.csv", "--truth", "truth.json"]


@posix_only
@pytest.mark.parametrize("point", ["staged", "placing"])
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_between_the_outputs_leaves_none(point, signum, code, tmp_path, warm_seamag):
    """The command's own handlers at work, not the start-up's: a warm ``seamag`` (a forked process) will do."""
    warm = [str(warm_seamag / "seamag")]
    proc = paused(SIMULATE, point, tmp_path, warm)
    if point == "placing":
        assert (tmp_path / "s.csv").exists() and not (tmp_path / "truth.json").exists()  # half placed now
    proc.send_signal(signum)
    rc, err = ended(proc)
    assert rc == code, err
    assert list(tmp_path.iterdir()) == []  # neither output, no .part
    last = err.strip().splitlines()[-1]
    assert last.startswith("seamag: interrupted (") and "none of s.csv, truth.json was written" in last, err
    assert "Traceback" not in err
    proc = subprocess.run([*warm, *SIMULATE], capture_output=True, cwd=tmp_path, timeout=120)  # and it reruns
    assert proc.returncode == 0, proc.stderr.decode()


@posix_only
def test_a_signal_between_the_renames_with_overwrite_restores_the_old_files(tmp_path, warm_seamag):
    (tmp_path / "s.csv").write_text("old record")
    (tmp_path / "truth.json").write_text("old truth")
    proc = paused([*SIMULATE, "--overwrite"], "placing", tmp_path, [str(warm_seamag / "seamag")])
    proc.send_signal(signal.SIGTERM)
    rc, err = ended(proc)
    assert rc == 143, err
    assert (tmp_path / "s.csv").read_text() == "old record" and (tmp_path / "truth.json").read_text() == "old truth"
    assert leftovers(tmp_path) == []


# ---------------------------------------------------------------------------------------------
# .part files a SIGKILL left
# ---------------------------------------------------------------------------------------------


@posix_only
def test_a_part_file_left_by_sigkill_is_removed_by_the_next_write(tmp_path):
    pytest.importorskip("fcntl")
    out = tmp_path / "s.csv"
    env = {**os.environ, "SEAMAG_TEST_PAUSE": "staged"}
    proc = subprocess.Popen(cmd(*SIMULATE), stderr=subprocess.PIPE, env=env, cwd=tmp_path)
    assert proc.stderr.readline().decode().strip() == "seamag-test-pause: staged"
    alive = leftovers(tmp_path)
    assert len(alive) == 2  # s.csv's and truth.json's, their writer paused and holding their locks
    _atomic._CANDIDATES.clear()
    assert _atomic.remove_stale_parts(out) == []  # a live writer's file is never touched
    proc.kill()  # SIGKILL: no cleanup runs
    proc.wait(60)
    proc.stderr.close()
    assert leftovers(tmp_path) == alive
    old = time.time() - 60
    for name in alive:
        os.utime(tmp_path / name, (old, old))  # not brand new (< 2 s is never judged stale)
    (tmp_path / ".s.csv.notours.part").write_text("not of our pattern")
    (tmp_path / ".other.csv.0123abcd.part").write_text("another target's")
    os.utime(tmp_path / ".other.csv.0123abcd.part", (old, old))
    _atomic._CANDIDATES.clear()  # as a new process would see the folder
    with atomic_write(out) as fh:
        fh.write("t,x,y,z\n")
    assert out.read_text() == "t,x,y,z\n"
    truth_parts = [n for n in alive if n.startswith(".truth.json.")]  # another target: left for its own writer
    assert leftovers(tmp_path) == sorted([".other.csv.0123abcd.part", ".s.csv.notours.part", *truth_parts])
