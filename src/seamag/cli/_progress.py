"""Progress on stderr: a rich bar on a terminal, nothing otherwise or with ``-q``.

Results go to stdout, so progress never mixes with them. Usage with an
estimator's ``callback(iteration, info)`` setting::

    with progress(ctx, "lm", total=100) as callback:
        cal = seamag.calibrate(b, reference=F, method="lm", callback=callback)

and for a step without iterations::

    with status(ctx, "rendering figures"):
        ...
"""

from __future__ import annotations

import contextlib
import math
import sys
from collections.abc import Callable, Iterator
from typing import Any

import click

from ..report._format import unit_label
from ._options import quiet_from

__all__ = ["progress", "status", "progress_enabled", "progress_factory"]

Callback = Callable[[int, dict], None]


def _noop(iteration: int, info: dict | None = None) -> None:
    """Accept progress and show nothing."""


def progress_enabled(quiet: bool | click.Context | None = None, stream: Any = None) -> bool:
    """Whether progress should be shown.

    Parameters
    ----------
    quiet : bool or click.Context, optional
        ``-q`` itself, or a context whose root carries it (``ctx.obj["quiet"]``).
        None: the current click context, if any.
    stream : file, optional
        Where progress would go (default ``sys.stderr``).

    Returns
    -------
    bool
        True only when not quiet and the stream is a terminal.
    """
    if quiet is None:
        quiet = click.get_current_context(silent=True)
    if isinstance(quiet, click.Context):
        quiet = quiet_from(quiet)
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return not quiet and bool(isatty and isatty())


def _info_text(info: dict | None, units: str) -> str:
    """What a progress line shows after the bar: ``RMSE 3.02 nT`` (a finished fit: the summary's decimals)."""
    if not info:
        return ""
    if info.get("final") and isinstance(info.get("rmse"), (int, float)) and math.isfinite(info["rmse"]):
        return f"RMSE {info['rmse']:.{int(info.get('decimals', 2))}f} {unit_label(info.get('units') or units)}"
    label = unit_label(units)
    for key, fmt in (("rmse", f"RMSE {{:.3g}} {label}"), ("best", "best {:.4g}"), ("cost", "cost {:.4g}")):
        value = info.get(key)
        if isinstance(value, (int, float)) and math.isfinite(value):
            return fmt.format(value)
    return ""


@contextlib.contextmanager
def progress(
    quiet: bool | click.Context | None,
    description: str,
    *,
    total: int | None = None,
    units: str = "nT",
    stream: Any = None,
) -> Iterator[Callback]:
    """Show iterations on stderr while the block runs; yield the callback to pass on.

    Parameters
    ----------
    quiet : bool or click.Context or None
        ``-q`` (see :func:`progress_enabled`).
    description : str
        Label, e.g. the method name.
    total : int, optional
        Expected iterations (a bar); None: a counter with a spinner.
    units : str
        Unit shown with an ``rmse`` in ``info``.
    stream : file, optional
        Default ``sys.stderr``.

    Yields
    ------
    callable
        ``callback(iteration, info)``: ``iteration`` counts from 0 or 1, ``info`` a dict
        that may hold ``rmse`` (units), ``best`` or ``cost``. A no-op when progress is off. The
        fit's last call carries ``final`` (``seamag.workflow._fit.final_progress``: the
        calibration's RMSE and the summary's ``decimals``): the bar fills, and once the block ends
        one line stays on stderr, ``lm: done, RMSE 3.02 nT``, the number the summary prints.
    """
    if not progress_enabled(quiet, stream):
        yield _noop
        return
    from rich.console import Console  # lazy: 50 ms, only on a terminal
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

    console = Console(file=sys.stderr if stream is None else stream)
    columns = [SpinnerColumn(), TextColumn("[bold]{task.description}")]
    columns += [BarColumn(), MofNCompleteColumn()] if total else [TextColumn("iteration {task.completed}")]
    columns += [TextColumn("{task.fields[info]}"), TimeElapsedColumn()]
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task(description, total=total, info="")
        final: list[str] = []

        def callback(iteration: int, info: dict | None = None) -> None:
            text = _info_text(info, units)
            if info and info.get("final"):  # the fit is done: the bar is full at the iterations it took
                final[:] = [text]
                bar.update(task, total=max(int(iteration), 1) if total else None, completed=int(iteration), info=text)
            else:
                bar.update(task, completed=int(iteration), info=text)

        yield callback
    if final:  # the line that stays: the method and its final RMSE, as the summary prints it
        console.print(f"{description}: done, {final[0]}", highlight=False)


@contextlib.contextmanager
def status(quiet: bool | click.Context | None, message: str, *, stream: Any = None) -> Iterator[None]:
    """A spinner with ``message`` on stderr while the block runs (nothing when quiet or not a terminal)."""
    if not progress_enabled(quiet, stream):
        yield
        return
    from rich.console import Console  # lazy: 50 ms, only on a terminal

    console = Console(file=sys.stderr if stream is None else stream)
    with console.status(message):
        yield


def progress_factory(ctx: click.Context) -> Callable[[str, str, int | None], Any]:
    """``factory(method, units, total)`` → :func:`progress` for ``ctx`` (what ``seamag.workflow.fit_file`` takes)."""

    def factory(description: str, units: str, total: int | None):
        return progress(ctx, description, units=units, total=total)

    return factory


def report_progress(ctx):
    """A ``progress(step, done, total)`` for :func:`seamag.report.write_report`: one line per figure on stderr."""
    if not progress_enabled(ctx):
        return None

    def show(step: str, done: int, total: int) -> None:
        click.echo(f"\rrendering the report: {step} ({done + 1}/{total})\033[K", err=True, nl=False)
        if done + 1 == total:
            click.echo("", err=True)

    return show
