"""``seamag demo``'s work: the paper's dive end to end, on simulated data.

Its options and help are declared in :mod:`seamag.cli._demo` (click alone: ``--help`` imports no numpy).
"""

from __future__ import annotations

from pathlib import Path

import click

from .._demo import run_demo
from ..report import parse_meta
from ._progress import progress_factory, status


def run(ctx, out_dir, seed, title, meta, overwrite) -> None:
    """The command's work (``seamag demo --help`` says what it does)."""

    def step(message: str):
        return status(ctx, message)

    text = run_demo(
        Path(out_dir),
        seed=0 if seed is None else seed,
        overwrite=overwrite,
        progress=progress_factory(ctx),
        step=step,
        title=title,
        meta=parse_meta(meta),
    )
    click.echo(text)
