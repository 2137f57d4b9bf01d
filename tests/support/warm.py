"""A warm ``seamag`` and ``python`` for tests that run shell commands (issue 22: fewer interpreter starts).

:func:`start` runs a server: one interpreter that imports seamag's command line, every
command's module and every module of the library once, then forks a child per command. The
folder it returns holds ``seamag`` and ``python`` shims for ``PATH``: each is a tiny client
(standard library only, no site) that hands the server its argument list, working folder,
environment and its own stdin, stdout and stderr (the descriptors themselves, over a Unix
socket), waits for the child and exits with its exit code. So a shell example's
``seamag calibrate ...`` runs the real command, in the caller's folder, with the caller's
environment and streams (a pipe stays a pipe, a terminal a terminal),
without paying the interpreter's start and numpy's, scipy's and seamag's imports each time.

What the child does is what ``python -m seamag`` does: it runs ``seamag.__main__`` (the start-up
signal guard, then :func:`seamag.cli.main`), with the imports already made. ``python FILE ...``
and ``python -m seamag ...`` run in a child the same way (the script as ``__main__``);
any other ``python`` call, and every call when the server is gone, runs the real interpreter.
SIGINT, SIGTERM and SIGHUP sent to a client are passed on to its child. Tests of the process
itself (signals at start-up, the console script) keep starting real interpreters.
"""

from __future__ import annotations

import builtins
import contextlib
import importlib
import io
import json
import logging
import os
import pkgutil
import runpy
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
import traceback
import types
import warnings
from pathlib import Path

_CLIENT = r"""
import json, os, signal, socket, struct, sys
SOCKET, REAL = {socket!r}, {real!r}
kind, argv = sys.argv[1], sys.argv[2:]
if kind == "python":
    if argv[:2] == ["-m", "seamag"]:
        kind, argv = "seamag", argv[2:]
    elif not argv or argv[0].startswith("-"):
        os.execv(REAL, [REAL, *argv])
if kind == "seamag":
    fallback = [REAL, "-m", "seamag", *argv]
else:
    fallback = [REAL, *argv]
try:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    s.connect(SOCKET)
except OSError:
    os.execv(REAL, fallback)
fds = []
for fd in (0, 1, 2):
    try:
        os.fstat(fd)
        fds.append(fd)
    except OSError:
        fds.append(os.open(os.devnull, os.O_RDWR))
request = {{"kind": kind, "argv": argv, "cwd": os.getcwd(), "env": dict(os.environ)}}
socket.send_fds(s, [json.dumps(request).encode()], fds)
pid = struct.unpack("i", s.recv(4))[0]
def forward(signum, frame):
    try:
        os.kill(pid, signum)
    except OSError:
        pass
for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
    signal.signal(sig, forward)
while True:
    try:
        data = s.recv(4)
        break
    except InterruptedError:
        continue
if len(data) != 4:
    sys.stderr.write("warm seamag: the server ended before the command\n")
    sys.exit(1)
code = struct.unpack("i", data)[0]
if code < 0:  # the command was killed by a signal: end the same way, as its process would have
    if -code != signal.SIGKILL:
        signal.signal(-code, signal.SIG_DFL)
    os.kill(os.getpid(), -code)
sys.exit(code)
"""


def _fresh_stdio() -> None:
    """New ``sys.stdin/stdout/stderr`` on descriptors 0, 1, 2 (now the client's), as Python makes them."""
    enc = "utf-8"
    sys.stdin = io.TextIOWrapper(io.BufferedReader(io.FileIO(0, "r", closefd=False)), encoding=enc)
    for fd, name, errors in ((1, "stdout", "strict"), (2, "stderr", "backslashreplace")):
        tty = os.isatty(fd)
        raw = io.FileIO(fd, "w", closefd=False)
        stream = io.TextIOWrapper(
            io.BufferedWriter(raw), encoding=enc, errors=errors, line_buffering=tty or fd == 2, write_through=fd == 2
        )
        setattr(sys, name, stream)
    sys.__stdin__, sys.__stdout__, sys.__stderr__ = sys.stdin, sys.stdout, sys.stderr


def _exit_code(exc: SystemExit) -> int:
    code = exc.code
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    with contextlib.suppress(Exception):
        print(code, file=sys.stderr)
    return 1


def _child(conn: socket.socket) -> None:
    """Run one command in this forked child and end it with the command's exit code (never returns)."""
    code = 1
    try:
        msg, fds, _, _ = socket.recv_fds(conn, 1 << 20, 3)
        conn.send(struct.pack("i", os.getpid()))
        for target, fd in enumerate(fds):
            if fd != target:
                os.dup2(fd, target)
                os.close(fd)
        req = json.loads(msg)
        os.chdir(req["cwd"])
        os.environ.clear()
        os.environ.update(req["env"])
        _fresh_stdio()
        for sig in (signal.SIGTERM, signal.SIGHUP, signal.SIGCHLD):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)  # as Python sets it: a closed pipe is an error
        try:
            if req["kind"] == "seamag":
                sys.argv = ["seamag", *req["argv"]]
                runpy.run_module("seamag", run_name="__main__", alter_sys=True)  # as `python -m seamag` runs it
                code = 0
            else:
                script, *rest = req["argv"]
                sys.argv = [script, *rest]
                sys.path[0] = str(Path(script).resolve().parent)
                main = types.ModuleType("__main__")  # as `python FILE` makes it (a spawned worker re-imports it)
                main.__file__ = script
                main.__builtins__ = builtins
                sys.modules["__main__"] = main
                exec(compile(Path(script).read_bytes(), script, "exec"), main.__dict__)
                code = 0
        except SystemExit as exc:
            code = _exit_code(exc)
        except KeyboardInterrupt:
            code = 128 + signal.SIGINT
        except BaseException as exc:  # noqa: BLE001 - the child reports it as Python would, then ends
            tb = exc.__traceback__
            while tb is not None and tb.tb_frame.f_code.co_filename in (__file__, runpy.__file__):
                tb = tb.tb_next  # the command's own frames only, as a fresh interpreter prints them
            traceback.print_exception(type(exc), exc, tb)
            code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(int(code) & 0xFF)  # the server tells the client, from the child's wait status


def _import_the_library() -> None:
    """Import every module of seamag (and with them numpy, scipy and the rest they import at the top).

    The command modules import the library lazily (issue 22: a command pays only for what it
    uses), so their ``--help`` alone leaves numpy, scipy and seamag's own modules to every child;
    imported here once, a child pays none of it. The optional packages the library imports
    inside functions (pyarrow, the log readers, Dask) are still imported by the child that uses
    them.
    """
    import seamag

    for found in pkgutil.walk_packages(seamag.__path__, "seamag."):
        if found.name.rsplit(".", 1)[-1] == "__main__":
            continue  # runpy runs it in the child, as `python -m seamag` does
        with contextlib.suppress(ImportError):  # an optional extra not installed: its child imports nothing
            importlib.import_module(found.name)


def serve(path: str, parent: int) -> None:
    """The server loop: import once, then fork a child per connection; ends with its parent ``parent``."""
    from seamag.cli import COMMANDS, main

    filters = list(warnings.filters)
    quiet = contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO())
    with quiet[0], quiet[1], warnings.catch_warnings(record=True) as caught:
        for name in COMMANDS:  # each command's --help imports its module
            main([name, "--help"])
        _import_the_library()
    if caught:  # a fresh interpreter would show it: the children must not be spared it (start() goes cold)
        first = warnings.formatwarning(caught[0].message, caught[0].category, caught[0].filename, caught[0].lineno)
        sys.stdout.write("cold " + " ".join(first.split()) + "\n")
        sys.stdout.flush()
        return
    logging.root.handlers.clear()  # as a fresh interpreter has it: the command's basicConfig sets its own
    logging.root.setLevel(logging.WARNING)
    warnings.filters[:] = filters
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    srv.bind(path)
    srv.listen(64)
    wake_r, wake_w = socket.socketpair()  # SIGCHLD wakes the loop (the self-pipe trick)
    wake_r.setblocking(False)
    wake_w.setblocking(False)
    signal.set_wakeup_fd(wake_w.fileno(), warn_on_full_buffer=False)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    signal.signal(signal.SIGTERM, _end)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    clients: dict[int, socket.socket] = {}  # a running child's pid -> its client's connection
    try:
        while os.getppid() == parent:
            ready, _, _ = select.select([srv, wake_r], [], [], 1.0)
            if wake_r in ready:
                with contextlib.suppress(BlockingIOError):
                    wake_r.recv(4096)
            _reap(clients)
            if srv not in ready:
                continue
            conn, _ = srv.accept()
            pid = os.fork()
            if pid == 0:
                signal.set_wakeup_fd(-1)
                for other in (srv, wake_r, wake_w, *clients.values()):  # the other commands' connections too
                    other.close()
                _child(conn)
            clients[pid] = conn
    finally:
        _reap(clients)


def _end(signum: int, frame: object) -> None:
    raise SystemExit(0)


def _reap(clients: dict[int, socket.socket]) -> None:
    """Wait for the children that have ended and send each one's client its exit status.

    The status comes from the wait, so a command that ends by ``os._exit`` (seamag's signal
    handlers do: 128 + the signal's number) or is killed by a signal is told as it happened:
    a code 0-255, or minus the signal's number. Waited for, not left to the kernel (``SIGCHLD``
    ignored), the children's CPU time also adds up in the server's and, when the suite stops the
    server, in the suite's own (``time make test`` counts the commands the warm shims ran).
    """
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        conn = clients.pop(pid, None)
        if conn is not None:
            with contextlib.suppress(OSError):
                conn.send(struct.pack("i", os.waitstatus_to_exitcode(status)))
            conn.close()


#: Whether this platform can run the server (fork, Unix sequenced-packet sockets, passing descriptors).
AVAILABLE = hasattr(os, "fork") and hasattr(socket, "send_fds") and sys.platform.startswith("linux")


def start(env: dict[str, str] | None = None) -> tuple[Path, subprocess.Popen | None]:
    """Start the server; return the folder of the ``seamag`` and ``python`` shims, and the server's process.

    ``env`` is the server's environment (``PYTHONPATH`` decides which seamag it imports). Stop it
    with :func:`stop`. Where the platform cannot run it (not :data:`AVAILABLE`), or where importing
    seamag raises a Python warning (which a fresh interpreter would print on each command's
    stderr, and a forked child would not), the shims start a real interpreter each
    (``python -m seamag``) and there is no server (None).
    """
    folder = Path(tempfile.mkdtemp(prefix="seamag-warm-"))
    if not AVAILABLE:
        return _cold(folder), None
    sock = str(folder / "s")
    client = folder / "client.py"
    client.write_text(_CLIENT.format(socket=sock, real=sys.executable))
    for name in ("seamag", "python"):
        shim = folder / name
        shim.write_text(f'#!/bin/sh\nexec "{sys.executable}" -S -E "{client}" {name} "$@"\n')
        shim.chmod(0o755)
    here = str(Path(__file__).parent)
    code = f"import sys; sys.path.insert(0, {here!r}); import warm; warm.serve({sock!r}, {os.getpid()})"
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    line = proc.stdout.readline()
    if line.startswith(b"cold "):
        proc.wait(60)
        why = line[5:].decode().strip()
        warnings.warn(f"the warm seamag starts real interpreters: importing seamag warns: {why}", stacklevel=2)
        return _cold(folder), None
    if line.strip() != b"ready":
        proc.kill()
        raise RuntimeError(f"the warm seamag server did not start (exit {proc.wait()})")
    return folder, proc


def _cold(folder: Path) -> Path:
    """Shims in ``folder`` that start a real interpreter each."""
    for name, line in (("seamag", f'"{sys.executable}" -m seamag'), ("python", f'"{sys.executable}"')):
        shim = folder / name
        shim.write_text(f'#!/bin/sh\nexec {line} "$@"\n')
        shim.chmod(0o755)
    return folder


def stop(folder: Path, proc: subprocess.Popen | None) -> None:
    """End the server and remove its folder."""
    if proc is not None:
        proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(10)
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    for p in folder.iterdir():
        with contextlib.suppress(OSError):
            p.unlink()
    with contextlib.suppress(OSError):
        folder.rmdir()


if __name__ == "__main__":  # a manual check: python tests/support/warm.py, then run $DIR/seamag --help
    d, p = start()
    print(d)
    try:
        while True:
            time.sleep(3600)
    finally:
        stop(d, p)
