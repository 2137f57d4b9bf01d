"""Atomic output: write to a temporary file beside the target, then rename.

A failed or interrupted run leaves no partial file, and an existing file is
never replaced unless the caller says so.

- The temporary file is ``.NAME.XXXX.part`` in the target's folder. It is removed
  when the writer fails, when an exception unwinds through it (a ``KeyboardInterrupt``
  from Ctrl-C, or :class:`~seamag.errors.Interrupted` raised by the handlers that
  :func:`signals_as_interrupts` installs for SIGTERM and SIGHUP), and, as a second
  line, by an ``atexit`` hook and by :func:`remove_live_temps`, which delete every
  temporary file still open (the registry of live temporary files).
- A symbolic link is written *through*: the file it points to is replaced and the
  link stays a link. Replacing an existing file keeps its permission bits.
- ``"-"`` is stdout: written as it comes (a pipe cannot be renamed into place), and never
  "exists".
- With ``compress=True`` a name ending ``.gz``, ``.bz2`` or ``.xz`` is written compressed
  (gzip with no time stamp, so the same table gives the same bytes).
"""

from __future__ import annotations

import atexit
import bz2
import contextlib
import gzip
import io
import lzma
import os
import secrets
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO

from ..errors import Interrupted, OutputExistsError, UsageError

__all__ = [
    "atomic_write",
    "check_writable",
    "remove_live_temps",
    "signals_as_interrupts",
    "worker_signals",
    "write_target",
]

#: Temporary files being written now (absolute paths); what :func:`remove_live_temps` deletes.
_LIVE_TEMPS: set[str] = set()
_LIVE_LOCK = threading.Lock()
#: Signals that end a run (SIGHUP only where it exists).
_TERMINATING = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


def write_target(path: str | os.PathLike) -> Path:
    """The file that writing ``path`` replaces: the end of its symbolic links, else ``path``.

    Parameters
    ----------
    path : path-like
        An output path, which may be a symbolic link (also a dangling one).

    Returns
    -------
    pathlib.Path
        ``path`` itself when it is not a link.
    """
    p = Path(path)
    return Path(os.path.realpath(p)) if p.is_symlink() else p


def check_writable(path: str | os.PathLike, *, overwrite: bool) -> Path:
    """Fail early (before any work) when ``path`` cannot be written.

    A symbolic link is judged by the file it points to (which is what gets written).

    Parameters
    ----------
    path : path-like
        The output file.
    overwrite : bool
        Whether an existing file may be replaced.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false.
    UsageError
        ``path`` is a folder; its folder does not exist or is not writable.
    """
    p = Path(path)
    if os.fspath(path) == "-":
        return p  # stdout
    if p.is_dir():
        raise UsageError(f"{p}: is a folder, not a file; name an output file")
    if p.exists() and not overwrite:
        raise OutputExistsError(f"{p}: output exists; pass --overwrite (overwrite=True) to replace it")
    target = write_target(p)
    parent = target.parent if str(target.parent) else Path(".")
    shown = f"{p} (a link to {target})" if target != p else str(p)
    if not parent.is_dir():
        raise UsageError(f"{shown}: folder {parent} does not exist; create it or choose another output path")
    if not os.access(parent, os.W_OK):
        raise UsageError(f"{shown}: folder {parent} is not writable; choose another output path")
    return p


def _register(tmp: str) -> None:
    with _LIVE_LOCK:
        _LIVE_TEMPS.add(tmp)


def _forget(tmp: str) -> None:
    with _LIVE_LOCK:
        _LIVE_TEMPS.discard(tmp)


def remove_live_temps() -> int:
    """Delete every temporary file an :func:`atomic_write` still has open; how many were there.

    The second line of defence after the writers' own cleanup: called at interpreter
    exit (``atexit``) and by a batch worker that a signal ends.

    Returns
    -------
    int
        Number of temporary files deleted.
    """
    with _LIVE_LOCK:
        temps = list(_LIVE_TEMPS)
        _LIVE_TEMPS.clear()
    removed = 0
    for tmp in temps:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
            removed += 1
    return removed


atexit.register(remove_live_temps)


def _raise_interrupted(signum: int, frame: object) -> None:
    raise Interrupted(signum)


@contextlib.contextmanager
def signals_as_interrupts() -> Iterator[None]:
    """Turn SIGTERM and SIGHUP into :class:`~seamag.errors.Interrupted` while the block runs.

    By default these signals end Python at once, leaving temporary ``.part`` files;
    raised as an exception instead, they unwind through every writer's cleanup (SIGINT
    already raises ``KeyboardInterrupt``). The previous handlers come back on exit. Does
    nothing outside the main thread (only it may set handlers).

    Examples
    --------
    >>> with signals_as_interrupts():
    ...     pass
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}
    for signum in _TERMINATING:
        with contextlib.suppress(OSError, ValueError):
            handler = signal.getsignal(signum)
            if handler is signal.SIG_IGN:  # nohup and friends: keep ignoring
                continue
            previous[signum] = handler
            signal.signal(signum, _raise_interrupted)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            with contextlib.suppress(OSError, ValueError, TypeError):
                signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


def _end_worker(signum: int, frame: object) -> None:
    remove_live_temps()
    os._exit(128 + signum)


def worker_signals() -> None:
    """Signal set-up for a batch worker process (a process pool's ``initializer``).

    SIGINT is ignored (Ctrl-C reaches the whole process group; the parent decides and
    stops the workers); SIGTERM and SIGHUP delete the worker's temporary files and end
    it at once with ``128 + signum`` (an exception would only end the current task, and
    the pool would hand the worker the next one).
    """
    with contextlib.suppress(OSError, ValueError, AttributeError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    for signum in _TERMINATING:
        with contextlib.suppress(OSError, ValueError):
            signal.signal(signum, _end_worker)


def _new_temp(folder: Path, name: str) -> tuple[int, str]:
    """Create ``.NAME.XXXXXXXX.part`` in ``folder``, registered *before* it exists; (fd, path).

    So a signal at any point leaves nothing behind: before the file exists there is nothing to
    remove (a registered name that was never made is skipped), after it the registry knows it.
    Blocking signals around ``mkstemp`` does not give that: a process-directed signal reaches
    another thread (numpy's BLAS threads do not block it), and Python runs the handler in the
    main thread anyway, between ``mkstemp`` creating the file and the file being registered.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)
    while True:
        tmp = os.path.join(folder, f".{name}.{secrets.token_hex(4)}.part")
        _register(tmp)
        try:
            return os.open(tmp, flags, 0o600), tmp
        except FileExistsError:
            _forget(tmp)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            _forget(tmp)
            raise


def _file_mode(existing: Path | None) -> int:
    if existing is not None:
        with contextlib.suppress(OSError):
            return os.stat(existing).st_mode & 0o7777
    # The temporary file is 0600; give a new file the usual permissions for a data product.
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


#: Output name endings written compressed by ``atomic_write(..., compress=True)``.
_COMPRESSORS = {
    ".gz": lambda fh: gzip.GzipFile(filename="", fileobj=fh, mode="wb", mtime=0),
    ".bz2": lambda fh: bz2.BZ2File(fh, mode="wb"),
    ".xz": lambda fh: lzma.LZMAFile(fh, mode="wb"),
}


@contextlib.contextmanager
def _to_stdout(mode: str, newline: str | None) -> Iterator[IO]:
    sys.stdout.flush()
    out = sys.stdout.buffer
    if "b" in mode:
        yield out
        out.flush()
        return
    text = io.TextIOWrapper(out, encoding="utf-8", newline=newline, write_through=True)
    try:
        yield text
        text.flush()
    finally:
        text.detach()  # leave stdout open


@contextlib.contextmanager
def _layers(raw: IO[bytes], mode: str, newline: str | None, packer) -> Iterator[IO]:
    """``raw`` wrapped in the compressor (if any) and a UTF-8 text layer (text mode)."""
    packed = packer(raw) if packer is not None else None
    inner = packed if packed is not None else raw
    if "b" in mode:
        yield inner
    else:
        text = io.TextIOWrapper(inner, encoding="utf-8", newline=newline)
        yield text
        text.flush()
        text.detach()
    if packed is not None:
        packed.close()  # writes the trailer; leaves ``raw`` open


@contextlib.contextmanager
def atomic_write(
    path: str | os.PathLike,
    *,
    overwrite: bool = False,
    mode: str = "w",
    newline: str | None = "",
    compress: bool = False,
) -> Iterator[IO]:
    """Open a temporary file for writing that replaces ``path`` only on success.

    Parameters
    ----------
    path : path-like
        Final destination. A symbolic link is written through: its target is
        replaced, the link stays.
    overwrite : bool
        Allow replacing an existing file.
    mode : {"w", "wb"}
        Text or binary.
    newline : str or None
        Passed to :func:`open` in text mode (``""``: write line ends as given).
    compress : bool
        Write gzip, bzip2 or xz when the name ends ``.gz``, ``.bz2`` or ``.xz``.

    Raises
    ------
    OutputExistsError
        ``path`` exists (or appeared while writing) and ``overwrite`` is false.
    UsageError
        As :func:`check_writable`.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_write(d / "a.txt") as f:
    ...     _ = f.write("hello")
    >>> (d / "a.txt").read_text()
    'hello'
    """
    if os.fspath(path) == "-":
        with _to_stdout(mode, newline) as fh:
            yield fh
        return
    p = check_writable(path, overwrite=overwrite)
    target = write_target(p)
    packer = _COMPRESSORS.get(p.suffix.lower()) if compress else None
    folder = target.parent if str(target.parent) else Path(".")
    fd, tmp = _new_temp(folder, target.name)  # a signal from here on: the registry knows the file
    try:
        with os.fdopen(fd, "wb") as raw:
            with _layers(raw, mode, newline, packer) as fh:
                yield fh
            raw.flush()
            os.fsync(raw.fileno())
        existed = target.exists()
        if existed and not overwrite:  # appeared while we worked
            raise OutputExistsError(f"{p}: output appeared while writing; pass --overwrite to replace it")
        os.chmod(tmp, _file_mode(target if existed else None))
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        _forget(tmp)
