"""``python -m seamag`` and the ``seamag`` console script (:func:`run`).

The signal handlers go in first (:func:`seamag._startup.guard_startup`, standard library
only), then click and the commands are imported: a signal during start-up ends the run with
``128 + signum`` and one line, never a traceback. BLAS gets one thread unless the user set
one (:func:`seamag._startup.one_blas_thread`: faster on seamag's small matrices).
"""

import sys

from ._startup import guard_startup, one_blas_thread

guard_startup()
one_blas_thread()  # before numpy is imported (by a command's body)

from .cli import main  # noqa: E402 - after the handlers, on purpose


def run() -> int:
    """The console script's entry: the exit code of :func:`seamag.cli.main`."""
    return main()


if __name__ == "__main__":
    sys.exit(run())
