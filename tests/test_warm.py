"""The warm ``seamag`` of tests/support/warm.py passes a command's ending on as its own process would.

Several signal tests run the command through it (tests/test_outputs.py, tests/test_fault_injection.py),
so what they check is only as good as this: the exit code of ``sys.exit`` and of ``os._exit``
(seamag's signal handlers end that way, 128 + the signal's number), a death by a signal, a signal
sent to the shim reaching the command, and the command's streams being the caller's.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

posix_only = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")


def python(folder, tmp_path, code: str, **kw) -> subprocess.CompletedProcess:
    script = tmp_path / "script.py"
    script.write_text(code)
    return subprocess.run([str(folder / "python"), str(script)], capture_output=True, text=True, timeout=60, **kw)


@posix_only
@pytest.mark.parametrize(
    ("code", "want"),
    [
        ("import sys; sys.exit(7)", 7),
        ("import os; os._exit(143)", 143),
        ("raise SystemExit('no')", 1),
        ("import os, signal; os.kill(os.getpid(), signal.SIGKILL)", -signal.SIGKILL),
        ("print('out'); import sys; print('err', file=sys.stderr)", 0),
    ],
)
def test_the_exit_code_is_the_commands(code, want, warm_seamag, tmp_path):
    done = python(warm_seamag, tmp_path, code)
    assert done.returncode == want, done.stderr
    if want == 0:
        assert (done.stdout, done.stderr) == ("out\n", "err\n")


@posix_only
@pytest.mark.parametrize(("signum", "want"), [(signal.SIGTERM, -signal.SIGTERM), (signal.SIGINT, 130)])
def test_a_signal_to_the_shim_reaches_the_command(signum, want, warm_seamag, tmp_path):
    script = tmp_path / "wait.py"
    script.write_text(
        "import sys, time\n"
        "print('waiting', flush=True)\n"
        "try:\n"
        "    time.sleep(60)\n"
        "except KeyboardInterrupt:\n"
        "    sys.exit(130)\n"
    )
    proc = subprocess.Popen([str(warm_seamag / "python"), str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "waiting\n"  # the command runs (and has its handlers) now
    proc.send_signal(signum)
    assert proc.wait(timeout=60) == want  # the guard only: the signal ends the sleep at once
    proc.stdout.close()


def test_seamag_runs_in_the_callers_folder(warm_seamag, tmp_path):
    done = subprocess.run(
        [str(warm_seamag / "seamag"), "simulate", "tumble", "--duration", "5", "-o", "s.csv"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "s.csv").read_text().startswith("t,")


def test_commands_at_the_same_time_each_get_their_own_exit_code(warm_seamag, tmp_path):
    """The first waits for a file the second writes, so both run at once; each client is told its own code."""
    flag = tmp_path / "flag"
    first = tmp_path / "first.py"
    first.write_text(
        "import pathlib, sys, time\n"
        f"flag = pathlib.Path({str(flag)!r})\n"
        "print('waiting', flush=True)\n"
        "end = time.monotonic() + 60\n"  # a hang guard only
        "while not flag.exists() and time.monotonic() < end:\n"
        "    time.sleep(0.01)\n"
        "sys.exit(3 if flag.exists() else 1)\n"
    )
    second = tmp_path / "second.py"
    second.write_text(f"import pathlib, sys\npathlib.Path({str(flag)!r}).write_text('x')\nsys.exit(4)\n")
    waiting = subprocess.Popen([str(warm_seamag / "python"), str(first)], stdout=subprocess.PIPE, text=True)
    assert waiting.stdout.readline() == "waiting\n"  # the first command runs now
    done = subprocess.run([str(warm_seamag / "python"), str(second)], timeout=60)
    assert done.returncode == 4
    assert waiting.wait(timeout=60) == 3
    waiting.stdout.close()
