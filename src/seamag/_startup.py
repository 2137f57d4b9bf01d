"""The command line's first instructions: signal handlers before any heavy import.

Only the standard library and :mod:`seamag.errors` are imported here, so that ``seamag`` (the console script) and
``python -m seamag`` handle SIGINT, SIGTERM and SIGHUP from their first instruction: a
signal while click and the commands are still being imported ends the run with
``128 + signum`` (130, 143, 129) and one line, never a traceback nor a negative exit code.
Nothing has been written by then, so there is nothing to clean up; once the command runs,
:func:`signals_as_interrupts` (here, so that the command line enters it without importing
:mod:`seamag.io` and numpy; :mod:`seamag.io._atomic` re-exports it) takes over and unwinds
through the writers.

SIGXFSZ is ignored, so that a write past the file size limit (``ulimit -f``) fails with
``EFBIG``, which the writer turns into one line naming the file after removing its
temporary file, instead of killing the process (and leaving the ``.part`` file).

Importing this module changes nothing; :func:`guard_startup` does, and only the entry point
(:mod:`seamag.__main__`) calls it, never a library import.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator

from .errors import Interrupted

__all__ = [
    "BLAS_THREAD_VARIABLES",
    "FAULT_PAUSE_ENV",
    "fault_point",
    "guard_startup",
    "one_blas_thread",
    "signals_as_interrupts",
]

#: Environment variable of the fault-injection points (:func:`fault_point`); tests only.
FAULT_PAUSE_ENV = "SEAMAG_TEST_PAUSE"

_NAMES = {"SIGINT": "Ctrl-C", "SIGTERM": "SIGTERM", "SIGHUP": "SIGHUP"}

_TERMINATING = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


def _end_at_start(signum: int, frame: object) -> None:
    name = _NAMES.get(signal.Signals(signum).name, signal.Signals(signum).name)
    try:
        os.write(2, f"seamag: interrupted ({name}) while starting; nothing written\n".encode())
    except OSError:
        pass
    os._exit(128 + signum)


def guard_startup() -> None:
    """Install the start-up handlers (SIGINT, SIGTERM, SIGHUP end at once; SIGXFSZ ignored).

    A signal that is ignored (``nohup``, a background job's SIGINT) stays ignored.
    """
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        signum = getattr(signal, name, None)
        if signum is None:
            continue
        try:
            if signal.getsignal(signum) is signal.SIG_IGN:
                continue
            signal.signal(signum, _end_at_start)
        except (OSError, ValueError):  # not the main thread (embedded): leave them
            pass
    if hasattr(signal, "SIGXFSZ"):
        try:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        except (OSError, ValueError):
            pass
    fault_point("startup")


#: The variables that set the BLAS/LAPACK thread pools numpy and scipy use (OpenBLAS in the PyPI wheels,
#: MKL in some distributions; both honour OMP_NUM_THREADS when their own is unset).
BLAS_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> bool:
    """One BLAS thread for the command line unless the user chose a number (before numpy is imported).

    seamag's linear algebra is on 9–21-parameter matrices and (n, 9) blocks, where a BLAS thread
    pool costs more than it gives, and much more on a busy machine: measured on the shared 2-core
    machine (issue 22), a 64×64 ``eigh`` took 3.5 ms with OpenBLAS's two threads against 0.5 ms with
    one, a 600-sample calibration 0.18 s against 0.036 s and a 360 000-sample one 1.4–2.5 s against
    0.7–0.8 s. ``batch --workers`` is the way to use several cores. A value the user set in any of
    :data:`BLAS_THREAD_VARIABLES` is left as it is. Returns whether it set the default.
    """
    if any(os.environ.get(name) for name in BLAS_THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    os.environ["MKL_NUM_THREADS"] = "1"
    return True


def fault_point(name: str, stop: Callable[[], bool] | None = None) -> None:
    """A fault-injection point for the tests: pause here when ``SEAMAG_TEST_PAUSE`` names it.

    With ``SEAMAG_TEST_PAUSE=NAME`` in the environment, the process writes
    ``seamag-test-pause: NAME`` on stderr and sleeps (up to 120 s) so that a test can send
    a signal at exactly this moment, synchronised on that line rather than on a delay that
    depends on the machine's load. Without it (always, outside the tests) this does nothing.
    The points: ``startup`` (handlers installed, before the heavy imports), ``staged`` (an
    output set's files written, none placed), ``placing`` (between an output set's first
    and second rename) and ``writing NAME`` (each block of a corrected file ``NAME`` handed to
    its writer: in the middle of ``apply``'s or a batch file's output).

    Parameters
    ----------
    name : str
        The point's name.
    stop : callable, optional
        Ends the pause early when it returns true (where signals are held, not raised).
    """
    if os.environ.get(FAULT_PAUSE_ENV) != name:
        return
    try:
        os.write(2, f"seamag-test-pause: {name}\n".encode())
    except OSError:
        pass
    end = time.monotonic() + 120
    while time.monotonic() < end and not (stop is not None and stop()):
        time.sleep(0.01)


def _raise_interrupted(signum: int, frame: object) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def signals_as_interrupts() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into :class:`~seamag.errors.Interrupted` while the block runs.

    By default these signals end Python at once, leaving temporary ``.part`` files;
    raised as an exception instead, they unwind through every writer's cleanup. SIGINT
    raises ``KeyboardInterrupt`` (Python's own handler, put back in case a start-up
    handler replaced it). The previous handlers come back on exit. A signal that is
    ignored (``nohup``) stays ignored. Does nothing outside the main thread (only it may
    set handlers).

    Examples
    --------
    >>> with signals_as_interrupts():
    ...     pass
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    wanted = {s: _raise_interrupted for s in _TERMINATING}
    wanted[signal.SIGINT] = signal.default_int_handler
    for signum, new in wanted.items():
        with contextlib.suppress(OSError, ValueError):
            handler = signal.getsignal(signum)
            if handler is signal.SIG_IGN:  # nohup and friends: keep ignoring
                continue
            previous[signum] = handler
            signal.signal(signum, new)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            with contextlib.suppress(OSError, ValueError, TypeError):
                signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
