"""The grouped settings of calibrate and batch: ``--set KEY=VALUE`` and ``--settings FILE``.

The rarely used search and term settings (:data:`GROUPED`) are one hidden
:class:`~._app.GroupedOption` each, given as ``--set KEY=VALUE`` (repeatable) or in a JSON / TOML
``--settings FILE``, so that ``--help`` fits one screen; their old flags still work, deprecated.
:func:`settings_options` declares the mechanism, ``--set help`` lists the settings
(:func:`settings_help`), and :func:`settings_of` merges everything a command was given into one
mapping for :class:`seamag.workflow.CalibrateOptions` (each value converted by its option's type;
an unknown key, a bad value or a key given twice refused by name).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Collection
from pathlib import Path
from typing import Any

import click
from click.core import ParameterSource

from .._declared import MAX_WEIGHT, N_CELLS, WEIGHTINGS
from ..errors import UsageError
from ._app import GroupedOption  # defined with the group: seamag --help needs it, not this module
from ._types import COUNT, POSITIVE

__all__ = ["GROUPED", "SETTINGS_PARAMS", "settings_options", "settings_of", "settings_help", "grouped_params"]

try:  # Python 3.11+; on 3.10 a settings file is JSON
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    tomllib = None


log = logging.getLogger("seamag")


#: The rarely used search and term settings of ``calibrate`` and ``batch`` (CalibrateOptions' field
#: names): ``--set KEY=VALUE`` or ``--settings FILE`` instead of a flag each, so that ``--help`` fits
#: one screen. Their flags (``--population`` …) are hidden aliases, deprecated in 0.2.
GROUPED = (
    "population",
    "iterations",
    "polish",
    "variant",
    "preset",
    "bounds",
    "tolerances",
    "cost",
    "f_scale",
    "weights",
    "state_derivative",
    "state_lag",
    "temperature_model",
    "temperature_reference",
    "max_samples",
)


#: The parameters of the ``--set``/``--settings`` mechanism itself (not settings).
SETTINGS_PARAMS = ("set_values", "settings_file")


def _grouped(*decls, **attrs):
    return click.option(*decls, cls=GroupedOption, **attrs)


def _grouped_options() -> list:
    """The hidden options of :data:`GROUPED`: their old flags, types, defaults and help."""
    return [
        _grouped(
            "--population", type=COUNT, default=None, metavar="N", help="Population size (pso, ga, psoga; paper: 100)."
        ),
        _grouped(
            "--iterations", type=COUNT, default=None, metavar="N", help="Iterations (pso, ga, psoga; paper: 200)."
        ),
        _grouped("--polish", is_flag=True, help="Finish pso, ga, psoga with the lm step."),
        _grouped(
            "--variant",
            default=None,
            metavar="NAME",
            help="psoga's reading of the paper's §3.4: better-half (default), better-half-always, worse-half "
            "(seamag 0.1), catastrophe.",
        ),
        _grouped(
            "--preset",
            type=click.Choice(["seamag", "paper"]),
            default=None,
            help="Constants the paper leaves unstated (pso, ga, psoga): seamag (tuned; default) or paper "
            "(a reconstruction of the text's literal operators).",
        ),
        _grouped(
            "--bounds",
            default=None,
            metavar="scale=S,nonorthogonality_deg=A,offset=H",
            help="Search box of pso, ga, psoga from datasheet worst cases (offset in data units) around a sphere fit.",
        ),
        _grouped(
            "--tolerances",
            default=None,
            metavar="scale=S,nonorthogonality_deg=A,offset=H",
            help="Datasheet-style 1σ tolerances as a prior (lm).",
        ),
        _grouped(
            "--cost",
            type=click.Choice(["geometric", "magnitude"]),
            default=None,
            help="lm's residual: geometric (default; unbiased for per-axis sensor noise) or magnitude "
            "(the paper's eq. 22).",
        ),
        _grouped("--f-scale", type=POSITIVE, default=None, help="Residual scale of the robust --loss (data units)."),
        _grouped(
            "--weights",
            legacy=False,
            type=click.Choice(list(WEIGHTINGS)),
            default="uniform",
            help=f"coverage: each sample weighted 1/count of its field-direction cell (of {N_CELLS}), capped at "
            f"{MAX_WEIGHT:g}× the mean, so a cruise-dominated record does not fit its one heading best; costs σ "
            "(the fit is worth n_eff = (Σw)²/Σw² samples, recorded). Default uniform.",
        ),
        _grouped(
            "--state-derivative", is_flag=True, help="With --state: also each column's time derivative (time column)."
        ),
        _grouped(
            "--state-lag",
            default=None,
            metavar="COL=auto|SECONDS[,COL=…]",
            help="With --state: a state column's lag behind the magnetometer (time column): estimated with its σ "
            "(auto), or given. apply reads the column at t + lag.",
        ),
        _grouped(
            "--temperature-model",
            type=click.Choice(["linear", "quadratic"]),
            default="linear",
            help="Order of the temperature drift in T − T₀ (default linear).",
        ),
        _grouped(
            "--temperature-reference",
            type=float,
            default=None,
            metavar="DEGC",
            help="T₀ of the temperature drift, °C (default: the record's median temperature).",
        ),
        _grouped(
            "--max-samples",
            legacy=False,
            type=COUNT,
            default=None,
            metavar="N",
            help="Most samples read from an input (a .gz that expands without bound stops there, exit 3; default: "
            "half this machine's memory at 0.6 KB per sample).",
        ),
    ]


def _set_help(ctx, param, value):
    """``--set help``: list the command's grouped settings, then exit (eager, like --help)."""
    if value and any(v.strip().lower() == "help" for v in value):
        click.echo(settings_help(ctx.command))
        ctx.exit(0)
    return value


def settings_help(command: click.Command) -> str:
    """The text of ``--set help``: each grouped setting of ``command`` with its value and help."""
    rows = [(f"{p.name}={_value_word(p)}", p.help or "") for p in grouped_params(command)]
    formatter = click.HelpFormatter(width=100)
    with formatter.section(f"Settings of seamag {command.name} (--set KEY=VALUE, repeatable; or --settings FILE)"):
        formatter.write_dl(rows)
    formatter.write_paragraph()
    formatter.write_text(
        'A settings file is JSON or TOML with these keys, e.g. {"population": 100, "polish": true}; '
        "--set wins over it. The old flags (--population 100 …) still work, deprecated."
    )
    return formatter.getvalue().rstrip()


def _value_word(param: click.Parameter) -> str:
    if getattr(param, "is_flag", False):
        return "true|false"
    if isinstance(param.type, click.Choice):
        return "|".join(param.type.choices)
    return param.metavar or param.type.name.upper().replace(" ", "_")


def grouped_params(command: click.Command) -> list[click.Option]:
    """The grouped settings (:class:`GroupedOption`) ``command`` takes, in declaration order."""
    return [p for p in command.params if isinstance(p, GroupedOption)]


def settings_options(f):
    """``--set KEY=VALUE`` (repeatable) and ``--settings FILE``: the grouped settings of the command."""
    f = click.option(
        "--settings",
        "settings_file",
        type=click.Path(dir_okay=False),
        default=None,
        metavar="FILE",
        help="Those settings from a JSON or TOML file (--set wins).",
    )(f)
    return click.option(
        "--set",
        "set_values",
        multiple=True,
        metavar="KEY=VALUE",
        is_eager=True,
        callback=_set_help,
        help="A rare search or term setting (repeat; --set help lists them).",
    )(f)


def settings_of(ctx: click.Context, own: Collection[str]) -> dict:
    """The :class:`~seamag.workflow.CalibrateOptions` fields a command was given, as a mapping.

    Parameters
    ----------
    ctx : click.Context
        The command's context, after parsing.
    own : collection of str
        The command's own parameters (``output``, ``overwrite`` …), declared by the command and left out.

    Returns
    -------
    dict
        Every other parameter, with ``--settings FILE`` and then ``--set KEY=VALUE`` merged into
        the grouped settings (each value converted by its setting's type). A grouped setting given
        by its old flag is kept and warned about (deprecated).

    Raises
    ------
    UsageError
        An unknown key (naming the nearest and listing the valid ones), a bad value, a key given
        twice, an unreadable settings file.
    """
    grouped = {p.name: p for p in grouped_params(ctx.command)}
    values = {k: v for k, v in ctx.params.items() if k not in own and k not in SETTINGS_PARAMS}
    by_flag = set()
    for name, param in grouped.items():
        if ctx.get_parameter_source(name) is ParameterSource.COMMANDLINE:
            by_flag.add(name)
            if not getattr(param, "legacy", True):
                continue
            log.warning(
                "%s is deprecated and goes in seamag 0.3: use --set %s=%s",
                param.opts[0],
                name,
                _as_text(values[name]),
            )
    given: dict[str, Any] = {}
    settings_file = ctx.params.get("settings_file")
    if settings_file is not None:
        for key, raw in _read_settings(settings_file).items():
            given[key] = _convert(ctx, grouped, key, raw, f"--settings {settings_file}")
    from_set: dict[str, Any] = {}
    for item in ctx.params.get("set_values") or ():
        key, sep, raw = str(item).partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"--set {item!r}: need KEY=VALUE, e.g. --set population=100 (--set help lists the keys)")
        value = _convert(ctx, grouped, key, raw.strip(), "--set")
        if key in from_set:
            raise UsageError(f"--set {key}: given twice ({_as_text(from_set[key])}, {raw.strip()}); keep one")
        from_set[key] = value
    given.update(from_set)
    for key in sorted(by_flag & set(given)):
        raise UsageError(f"{grouped[key].opts[0]} and --set/--settings {key}: the same setting twice; keep --set")
    values.update(given)
    return values


def _convert(ctx: click.Context, grouped: dict, key: str, raw: Any, where: str) -> Any:
    """One grouped setting's value, converted by its option's declared type."""
    if key not in grouped:
        if key in ctx.params and key not in SETTINGS_PARAMS:
            option = next(p for p in ctx.command.params if p.name == key)
            raise UsageError(f"{where}: {key} has its own option; give {option.opts[0]} instead")
        raise UsageError(
            f"{where}: {UsageError.unknown_key(key, list(grouped), f'setting of seamag {ctx.command.name}')}"
        )
    param = grouped[key]
    if raw is None:
        return param.default
    try:
        return param.type.convert(raw, param, ctx)
    except click.BadParameter as exc:
        raise UsageError(f"{where} {key}={raw}: {exc.message}") from None


def _as_text(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _read_settings(path: str) -> dict:
    """``--settings FILE``: one JSON object or TOML table of grouped settings."""
    suffix = Path(path).suffix.lower()
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise UsageError(f"--settings {path}: file not found; check the path") from None
    except OSError as exc:
        raise UsageError(f"--settings {path}: cannot read it ({exc.strerror or exc})") from None
    if suffix == ".toml":
        if tomllib is None:
            raise UsageError(f"--settings {path}: TOML needs Python 3.11 or later; write the settings as JSON")
        try:
            doc = tomllib.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            raise UsageError(f"--settings {path}: not TOML ({exc})") from None
    else:
        try:
            doc = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            why = str(exc).splitlines()[0][:120] if not isinstance(exc, RecursionError) else "nested too deep"
            raise UsageError(f"--settings {path}: not JSON ({why}); give a JSON object or a .toml file") from None
    if not isinstance(doc, dict):
        raise UsageError(f"--settings {path}: need a JSON object of KEY: VALUE, found a {type(doc).__name__}")
    return doc
