"""The click group (``seamag``), which loads each command's module only when that command runs.

Commands live one per module (``seamag.cli._<module>``), each a plain ``click.command``
that declares its options with click alone; its work is in ``seamag.cli._<module>_body``
(:func:`body`), which imports the library, so that ``seamag COMMAND --help`` and an option
error cost no numpy (issue 22). :data:`COMMANDS` names them with their one-line
help, so that ``seamag --help`` lists them without importing any (nor numpy), and
``seamag COMMAND`` imports that command's module alone (click's documented "LazyGroup"
pattern). Options shared by several commands are in :mod:`seamag.cli._options`.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import logging
import sys
import warnings
from collections.abc import Iterator
from types import ModuleType

import click

from .._version import __version__
from ..errors import SeamagWarning

CONTEXT = {"help_option_names": ["-h", "--help"], "max_content_width": 100}

#: Every command: ``name: (module under seamag.cli, one-line help)``. The module defines a
#: ``click.command`` under the command's name; the help is its first sentence, kept here so
#: that ``seamag --help`` needs no command module (tests/test_startup.py checks they agree).
COMMANDS: dict[str, tuple[str, str]] = {
    "anomaly": (
        "_anomaly",
        "The magnetic anomaly along SURVEY corrected by CALIBRATION, with its 1σ and the line checks.",
    ),
    "apply": ("_apply", "Apply CALIBRATION (JSON) to INPUT; write every input column plus x_cal, y_cal, z_cal, f_cal."),
    "batch": (
        "_batch",
        "Calibrate and correct each INPUT on its own; write DIR/<name>.cal.json, .corrected.csv, .log.",
    ),
    "calibrate": (
        "_calibrate",
        "Estimate a correction from a calibration manoeuvre in INPUT (CSV/text with a header, or a log).",
    ),
    "compensate": (
        "_compensate",
        "Fit a Tolles-Lawson compensation of a scalar magnetometer on a box record, and apply it.",
    ),
    "compasses": ("_compasses", "Calibrate every compass of an ArduPilot or PX4 LOG, compare them, and pick the best."),
    "convert": (
        "_acquisition",
        "Turn an MCU frame stream or SD-card log, or an autopilot/robot/array log, into the CSV seamag reads.",
    ),
    "demo": ("_demo", "Simulate the paper's dive, calibrate it, check it on a survey, and write the files to --out."),
    "export": ("_export", "Write CALIBRATION (JSON) as the firmware's own parameters: ArduPilot, PX4 or ROS."),
    "igrf": (
        "_igrf",
        "IGRF-14 field at a site: north, east, down, total (nT or --units), inclination, declination (deg).",
    ),
    "live": ("_live", "Calibrate live from the MCU's serial stream while the vehicle turns."),
    "report": ("_report", "Write a self-contained HTML report of CAL.json (one or more) applied to INPUT."),
    "simulate": ("_simulate", "Simulate a calibration manoeuvre with known truth."),
}


#: What of stdout a run keeps to compare its warnings with (a larger output is not kept: its warnings all print).
STDOUT_KEPT = 1 << 20


class _StdoutCopy:
    """``sys.stdout`` that keeps a copy of what the command prints (the card), up to :data:`STDOUT_KEPT`."""

    def __init__(self, stream) -> None:
        self._stream = stream
        self.parts: list[str] = []
        self.size = 0

    def write(self, text: str) -> int:  # noqa: D102 - a stream's own method
        if self.size <= STDOUT_KEPT and isinstance(text, str):
            self.parts.append(text)
            self.size += len(text)
        return self._stream.write(text)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)

    def letters(self) -> str:
        """What was printed, without its white space ("" once more than :data:`STDOUT_KEPT` was printed).

        Without it, a card's line wrapping (at a space or a hyphen) does not hide a message.
        """
        return "".join("".join(self.parts).split()) if self.size <= STDOUT_KEPT else ""


@contextlib.contextmanager
def warnings_as_log_lines() -> Iterator[None]:
    """Python warnings raised while a command runs become one ``seamag: ...`` log line each, at its end.

    The library warns (``warnings.warn``, :class:`~seamag.errors.IdentifiabilityWarning`...) for Python
    callers; on a terminal Python's form (``/path/_calibrate.py:358: IdentifiabilityWarning: ...`` and the
    source line) is noise. Here each distinct message goes to the ``seamag`` logger once (so ``-q``
    silences it like any warning), after the command, and not at all when the command's stdout (its
    card, or its JSON) already says it. Another package's warning keeps its category's name.
    """
    seen: list[str] = []

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = " ".join(str(message).split())
        if not issubclass(category, SeamagWarning):
            text = f"{category.__name__}: {text}"
        if text not in seen:
            seen.append(text)

    copy = _StdoutCopy(sys.stdout)
    old = sys.stdout
    sys.stdout = copy
    try:
        with warnings.catch_warnings():
            warnings.showwarning = show
            yield
    finally:
        if sys.stdout is copy:
            sys.stdout = old
        printed = copy.letters()
        log = logging.getLogger("seamag")
        for text in seen:
            bare = "".join(text.split())
            if bare in printed or "".join(json.dumps(text)[1:-1].split()) in printed:
                continue
            log.warning("%s", text)


class StdoutClosed(Exception):
    """The reader of stdout went away (``seamag ... | head``): the run ends quietly (exit 141).

    Raised from the ``BrokenPipeError`` so that click, which would turn it into exit 1,
    lets it through to :func:`seamag.cli.main`.
    """


class GroupedOption(click.Option):
    """A rarely used setting: given as ``--set KEY=VALUE`` (or in ``--settings FILE``), its flag hidden.

    The option itself keeps the setting's type, default and help (what ``--set help`` prints)
    and its old flag, which still works for one release and warns that it is deprecated.
    """

    def __init__(self, *args, legacy: bool = True, **kwargs) -> None:
        kwargs["hidden"] = True
        #: Whether the flag is a 0.1 flag kept for one release (warned about); a newer setting's flag is not.
        self.legacy = legacy
        super().__init__(*args, **kwargs)


def body(declaration: str) -> ModuleType:
    """The module that does the work of the command declared in module ``declaration``.

    ``seamag.cli._calibrate`` declares ``calibrate``'s options (click and the light option
    modules only) and its callback calls ``body(__name__).run(...)``: ``seamag.cli._calibrate_body``
    is imported then, with numpy and the library, so that ``--help`` and a usage error do not pay
    for them (tests/test_startup.py runs every command's ``--help`` and checks).
    """
    return importlib.import_module(f"{declaration}_body")


class _Commands(dict):
    """The group's ``commands``: a command missing from it is imported on first use (:data:`COMMANDS`).

    ``cli.commands["calibrate"]`` imports ``seamag.cli._calibrate`` then; iterating lists only
    the commands loaded so far (:meth:`_Group.all_commands` loads them all).
    """

    def __missing__(self, name: str) -> click.Command:
        if name not in COMMANDS:
            raise KeyError(name)
        module = importlib.import_module(f"{__package__}.{COMMANDS[name][0]}")
        command = getattr(module, name, None)
        if not isinstance(command, click.Command):  # pragma: no cover - a wrong COMMANDS entry
            raise KeyError(f"seamag.cli.{COMMANDS[name][0]} defines no command {name!r}")
        self[name] = command
        return command


class _Group(click.Group):
    """seamag's group: commands loaded on demand (:data:`COMMANDS`), a closed stdout handled.

    A closed stdout (EPIPE) while parsing or running becomes :class:`StdoutClosed`.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.commands = _Commands(self.commands)

    def list_commands(self, ctx: click.Context) -> list[str]:  # noqa: D102 - click's own method
        return sorted({*COMMANDS, *self.commands})

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:  # noqa: D102
        try:
            return self.commands[cmd_name]
        except KeyError:
            return None

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        """The ``Commands:`` section of ``seamag --help``, from :data:`COMMANDS` (no command imported)."""
        names = self.list_commands(ctx)
        if not names:  # pragma: no cover
            return
        limit = formatter.width - 6 - max(len(name) for name in names)
        rows = []
        for name in names:
            if name in COMMANDS:
                stand_in = click.Command(name, help=COMMANDS[name][1])  # click's own shortening
                rows.append((name, stand_in.get_short_help_str(limit)))
            elif not self.commands[name].hidden:
                rows.append((name, self.commands[name].get_short_help_str(limit)))
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def all_commands(self) -> dict[str, click.Command]:
        """Every command by name, each module imported (for :func:`seamag.cli.flag_names` and the tests)."""
        return {name: self.commands[name] for name in sorted({*COMMANDS, *self.commands})}

    def make_context(self, *args, **kwargs) -> click.Context:  # noqa: D102 - click's own method
        try:
            return super().make_context(*args, **kwargs)
        except BrokenPipeError as exc:  # --help into a closed pipe
            raise StdoutClosed(str(exc)) from exc

    def invoke(self, ctx: click.Context):  # noqa: D102 - click's own method
        try:
            with warnings_as_log_lines():
                return super().invoke(ctx)
        except BrokenPipeError as exc:
            raise StdoutClosed(str(exc)) from exc

    def loaded_command(self, name: str) -> click.Command | None:
        """The command ``name``, its module imported if it is not yet (None for no such command)."""
        try:
            return self.commands[name]
        except KeyError:
            return None

    def loaded_commands(self) -> dict[str, click.Command]:
        """The commands whose modules are imported already (the one that runs, and any it loaded)."""
        return dict(dict.items(self.commands))


@click.group(cls=_Group, context_settings=CONTEXT)
@click.version_option(__version__, prog_name="seamag")
@click.option("-v", "--verbose", count=True, help="More detail on stderr (and tracebacks on errors).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors on stderr; no progress.")
@click.pass_context
def cli(ctx: click.Context, verbose: int, quiet: bool) -> None:
    """Calibrate three-axis vector magnetometers on the vehicles that carry them.

    Results go to stdout (``--json`` for programs), logs and progress to stderr.
    Exit codes: 0 ok, 2 usage error (also a missing file), 3 bad input data, 4 not
    trustworthy under --strict or refused (outside the physical region), 5 the
    environment (disk full, file size limit, permission denied, a link loop, out of
    memory), 1 unexpected (a bug), 130 Ctrl-C (143 SIGTERM, 129 SIGHUP), 141 stdout
    closed.
    """
    ctx.ensure_object(dict)
    ctx.obj["verbose"] = verbose
    ctx.obj["quiet"] = quiet
    level = logging.ERROR if quiet else (logging.DEBUG if verbose > 1 else logging.INFO if verbose else logging.WARNING)
    logging.basicConfig(level=level, format="seamag: %(message)s")
    # basicConfig does nothing once the root logger has a handler (a second main() in one process:
    # a caller's script, the tests), so the level a -q or -v of an earlier run set would stay.
    logging.getLogger().setLevel(level)
