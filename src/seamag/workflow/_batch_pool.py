"""The batch's executors: its own process pool, and Dask.

In the pool a dead worker fails only its file, and no worker outlives the batch process. The
test seam :data:`FAULT_ENV` (``SEAMAG_BATCH_TEST_FAULT``) kills or stalls a pool worker.

Workers pay the start-up once (issue 22): where the parent runs no other Python thread on
Linux they are forked from it, with its imports already made (no interpreter start, no
import of numpy, scipy and seamag per worker: the spawn pool it replaces made ``--workers 2``
slower than one process); elsewhere a fork server with the workflow preloaded forks them, and
spawn is left for platforms with neither (:func:`start_method`).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import wait as mp_wait
from typing import Any

from ..errors import UsageError
from ..io._signals import worker_signals
from ._batch_file import _run_one
from ._batch_summary import _failed_row

#: Test seam (documented in docs/batch.md): ``kill:NAME`` makes the pool worker that takes file
#: NAME kill itself with SIGKILL (what the out-of-memory killer does); ``hang:NAME`` makes it
#: wait up to 120 s before the file (so a test can kill the parent while a worker is busy).
FAULT_ENV = "SEAMAG_BATCH_TEST_FAULT"


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


_PARENT_POLL_S = 0.5


def _test_fault(name: str) -> None:
    kind, _, target = os.environ.get(FAULT_ENV, "").partition(":")
    if target != name:
        return
    if kind == "kill":
        os.kill(os.getpid(), getattr(signal, "SIGKILL", signal.SIGTERM))
    elif kind == "hang":
        time.sleep(120)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process of that number: alive
        return True
    return True


def _die_with_parent(parent_pid: int) -> None:
    """End this worker when the batch process dies, however it dies (SIGKILL included).

    Linux: the kernel sends SIGTERM at the parent's death (``prctl(PR_SET_PDEATHSIG)``);
    everywhere: a watchdog thread polls ``os.getppid()`` every 0.5 s (a fork server's worker
    watches the server, which exits when the batch process does). The worker's SIGTERM
    handler (:func:`seamag.io._signals.worker_signals`) deletes its temporary files; the
    watchdog ends it 5 s later whatever it is doing. So no worker outlives its parent
    holding the parent's stdout and stderr (a caller reading them would wait for ever).
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)

    watched = os.getppid()  # the batch process; a fork server's worker: the server, which ends with it
    if watched != parent_pid and not _alive(parent_pid):
        watched = -1  # the batch process died before this worker started

    def watch() -> None:
        while os.getppid() == watched:
            time.sleep(_PARENT_POLL_S)
        with contextlib.suppress(OSError):
            os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5.0)
        os._exit(128 + int(signal.SIGTERM))

    threading.Thread(target=watch, name="seamag-parent-watch", daemon=True).start()


def start_method() -> str:
    """How the pool starts its workers: ``"fork"``, ``"forkserver"`` or ``"spawn"``.

    ``fork`` on Linux when the calling process runs no Python thread but the main one: the
    worker starts at once with the parent's imports (a lock another thread held at the fork
    would stay held in the child, so a threaded caller, a notebook's or a server's, is not
    forked). Otherwise ``forkserver`` where the platform has it (one clean process imports the
    workflow once, see :data:`PRELOAD`, and forks each worker), else ``spawn`` (a fresh
    interpreter per worker; macOS is never forked: its system libraries are not fork-safe).
    """
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods and threading.active_count() == 1:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


#: What a fork server imports before it forks the workers (the modules a worker runs).
PRELOAD = ["seamag.workflow._batch_file"]


#: The CSV reader's and writer's optional engine (:mod:`seamag.io`): imported once before the workers
#: start, so that they inherit it instead of each importing it on its first block (0.2 s apiece).
READERS = ("pyarrow", "pyarrow.csv", "pyarrow.compute")


def _context() -> Any:
    method = start_method()
    ctx = multiprocessing.get_context(method)
    if method == "forkserver":
        ctx.set_forkserver_preload(PRELOAD + [name for name in READERS if _installed(name)])
    elif method == "fork":
        for name in READERS:
            _installed(name)  # imported here: the forked workers have it
    return ctx


def _installed(name: str) -> bool:
    """Import ``name`` if it is installed (an optional dependency); whether it is."""
    try:
        importlib.import_module(name)
    except ImportError:
        return False
    return True


def _worker_main(conn: Any, parent_pid: int, environ: dict[str, str]) -> None:
    """A pool worker: take one job at a time from ``conn``, send back its row; ``None`` ends it.

    ``environ`` is the batch's environment when it started this worker: a fork server was
    started by an earlier batch of the same process and holds *that* batch's environment, so
    without it a worker would read a setting since changed or removed (the test-fault seam, a
    user's ``SEAMAG_*``). Modules the fork server preloaded keep what they read at import.
    """
    if os.environ != environ:
        os.environ.clear()
        os.environ.update(environ)
    worker_signals()
    _die_with_parent(parent_pid)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        _test_fault(job["name"])
        conn.send(_run_one(job))


class _Worker:
    """One spawned worker process and the job it holds (None when idle)."""

    def __init__(self, ctx: Any) -> None:
        for stream in (sys.stdout, sys.stderr):  # a forked child would write the parent's buffer again
            with contextlib.suppress(OSError, ValueError, AttributeError):
                stream.flush()
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main, args=(child, os.getpid(), dict(os.environ)), daemon=True)
        self.proc.start()
        child.close()
        self.job: dict | None = None

    def give(self, job: dict | None) -> bool:
        """Hand over ``job`` (None: stop); False when the worker is already gone."""
        self.job = job
        try:
            self.conn.send(job)
        except (OSError, ValueError):
            return False
        return True

    def stop(self, grace_s: float = 1.0) -> None:
        """SIGTERM (the worker deletes its temporary files), then SIGKILL after ``grace_s``."""
        with contextlib.suppress(OSError, ValueError, AttributeError):
            if self.proc.is_alive():
                self.proc.terminate()
            self.proc.join(grace_s)
            if self.proc.is_alive():
                self.proc.kill()
                self.proc.join(grace_s)
        with contextlib.suppress(OSError):
            self.conn.close()


def _death_reason(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        oom = -code == getattr(signal, "SIGKILL", 9)
        why = " (out of memory? the kernel's OOM killer sends SIGKILL)" if oom else ""
        how = f"was killed by {name}{why}"
    else:
        how = f"exited with code {code}"
    return f"the worker process {how} while on this file; the other files went on in a new worker"


def _run_pool(jobs: list[dict], workers: int, report: Callable[[dict], None]) -> None:
    """Run ``jobs`` on ``workers`` processes (:func:`start_method`), one job per worker at a time.

    A worker that dies (killed, out of memory) fails only the file it held: its death is seen
    on the process's sentinel, the file gets a failed row, and a new worker takes the next file
    (``concurrent.futures`` would break the whole pool and fail every file in flight).
    """
    ctx = _context()
    queue = list(reversed(jobs))
    slots: list[_Worker | None] = [None] * min(workers, len(jobs))

    def feed(i: int) -> None:
        """Give slot ``i`` the next file (a new worker when its own died); stop it when none is left."""
        while queue:
            if slots[i] is None:
                slots[i] = _Worker(ctx)
            w, job = slots[i], queue.pop()
            if w.give(job):
                return
            report(_failed_row(job, _death_reason(w.proc.exitcode)))  # gone before it took the file
            w.stop()
            slots[i] = None
        if slots[i] is not None:
            slots[i].give(None)

    def died(i: int, w: _Worker) -> None:
        w.proc.join(1.0)
        report(_failed_row(w.job, _death_reason(w.proc.exitcode)))
        w.job = None
        w.stop()
        slots[i] = None
        feed(i)

    try:
        for i in range(len(slots)):
            feed(i)
        while True:
            busy = [(i, w) for i, w in enumerate(slots) if w is not None and w.job is not None]
            if not busy:
                break
            ready = set(mp_wait([w.conn for _, w in busy] + [w.proc.sentinel for _, w in busy]))
            for i, w in busy:
                if w.conn not in ready and w.proc.sentinel not in ready:
                    continue
                row = None
                with contextlib.suppress(EOFError, OSError):
                    if w.conn.poll():
                        row = w.conn.recv()
                if row is not None:
                    report(row)
                    feed(i)
                elif not w.proc.is_alive():  # it died holding this file: only this file fails
                    died(i, w)
    except BaseException:  # Ctrl-C, SIGTERM (Interrupted): stop now, not after the queue
        for w in slots:
            if w is not None:
                w.stop()
        raise
    for w in slots:
        if w is not None:
            w.proc.join(5.0)
            w.stop()


def _run_dask(jobs: list[dict], scheduler: Any, workers: int, report: Callable[[dict], None]) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UsageError(
            "scheduler: dask.distributed is not installed; pip install 'seamag[dask]' or leave the scheduler out "
            "(a local process pool is used)"
        ) from None
    with contextlib.ExitStack() as stack:
        if isinstance(scheduler, Client):
            client = scheduler
        elif scheduler == "local":
            cluster = stack.enter_context(
                LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(Client(cluster))
        elif isinstance(scheduler, str):
            try:
                client = stack.enter_context(Client(scheduler, timeout=30))
            except (OSError, TimeoutError, ValueError) as exc:
                raise UsageError(f"scheduler: cannot connect to {scheduler!r} ({exc}); check the address") from None
        else:
            raise UsageError(
                f"scheduler: expected 'local', a scheduler address or a dask.distributed.Client, not {scheduler!r}"
            )
        futures = client.map(_run_one, jobs, pure=False)
        by_key = {f.key: job for f, job in zip(futures, jobs)}
        for fut in as_completed(futures):
            try:
                report(fut.result())
            except Exception as exc:  # noqa: BLE001 - a worker died or lost the task
                report(_failed_row(by_key[fut.key], f"dask task failed: {type(exc).__name__}: {exc}"))
