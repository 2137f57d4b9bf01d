"""Two threads beside the main one: the reader one block ahead, the writer one block behind (issue 22).

``seamag apply`` is three stages per block of lines: read (bytes, SHA-256, line ends, pyarrow's
parse), compute (the correction, on the main thread), format and write (pyarrow's float-to-string
cast, the splice, the write). The heavy parts of the first and the last release the GIL, so on two
cores they overlap. Both helpers keep the order of the blocks and of the errors: an error raised
on a helper's thread is raised again on the main thread where the sequential code would have
raised it (the reader's when its block is asked for, the writer's at the next block or at the
end), and leaving the ``with`` block on any error stops and joins the helper before the input is
closed or the output discarded. Queues of ``depth`` blocks keep the memory flat.

Only regular files are read and written on a helper's thread: a read from a pipe, a FIFO or a
terminal, or a write into one, may wait for ever, and an interrupt (Ctrl-C, SIGTERM) must not
wait for that helper; those are read and written on the main thread (:class:`WriteNow`).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator
from typing import Any, Generic, TypeVar

T = TypeVar("T")

_POLL_S = 0.05  # how often a helper blocked on its queue looks whether it was told to stop

_ITEM, _END, _ERROR = 0, 1, 2


class ReadAhead(Generic[T]):
    """Iterate ``items`` on a thread of its own, at most ``depth`` items ahead of the consumer.

    Use as a context manager; the iterator is consumed and closed on the helper's thread only.
    """

    def __init__(self, items: Iterator[T], depth: int = 2, name: str = "seamag-read") -> None:
        self._items = items
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._stop = threading.Event()
        self._done = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def __enter__(self) -> ReadAhead[T]:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        while self._thread.is_alive():
            try:  # make room, so that a put in flight returns at once
                self._queue.get(timeout=_POLL_S)
            except queue.Empty:
                pass
        self._thread.join()

    def _put(self, message: tuple[int, Any]) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(message, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def _run(self) -> None:
        try:
            for item in self._items:
                if not self._put((_ITEM, item)):
                    return
            self._put((_END, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, raised there
            self._put((_ERROR, exc))
        finally:
            close = getattr(self._items, "close", None)
            if close is not None:
                close()

    def __iter__(self) -> Iterator[T]:
        return self

    def __next__(self) -> T:
        if self._done:
            raise StopIteration
        while True:
            try:
                kind, value = self._queue.get(timeout=_POLL_S)
                break
            except queue.Empty:
                if not self._thread.is_alive() and self._queue.empty():
                    self._done = True
                    raise RuntimeError("the reader's thread ended without a word") from None
        if kind == _ITEM:
            return value
        self._done = True
        if kind == _ERROR:
            raise value
        raise StopIteration


class WriteBehind:
    """Run ``submit``-ted calls in order on one thread of its own, at most ``depth`` waiting.

    The first call that raises stops the rest (they are dropped); its exception is raised by the
    next :meth:`submit` or by :meth:`finish`. Leaving the ``with`` block waits for the call in
    flight, so that nothing writes after it.
    """

    def __init__(self, depth: int = 2, name: str = "seamag-write") -> None:
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._error: BaseException | None = None
        self._abort = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def __enter__(self) -> WriteBehind:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._thread.is_alive():
            self._abort.set()
            self._send(None)
            self._thread.join()

    def _run(self) -> None:
        while True:
            call = self._queue.get()
            if call is None:
                return
            if self._error is not None or self._abort.is_set():
                continue  # after an error, or when told to stop: drop the rest
            fn, args = call
            try:
                fn(*args)
            except BaseException as exc:  # noqa: BLE001 - raised on the main thread
                self._error = exc

    def _send(self, call: tuple[Callable[..., object], tuple] | None) -> None:
        while True:
            try:
                self._queue.put(call, timeout=_POLL_S)
                return
            except queue.Full:
                if not self._thread.is_alive():
                    return

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            self._abort.set()
            raise error

    def submit(self, fn: Callable[..., object], *args: object) -> None:
        """Queue ``fn(*args)``; raise the error of an earlier call, if one failed."""
        self._raise()
        self._send((fn, args))

    def first_error(self, exc: BaseException) -> BaseException:
        """The error to raise when the main thread failed with ``exc``: an earlier call's, else ``exc``.

        The queued calls (earlier blocks) run first, so a write that fails (a full disk) is the
        error, as when every block was written before the next was read; an interrupt drops them.
        """
        if not isinstance(exc, (KeyboardInterrupt, SystemExit)) and self._thread.is_alive():
            self._send(None)
            self._thread.join()
        if self._error is not None:
            error, self._error = self._error, None
            return error
        return exc

    def finish(self) -> None:
        """Wait for every queued call; raise the error of the first that failed."""
        self._send(None)
        self._thread.join()
        self._raise()


class WriteNow:
    """:class:`WriteBehind`'s interface, each call run at once on the calling thread (streams, stdout)."""

    def __enter__(self) -> WriteNow:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def submit(self, fn: Callable[..., object], *args: object) -> None:
        """Run ``fn(*args)`` now."""
        fn(*args)

    def finish(self) -> None:
        """Nothing waits."""

    def first_error(self, exc: BaseException) -> BaseException:
        """``exc``: every earlier call ran before it."""
        return exc
