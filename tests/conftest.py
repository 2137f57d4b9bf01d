"""Session-wide test fixtures (issue 22: the suite in minutes).

``warm_seamag``: the folder of a warm ``seamag`` and ``python`` (:mod:`support.warm`) for tests
that run shell commands as written; each command forks from one interpreter that imported
seamag once, instead of starting a new one. The server imports the seamag under test (this
tree's ``src`` first on ``PYTHONPATH``, as the examples' own environment has it).
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from support import warm

ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config):
    """Give the suite's children SIGINT back where the suite was started with it ignored.

    A suite started in the background of a non-interactive shell (``make test &``, ``nohup``,
    some CI runners) inherits SIGINT ignored, and so would every process it starts: the Ctrl-C
    tests would then wait for an interrupt that cannot arrive. A Python handler here is reset
    to the default in each child at its ``exec``, so the children start as from a terminal.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def warm_seamag():
    env = {**os.environ, "MPLBACKEND": "Agg"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT / "src"), os.environ.get("PYTHONPATH")) if p)
    folder, proc = warm.start(env)
    try:
        yield folder
    finally:
        warm.stop(folder, proc)
