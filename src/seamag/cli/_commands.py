"""The core commands: calibrate, apply, igrf, simulate, demo.

Each command parses, calls the library and prints. Heavy imports happen inside
the commands so ``seamag --help`` is instant.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import click

from ._app import cli, columns_option, json_option, overwrite_option, seed_option

log = logging.getLogger("seamag")


def units_option(f):
    """``--units``: unit of the readings (shared by calibrate, apply, report, batch)."""
    return click.option(
        "--units",
        default=None,
        metavar="UNIT",
        help="Unit of the readings and of --reference/--field-ned: nT, uT (µT), mT, T, gauss (G), mG, or a raw "
        "unit such as counts. Default: the unit in the x/y/z column names (mag_x (uT), Bx_gauss), else nT. "
        "The IGRF reference is converted to it.",
    )(f)


def _echo_json(obj) -> None:
    click.echo(json.dumps(obj, indent=2, allow_nan=False))


def _parse_matrix(text: str):
    """``--fix-matrix``: a calibration file or a JSON 3×3 list."""
    import numpy as np

    from .._calibration import load_calibration
    from ..errors import UsageError

    stripped = text.strip()
    if stripped.startswith("["):
        try:
            m = np.array(json.loads(stripped), dtype=float)
        except (json.JSONDecodeError, TypeError, ValueError):
            raise UsageError(
                f"--fix-matrix: {text!r} is not a JSON 3×3 list like '[[1,0,0],[0,1,0],[0,0,1]]'"
            ) from None
        if m.shape != (3, 3):
            raise UsageError(f"--fix-matrix: need a 3×3 list, got shape {m.shape}")
        return m
    return load_calibration(stripped).matrix


def _reference_from_options(reference, site, date):
    """(reference value or None, reference description) from --reference / --site --date."""
    from ..errors import UsageError

    if reference is not None and site is not None:
        raise UsageError("give either --reference or --site/--date, not both")
    if reference is not None:
        if not 0 < reference < float("inf"):  # also refuses nan and inf
            raise UsageError("--reference: the field magnitude must be a positive number")
        return float(reference), {"kind": "constant", "total": float(reference), "source": "--reference"}
    if site is not None:
        if date is None:
            raise UsageError("--site needs --date YYYY-MM-DD (the IGRF changes by tens of nT a year)")
        from .._igrf import igrf_reference, parse_date, parse_site

        lat, lon, depth = parse_site(site)
        return igrf_reference(lat, lon, depth, parse_date(date))
    if date is not None:
        raise UsageError("--date goes with --site LAT,LON,DEPTH_M")
    return None, {"kind": "estimated"}


def _decimals(cal) -> int:
    """Decimals that resolve ~3e-7 of the field whatever the unit (2 for nT, 5 for µT, 7 for gauss)."""
    import math

    total = cal.reference.get("total")
    try:
        total = abs(float(total))
    except (TypeError, ValueError):
        return 2
    if not math.isfinite(total) or total == 0:
        return 2
    return int(min(9, max(0, 6 - math.floor(math.log10(total)))))


def _fmt_vec(v) -> str:
    return "?" if v is None else "[" + ", ".join(f"{x:.1f}" for x in v) + "]"


def _format_summary(cal, label: str = "") -> str:
    """The before/after table printed by calibrate and demo (plain text, pasteable)."""
    import numpy as np

    m = cal.metrics
    u = cal.units
    dec = _decimals(cal)
    lines = []
    head = f"seamag calibration ({cal.method}, {cal.mode} mode){' — ' + label if label else ''}"
    lines.append(head)
    lines.append("-" * len(head))
    ref = cal.reference
    ref_words = {
        "igrf": f"IGRF-14 total field {ref.get('total', float('nan')):.{dec}f} {u}",
        "igrf-track": f"IGRF-14 along the track, mean {ref.get('total', float('nan')):.{dec}f} {u}",
        "constant": f"constant {ref.get('total', float('nan')):.{dec}f} {u}",
        "per-sample": f"per-sample, mean {ref.get('total', float('nan')):.{dec}f} {u}",
        "estimated": f"estimated {ref.get('total', float('nan')):.{dec}f} {u} (no reference given)",
        "vector": f"field vector NED {_fmt_vec(ref.get('field_ned'))} {u}",
        "vector-per-sample": f"field vector per sample, mean |F| {ref.get('total', float('nan')):.{dec}f} {u}",
        "vector-estimated": f"field vector estimated, NED {_fmt_vec(ref.get('field_ned'))} {u} "
        f"(|F| fixed at {ref.get('total', float('nan')):.{dec}f})",
    }.get(ref.get("kind"), str(ref))
    lines.append(f"samples            {m.get('n_samples')}")
    lines.append(f"reference          {ref_words}")
    lines.append(f"                   {'before':>12} {'after':>12}")
    lines.append(f"rmse |B|-F         {m['rmse_before']:12.{dec}f} {m['rmse_after']:12.{dec}f}  {u}")
    lines.append(f"max |B|-F          {m['max_abs_error_before']:12.{dec}f} {m['max_abs_error_after']:12.{dec}f}  {u}")
    red = 100.0 * (1.0 - m["rmse_after"] / m["rmse_before"]) if m["rmse_before"] > 0 else float("nan")
    lines.append(f"reduction          {red:11.1f} %")
    lines.append("offset h           " + "  ".join(f"{v:10.{dec}f}" for v in cal.offset) + f"  {u}")
    std = cal.offset_std
    if np.all(np.isfinite(std)):
        lines.append("  ± (1σ)           " + "  ".join(f"{v:10.{dec}f}" for v in std) + f"  {u}")
    else:
        lines.append(
            "  ± (1σ)           " + "  ".join(f"{v:10.{dec}f}" if np.isfinite(v) else "  undeterm." for v in std)
        )
    for i, row in enumerate(cal.matrix):
        lines.append(
            ("matrix W           " if i == 0 else "                   ") + "  ".join(f"{v:10.6f}" for v in row)
        )
    fit = cal.fit
    lines.append(
        f"fit                {fit.get('message', '')} ({fit.get('nit', 0)} iterations, "
        f"{fit.get('elapsed_s', 0.0) * 1e3:.0f} ms)"
    )
    ident = cal.identifiability
    if ident:
        lines.append(
            f"identifiability    rank {ident.get('rank')}/{ident.get('n_parameters')}, "
            f"condition number {ident.get('condition_number', float('nan')):.3g}"
        )
    for w in cal.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)


def _parse_pair(text: str, name: str) -> tuple[float, float]:
    from ..errors import UsageError

    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"{name}: expected two numbers 'PITCH,ROLL' in degrees, got {text!r}") from None
    return a, b


def _parse_triple(text: str, name: str):
    import numpy as np

    from ..errors import UsageError

    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        v = np.array([])
    if v.shape != (3,):
        raise UsageError(f"{name}: expected three numbers N,E,D, got {text!r}")
    return v


def _over_seeds(cal, n_seeds: int, kwargs: dict, run):
    """``cal`` with the histories of ``n_seeds`` runs (its seed and the next ones) for Fig. 10/11 over seeds."""
    from ..estimators._swarm import seed_histories

    first = int(kwargs["seed"])
    log.info(
        "%s: %d more seeds (%d … %d) for the convergence figures",
        cal.method,
        n_seeds - 1,
        first + 1,
        first + n_seeds - 1,
    )
    others = [run(**{**kwargs, "seed": first + k, "callback": None}) for k in range(1, n_seeds)]
    history = {**(cal.fit.get("history") or {}), "over_seeds": seed_histories([cal, *others])}
    return cal.with_updates(fit={**cal.fit, "history": history})


def _parse_tolerances(text: str, option: str = "--tolerances") -> dict:
    from ..errors import UsageError

    out = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, _, value = part.partition("=")
        try:
            out[key.strip()] = float(value)
        except ValueError:
            raise UsageError(
                f"{option}: {part!r} is not KEY=NUMBER (keys: scale, nonorthogonality_deg, offset)"
            ) from None
    return out


def _strict_problems(cal, survey_check) -> list[str]:
    """Why a calibration is not trustworthy under --strict (the library's one trust rule)."""
    from .._trust import trust_problems

    return trust_problems(cal, survey_check)


@cli.command()
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--reference", type=float, default=None, help="Reference total field (data units, e.g. nT).")
@click.option("--site", metavar="LAT,LON,DEPTH_M", default=None, help="Site for the IGRF-14 reference.")
@click.option("--date", metavar="YYYY-MM-DD", default=None, help="Date for the IGRF-14 reference.")
@click.option(
    "--method",
    default="lm",
    show_default=True,
    help="Estimator: lm, ellipsoid, ellipsoid-segmented, pso, ga, psoga, vector, or all.",
)
@click.option("--population", type=int, default=None, help="Population size (stochastic methods; paper: 100).")
@click.option("--iterations", type=int, default=None, help="Iterations (stochastic methods; paper: 200).")
@click.option("--polish", is_flag=True, help="Finish stochastic methods with the lm step.")
@click.option(
    "--variant",
    default=None,
    metavar="NAME",
    help="psoga's reading of the paper's §3.4: better-half (default), better-half-always, worse-half "
    "(seamag 0.1), catastrophe.",
)
@click.option(
    "--preset",
    type=click.Choice(["seamag", "paper"]),
    default=None,
    help="Constants the paper leaves unstated (pso, ga, psoga): seamag (tuned; default) or paper "
    "(a reconstruction of the text's literal operators).",
)
@click.option(
    "--bounds",
    default=None,
    metavar="scale=S,nonorthogonality_deg=A,offset=H",
    help="Search box of pso, ga, psoga from datasheet worst cases (offset in data units) around a sphere fit.",
)
@click.option(
    "--seeds",
    "n_seeds",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Run pso, ga, psoga with N seeds (--seed, +1, ...): the report draws Fig. 10/11 as median and IQR "
    "band; the calibration kept is the first seed's.",
)
@click.option(
    "--convergence-axis",
    type=click.Choice(["iterations", "evaluations"]),
    default="iterations",
    show_default=True,
    help="x axis of the report's Fig. 10/11 (evaluations: fair between methods whose iterations cost differently).",
)
@seed_option
@columns_option
@units_option
@click.option(
    "--fix-matrix",
    default=None,
    metavar="CAL.json|'[[..],[..],[..]]'",
    help="Keep the matrix from a calibration file or a 3×3 JSON list; estimate the offset only.",
)
@click.option(
    "--model",
    type=click.Choice(["full", "diagonal", "offset"]),
    default="full",
    show_default=True,
    help="Reduced models: per-axis scale only (diagonal), or offset only with W = I.",
)
@click.option("--prior", default=None, metavar="CAL.json", help="A previous calibration as a Gaussian prior (lm: MAP).")
@click.option(
    "--tolerances",
    default=None,
    metavar="scale=S,nonorthogonality_deg=A,offset=H",
    help="Datasheet-style 1σ tolerances as a prior (lm).",
)
@click.option(
    "--loss",
    type=click.Choice(["linear", "huber", "soft_l1"]),
    default="linear",
    show_default=True,
    help="Robust loss against spikes (lm).",
)
@click.option("--f-scale", type=float, default=None, help="Residual scale of the robust loss (data units).")
@click.option(
    "--cost",
    type=click.Choice(["geometric", "magnitude"]),
    default=None,
    help="lm's residual: geometric (default; unbiased for per-axis sensor noise) or magnitude (the paper's eq. 22).",
)
@click.option("--windows", default=None, metavar="FILE", help="Time windows to include/exclude (start,end[,action]).")
@click.option(
    "--field-ned",
    default=None,
    metavar="N,E,D",
    help="Reference field vector, data units (vector method, survey check).",
)
@click.option(
    "--igrf-track",
    is_flag=True,
    help="Reference: IGRF-14 per sample along the file's lat/lon/depth and time columns "
    "(time as timestamps, or seconds from --date).",
)
@click.option(
    "--survey-attitudes",
    default=None,
    metavar="PITCH,ROLL",
    help="Predict the uncertainty at survey attitudes (±pitch, ±roll, deg); used by --strict.",
)
@click.option(
    "--holdout",
    type=int,
    default=None,
    metavar="K",
    help="Also score the method on K contiguous time blocks, each fitted on the others "
    "(|B| error and, with attitude columns, the vector residual); recorded as metrics.holdout.",
)
@click.option(
    "--drop-missing",
    is_flag=True,
    help="Drop rows with empty/NaN values (they are listed) instead of stopping.",
)
@click.option("-o", "--output", type=click.Path(dir_okay=False), default=None, help="Write the calibration file here.")
@click.option("--report", "report_path", type=click.Path(dir_okay=False), default=None, help="Write an HTML report.")
@click.option(
    "--strict",
    is_flag=True,
    help="Exit 4 when the calibration cannot be trusted (undetermined parameters that matter, no convergence).",
)
@json_option
@overwrite_option
@click.pass_context
def calibrate(
    ctx,
    inputs,
    reference,
    site,
    date,
    igrf_track,
    method,
    population,
    iterations,
    polish,
    variant,
    preset,
    bounds,
    n_seeds,
    convergence_axis,
    seed,
    columns,
    units,
    fix_matrix,
    model,
    prior,
    tolerances,
    loss,
    cost,
    f_scale,
    windows,
    field_ned,
    survey_attitudes,
    holdout,
    drop_missing,
    output,
    report_path,
    strict,
    as_json,
    overwrite,
):
    """Estimate a correction from a calibration manoeuvre in INPUT (CSV/text with a header).

    Several INPUT files are calibrated jointly: one sensor matrix, one hard-iron offset per dive.

    Example: seamag calibrate dive3.csv --site -37.65,50.40,3000 --date 2019-01-01 -o dive3.cal.json
    """
    import warnings
    from functools import partial

    import numpy as np

    from .._calibrate import calibrate as run_calibration
    from ..errors import CalibrationFileError, InputDataError, NotTrustworthyError, UsageError
    from ..estimators import METHODS
    from ..io import plan_outputs, read_table

    methods = list(METHODS) if method == "all" else [method]
    if method == "all":
        methods = [m for m in METHODS if m != "vector"]
    elif method not in METHODS:
        raise UsageError(f"--method: unknown method {method!r}; choose one of {', '.join(METHODS)} or all")
    outputs = []
    if output is not None:
        outputs = [output] if len(methods) == 1 else [_method_path(output, m) for m in methods]
    matrix_file = fix_matrix if fix_matrix is not None and not fix_matrix.strip().startswith("[") else None
    plan_outputs(
        inputs=[*inputs, windows, prior, matrix_file],
        outputs=[*(outputs if len(inputs) == 1 else [output]), report_path],
        overwrite=overwrite,
    )
    if igrf_track:
        if reference is not None or site is not None:
            raise UsageError("--igrf-track takes the reference from the file: give no --reference or --site")
        if len(inputs) > 1:
            raise UsageError("--igrf-track works on one input at a time")
        ref_value, ref_info = None, {"kind": "igrf-track", "model": "IGRF-14", "units": "nT"}
    else:
        ref_value, ref_info = _reference_from_options(reference, site, date)
    field_vec = _parse_triple(field_ned, "--field-ned") if field_ned is not None else None
    attitudes = _parse_pair(survey_attitudes, "--survey-attitudes") if survey_attitudes else None
    if attitudes is not None and field_vec is None and ref_info.get("field_ned") is None:
        raise UsageError("--survey-attitudes needs the field vector: give --site/--date or --field-ned")

    surveys = [read_table(p, columns=columns, units=units, allow_missing=drop_missing) for p in inputs]
    for p, sv in zip(inputs, surveys):
        if sv.dropped_rows:
            log.warning(
                "%s: dropped %d rows with missing values (rows %s%s)",
                p,
                len(sv.dropped_rows),
                ", ".join(map(str, sv.dropped_rows[:10])),
                ", ..." if len(sv.dropped_rows) > 10 else "",
            )
        _check_time(p, sv)
    # One unit for every input (declared or from the column names); the reference follows it.
    units = _data_units(inputs, surveys)
    ref_value, ref_info = _reference_in_units(ref_value, ref_info, units, where=inputs[0])
    if field_vec is None and ref_info.get("field_ned") is not None:
        field_vec = np.array(ref_info["field_ned"])
    selections = [_select_windows(p, sv, windows) for p, sv in zip(inputs, surveys)]

    if len(inputs) > 1:
        return _calibrate_joint(inputs, surveys, selections, ref_value, units, output, overwrite, as_json, strict)

    survey, keep = surveys[0], selections[0]
    b = survey.b[keep]
    if igrf_track:
        ref_value = _track_reference(inputs[0], survey, date)[keep]
        ref_info.update(total=float(np.mean(ref_value)), units=survey.units, converted_from="nT")
    settings = {}
    if fix_matrix is not None:
        settings["fix_matrix"] = _parse_matrix(fix_matrix)
    if model != "full":
        settings["model"] = model
    if prior is not None:
        _check_prior_units(prior, survey, inputs[0])
        settings["prior"] = prior
    if tolerances is not None:
        settings["tolerances"] = _parse_tolerances(tolerances)
    if loss != "linear":
        settings["loss"] = loss
    if f_scale is not None:
        settings["f_scale"] = f_scale
    if cost is not None:
        settings["cost"] = cost
    stochastic = {"population": population, "iterations": iterations, "seed": seed, "polish": polish or None}
    stochastic["variant"], stochastic["preset"] = variant, preset
    stochastic["bounds"] = None if bounds is None else _parse_tolerances(bounds, "--bounds")
    if n_seeds > 1:
        stochastic["seed"] = 0 if seed is None else seed
    provenance = {
        "input": {
            "path": str(inputs[0]),
            "name": Path(inputs[0]).name,
            "sha256": survey.sha256,
            "rows": survey.n_rows_read,
            "samples_used": int(b.shape[0]),
            "dropped_rows": list(survey.dropped_rows),
            "columns": survey.columns,
            "windows": str(windows) if windows else None,
        },
        "command": "seamag " + " ".join(sys.argv[1:]) if sys.argv else "seamag calibrate",
    }
    results, holdout_text = [], []
    for name in methods:
        kwargs = dict(settings)
        accepted = _accepted_settings(METHODS[name])
        if n_seeds > 1 and "seed" not in accepted and len(methods) == 1:
            raise UsageError(f"--seeds: method {name!r} is not stochastic (pso, ga, psoga are)")
        for key, value in stochastic.items():
            if value is not None:
                if key in accepted:
                    kwargs[key] = value
                elif len(methods) == 1:
                    raise UsageError(f"--{key}: method {name!r} takes no {key}")
        if len(methods) > 1:
            kwargs = {k: v for k, v in kwargs.items() if k in accepted}
        if name == "vector":
            cal = _calibrate_vector(survey, keep, field_vec, ref_value, units, provenance, kwargs)
        else:
            total = kwargs.get("iterations", 200) if "iterations" in accepted else None
            with warnings.catch_warnings(), _progress(ctx, name, units=units, total=total) as callback:
                warnings.simplefilter("ignore")  # the same cautions are in cal.warnings, printed below
                if callback is not None and "callback" in accepted:
                    kwargs["callback"] = callback
                try:
                    cal = run_calibration(
                        b,
                        reference=ref_value,
                        method=name,
                        units=units,
                        provenance=provenance,
                        field_ned=field_vec,
                        attitude=None if survey.attitude is None else survey.attitude[keep],
                        **kwargs,
                    )
                except InputDataError as exc:  # name the file: the library only knows the arrays
                    if isinstance(exc, CalibrationFileError):
                        raise
                    raise type(exc)(f"{inputs[0]}: {exc}") from None
                if n_seeds > 1 and "seed" in accepted:
                    again = partial(
                        run_calibration,
                        b,
                        reference=ref_value,
                        method=name,
                        units=units,
                        provenance=provenance,
                        field_ned=field_vec,
                        attitude=None if survey.attitude is None else survey.attitude[keep],
                    )
                    cal = _over_seeds(cal, n_seeds, kwargs, again)
        if ref_info["kind"] != "estimated":
            cal = cal.with_updates(reference={**cal.reference, **ref_info})
        if attitudes is not None:
            from .._uncertainty import attitude_uncertainty

            check = attitude_uncertainty(cal, field_vec, pitch_deg=attitudes[0], roll_deg=attitudes[1])
            cal = cal.with_updates(uncertainty={**cal.uncertainty, "survey_attitudes": check})
        if holdout is not None:
            cal, text = _with_holdout(cal, name, b, ref_value, kwargs, survey, keep, field_vec, units, holdout)
            holdout_text.append(text if len(methods) == 1 else f"{name}: {text}")
        results.append(cal)

    problems = []
    if strict:
        for cal in results:
            for problem in _strict_problems(cal, cal.uncertainty.get("survey_attitudes")):
                problems.append(f"{cal.method}: {problem}" if len(results) > 1 else problem)
    from .._trust import refusal

    # Refused estimates (outside the physical region) are never written; alone, they fail the command.
    refused = [f"{cal.method}: " + "; ".join(refusal(cal)) for cal in results if refusal(cal)]
    if problems and outputs:
        # A calibration that failed --strict is not written: scripts must not pick it up.
        log.warning("calibration file(s) not written: not trustworthy under --strict")
        outputs = []
    for cal, path in zip(results, outputs):
        if refusal(cal):
            log.warning("%s not written: the %s estimate is outside the physical region", path, cal.method)
            continue
        cal.save(path, overwrite=overwrite)
        log.info("wrote %s", path)
    if refused and len(refused) == len(results) and not problems:
        problems = refused  # nothing usable came out: the command fails
    # Refused estimates are listed, never applied: the report and Table 1 show the others.
    applicable = [cal for cal in results if not refusal(cal)]
    if report_path and not applicable:
        log.warning("%s not written: every estimate was refused", report_path)
        report_path = None
    if report_path:
        from ..report import write_report

        write_report(
            report_path,
            b_raw=b,
            calibrations=applicable,
            reference=ref_value if ref_value is not None else results[0].reference.get("total"),
            t_s=None if survey.t_s is None else survey.t_s[keep],
            attitude=None if survey.attitude is None else survey.attitude[keep],
            input_name=Path(inputs[0]).name,
            overwrite=overwrite,
            convergence_axis=convergence_axis,
        )
        log.info("wrote %s", report_path)
    t_s = None if survey.t_s is None else survey.t_s[keep]
    table_ref = ref_value if ref_value is not None else results[0].reference.get("total")
    if as_json:
        if len(results) == 1:
            _echo_json(_summary(results[0]))
        else:
            table1 = _table1(b, applicable, table_ref, t_s) if applicable else []
            _echo_json({"results": [_summary(c) for c in results], "table1": table1})
    else:
        if len(results) == 1:
            click.echo(_format_summary(results[0], Path(inputs[0]).name))
        else:
            click.echo(_format_comparison(results, Path(inputs[0]).name))
            click.echo("")
            if applicable:
                click.echo(
                    _format_table1(
                        _table1(b, applicable, table_ref, t_s), results[0].units, max(1, _decimals(results[0]) - 1)
                    )
                )
            else:
                click.echo("(no Table 1: every estimate was refused)")
        for text in holdout_text:
            click.echo(text)
        if output is None:
            click.echo("(no calibration file written: add -o CAL.json to keep it)")
        elif problems:
            click.echo("(no calibration file written: not trustworthy under --strict)")
    if problems:
        why = "not trustworthy under --strict" if strict else "refused (outside the physical region)"
        raise NotTrustworthyError(f"{inputs[0]}: calibration {why}: " + "; ".join(problems))


def _track_reference(path, survey, date):
    """IGRF-14 total field per sample from the file's position and time columns, in ``survey.units``."""
    import numpy as np

    from .._igrf import igrf_track, parse_date
    from .._units import nt_per_unit
    from ..errors import UsageError

    nt_per_unit(survey.units, what=f"{path}: the IGRF-14 reference (--igrf-track)")  # refuse counts, V early
    if survey.position is None:
        raise UsageError(f"{path}: --igrf-track needs lat, lon and depth columns (see --columns)")
    if survey.time is not None:
        times = survey.time
    elif survey.t_s is not None and date is not None:
        start = np.datetime64(parse_date(date).isoformat(), "ns")
        times = start + (np.asarray(survey.t_s) * 1e9).astype("timedelta64[ns]")
    else:
        raise UsageError(f"{path}: --igrf-track needs absolute timestamps, or --date for a time column in seconds")
    lat, lon, depth = survey.position.T
    total_nt = np.asarray(igrf_track(lat, lon, depth, times).total, dtype=float)
    return total_nt / nt_per_unit(survey.units)


def _check_prior_units(prior, survey, path) -> None:
    """A ``--prior`` calibration must be in the data's unit (its offset and sigmas are in it)."""
    from .._calibration import load_calibration
    from .._units import check_same_units, declared_by

    check_same_units(
        load_calibration(prior).units,
        survey.units,
        calibration=f"--prior {prior}",
        data=str(path),
        declared_by=declared_by(survey),
    )


def _data_units(inputs, surveys) -> str:
    """The readings' unit, the same for every input (declared, or from the column names)."""
    from .._units import same_unit
    from ..errors import UsageError

    first = surveys[0]
    for p, sv in zip(inputs[1:], surveys[1:]):
        if not same_unit(sv.units, first.units):
            raise UsageError(
                f"{inputs[0]} is in {first.units} but {p} is in {sv.units} (--units, else the column names' "
                "unit, else nT); calibrate files in one unit together"
            )
    return first.units


def _reference_in_units(ref_value, ref_info, units, where):
    """The reference value and record converted to the data's unit (IGRF: nT → ``units``)."""
    from .._units import reference_in_units
    from ..errors import UsageError

    try:
        value, info = reference_in_units(ref_value, ref_info, units)
    except UsageError as exc:  # name the file whose unit (option or column names) it is
        raise UsageError(f"{where}: {exc}") from None
    return (float(value) if value is not None else None), info


def _method_path(output: str, method: str) -> str:
    p = Path(output)
    return str(p.with_name(f"{p.stem}.{method}{p.suffix or '.json'}"))


def _accepted_settings(cls) -> set[str]:
    import inspect

    return set(inspect.signature(cls.__init__).parameters) - {"self"}


def _check_time(path, survey) -> None:
    """Warn about time that goes backwards, repeats or has gaps (calibrating needs none of it).

    The samples are kept as recorded: the calibration uses the readings, not their order.
    Time windows and the Table-1 sample do need increasing time (see ``_select_windows``).
    """
    import numpy as np

    t = survey.t_s
    if t is None or t.size < 2:
        return
    dt = np.diff(t)
    rows = survey.row_numbers
    for mask, words in ((dt < 0, "goes backwards"), (dt == 0, "repeats")):
        hits = np.flatnonzero(mask)
        if hits.size:
            log.warning(
                "%s: time %s at %d row(s) (first row %d); the samples are kept as recorded",
                path, words, hits.size, rows[hits[0] + 1],
            )  # fmt: skip
    step = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    gaps = np.flatnonzero(dt > 10 * step) if step > 0 else np.array([], int)
    if gaps.size:
        worst = gaps[np.argmax(dt[gaps])]
        log.warning(
            "%s: %d gap(s) in time longer than 10 × the median step of %.3g s (longest %.3g s, before row %d); "
            "kept: the calibration does not need continuous data",
            path, gaps.size, step, dt[worst], rows[worst + 1],
        )  # fmt: skip


def _select_windows(path, survey, windows):
    import numpy as np

    from ..errors import InputDataError, UsageError
    from ..io._windows import read_windows, window_mask

    n = survey.b.shape[0]
    if windows is None:
        return np.ones(n, bool)
    if survey.t_s is None:
        raise UsageError(f"--windows: {path} has no time column to match windows against (see --columns t=COL)")
    back = np.flatnonzero(np.diff(survey.t_s) < 0)
    if back.size:
        raise InputDataError(
            f"{path}: row {survey.row_numbers[back[0] + 1]}: time goes backwards, so time windows would match "
            f"several parts of the record; fix or sort the time column, or leave --windows out"
        )
    keep = window_mask(survey.t_s, read_windows(windows))
    if keep.sum() == 0:
        raise InputDataError(f"{path}: the windows in {windows} leave no samples")
    log.info("%s: %d of %d samples inside the windows", path, int(keep.sum()), n)
    return keep


class _NoProgress:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _progress(ctx, label, *, units="nT", total=None):
    """Progress on stderr for long runs (rich, only on a terminal and without -q)."""
    try:
        from ._progress import progress
    except ImportError:
        return _NoProgress()
    return progress(ctx, label, units=units, total=total)


def _with_holdout(cal, name, b, ref_value, kwargs, survey, keep, field_vec, units, blocks):
    """``--holdout K``: seamag.holdout_check for this method, recorded in ``cal.metrics["holdout"]``."""
    from .._holdout import holdout_check
    from ..errors import InputDataError, UsageError

    if blocks < 2:
        raise UsageError(f"--holdout: need at least 2 time blocks, got {blocks}")
    settings = {k: v for k, v in kwargs.items() if k != "callback"}
    if name == "vector":  # the settings _calibrate_vector passes on
        settings = {k: v for k, v in settings.items() if k in ("fix_matrix", "loss", "f_scale")}
        settings["estimate_field"] = field_vec is None
    attitude = None if survey.attitude is None else survey.attitude[keep]
    try:
        res = holdout_check(
            b, ref_value, method=name, blocks=blocks, attitude=attitude, field_ned=field_vec, units=units, **settings
        )
    except UsageError as exc:
        raise UsageError(f"--holdout: {exc}") from None
    except InputDataError as exc:
        raise type(exc)(f"{survey.path}: {exc}") from None
    return cal.with_updates(metrics={**cal.metrics, "holdout": res.to_dict()}), res.describe(_decimals(cal))


def _summary(cal) -> dict:
    """``cal.summary()`` with the held-out scores (``--holdout``) as a top-level ``holdout`` object."""
    out = cal.summary()
    if "holdout" in out.get("metrics", {}):
        out["holdout"] = out["metrics"].pop("holdout")
    return out


def _calibrate_vector(survey, keep, field_vec, ref_value, units, provenance, kwargs):
    from ..errors import UsageError

    if survey.attitude is None:
        raise UsageError(f"{survey.path}: --method vector needs roll, pitch and heading columns (see --columns)")
    from ..estimators._vector import calibrate_vector

    settings = {k: v for k, v in kwargs.items() if k in ("fix_matrix", "loss", "f_scale")}
    return calibrate_vector(
        survey.b[keep],
        survey.attitude[keep],
        field_ned=field_vec,
        estimate_field=field_vec is None,
        reference=ref_value if field_vec is None else None,
        units=units,
        provenance=provenance,
        **settings,
    )


def _calibrate_joint(inputs, surveys, selections, ref_value, units, output, overwrite, as_json, strict):
    import json as _json

    from .._dives import calibrate_dives
    from ..errors import NotTrustworthyError, UsageError
    from ..io import atomic_write

    if ref_value is None:
        raise UsageError("several inputs are calibrated jointly and need --reference or --site/--date")
    names = [Path(p).name for p in inputs]
    joint = calibrate_dives([(sv.b[k], ref_value) for sv, k in zip(surveys, selections)], names=names, units=units)
    doc = joint.summary()
    if output is not None:
        with atomic_write(output, overwrite=overwrite) as fh:
            fh.write(_json.dumps(doc, indent=2, allow_nan=False) + "\n")
    if as_json:
        _echo_json(doc)
    else:
        lines = [f"joint calibration of {len(inputs)} dives (shared sensor matrix, one offset per dive)"]
        lines.append(f"{'dive':<28}{'rmse before':>12}{'rmse after':>12}{'  offset h (' + units + ')':>40}")
        for n, c in zip(names, joint.calibrations):
            d = _decimals(c) if c.reference.get("total") else 2  # 2 in nT, 5 in µT, 7 in gauss
            off = "  ".join(f"{v:10.{d}f}" for v in c.offset)
            lines.append(f"{n:<28}{c.rmse_before:12.{d}f}{c.rmse_after:12.{d}f}  {off}")
        for i, row in enumerate(joint.matrix):
            lines.append(("matrix W   " if i == 0 else "           ") + "  ".join(f"{v:10.6f}" for v in row))
        lines.append("consistency: " + joint.consistency["verdict"])
        click.echo("\n".join(lines))
    if strict and joint.consistency["p_value"] < 0.01:
        raise NotTrustworthyError(f"{inputs[0]}...: {joint.consistency['verdict']}")


def _table1(b, results, reference, t_s, interval_s: float = 10.0):
    """Table-1 style sample (the report's rule: every ``interval_s`` s of record time)."""
    from ..report._analysis import prepare, table1_sample

    view = prepare(b, results, reference, t_s=t_s)
    return table1_sample(view, interval_s)[0]


def _format_table1(rows, units: str, decimals: int = 1) -> str:
    methods = [k[len("abs_error_") :] for k in rows[0] if k.startswith("abs_error_") and k != "abs_error_before"]
    widths = [max(14, len(m) + 2) for m in methods]
    d = decimals
    head = f"{'pos':>4}{'t [s]':>9}{'total before':>14}{'|err| before':>14}" + "".join(
        f"{m:>{w}}" for m, w in zip(methods, widths)
    )
    lines = [f"Table-1 style sample (|error| in {units})", head]
    for r in rows:
        t = "" if r["t_s"] is None else f"{r['t_s']:.0f}"
        lines.append(
            f"{r['position']:>4}{t:>9}{r['total_before']:14.{d}f}{r['abs_error_before']:14.{d}f}"
            + "".join(f"{r['abs_error_' + m]:{w}.{d}f}" for m, w in zip(methods, widths))
        )
    return "\n".join(lines)


def _status_word(cal) -> str:
    """The fit's state (``docs/methods.md``, "Status vocabulary"), with the start of the reason."""
    state = cal.fit.get("state") or ("converged" if cal.fit.get("status", 1) > 0 else "failed")
    if state == "converged":
        return "ok"
    if state == "budget-spent":
        return "budget spent"
    reason = "; ".join(cal.fit.get("refused") or []) if state == "refused" else str(cal.fit.get("message", ""))
    return f"{state}: {reason[:56]}"


def _format_comparison(results, label: str) -> str:
    u = results[0].units
    d = _decimals(results[0])
    lines = [f"method comparison — {label} (rmse of |B| − F, {u})"]
    lines.append(
        f"{'method':<22}{'rmse before':>12}{'rmse after':>12}{'reduction':>11}{'max |err| after':>17}"
        f"{'time [s]':>10}  status"
    )
    for c in results:
        m = c.metrics
        red = 100 * (1 - m["rmse_after"] / m["rmse_before"]) if m["rmse_before"] > 0 else float("nan")
        lines.append(
            f"{c.method:<22}{m['rmse_before']:12.{d}f}{m['rmse_after']:12.{d}f}{red:10.1f}%"
            f"{m['max_abs_error_after']:17.{d}f}{c.fit.get('elapsed_s', 0.0):10.2f}  "
            f"{_status_word(c)}"
        )
    return "\n".join(lines)


@cli.command()
@click.argument("calibration", type=click.Path(dir_okay=False))
@click.argument("input", type=click.Path(dir_okay=False))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="Corrected CSV to write.")
@columns_option
@click.option(
    "--drop-missing", is_flag=True, help="Keep rows with missing values, leaving their corrected cells empty."
)
@units_option
@overwrite_option
def apply(calibration, input, output, columns, drop_missing, units, overwrite):
    """Apply CALIBRATION (JSON) to INPUT; write every input column plus x_cal, y_cal, z_cal, f_cal.

    Streams the file in chunks, so its size is not limited by memory. INPUT's unit (--units,
    else its column names, else nT) must be the calibration's: another unit is refused (exit 3).
    """
    import numpy as np

    from .._calibration import load_calibration
    from .._units import check_data_units
    from ..io import append_columns, plan_outputs

    plan_outputs(inputs=[calibration, input], outputs=[output], overwrite=overwrite)
    cal = load_calibration(calibration)

    checked = []

    def compute(chunk):
        if not checked:  # the first chunk: before anything is written
            check_data_units(
                cal.units, chunk, reference_total=cal.reference.get("total"), calibration=calibration, data=input
            )
            checked.append(True)
        corrected = cal.apply(chunk.b)
        return {
            "x_cal": corrected[:, 0],
            "y_cal": corrected[:, 1],
            "z_cal": corrected[:, 2],
            "f_cal": np.linalg.norm(corrected, axis=1),
        }

    append_columns(
        input, output, compute, columns=columns, units=units, overwrite=overwrite, allow_missing=drop_missing
    )
    log.info("wrote %s", output)


@cli.command()
@click.option("--lat", type=float, required=True, help="Geodetic latitude, degrees north.")
@click.option("--lon", type=float, required=True, help="Longitude, degrees east.")
@click.option(
    "--depth",
    type=float,
    default=0.0,
    show_default=True,
    help="Depth below sea level, m (negative: altitude).",
)
@click.option("--date", required=True, metavar="YYYY-MM-DD", help="Date (UTC).")
@click.option(
    "--units",
    default="nT",
    show_default=True,
    metavar="UNIT",
    help="Unit of the field values: nT, uT (µT), mT, T, gauss (G), mG.",
)
@json_option
def igrf(lat, lon, depth, date, units, as_json):
    """IGRF-14 field at a site: north, east, down, total (nT or --units), inclination, declination (deg)."""
    import math

    from .._igrf import igrf_field, parse_date
    from .._units import FIELD_UNITS, canonical_unit, from_nt, nt_per_unit
    from ..errors import UsageError

    unit = canonical_unit(units)
    if unit not in FIELD_UNITS:
        raise UsageError(f"--units {units}: not a magnetic-field unit; use one of {', '.join(FIELD_UNITS)}")
    fv = igrf_field(lat, lon, depth, parse_date(date))
    d = fv.to_dict()
    for key in ("north", "east", "down", "horizontal", "total"):
        if key in d:
            d[key] = from_nt(d[key], unit, what="--units: the IGRF-14 field")
    d["units"] = unit
    if as_json:
        _echo_json(d)
        return
    click.echo(f"IGRF-14 at {lat:.4f}°, {lon:.4f}°, depth {depth:.0f} m, {parse_date(date).isoformat()}")
    dec = max(0, 1 + round(math.log10(nt_per_unit(unit))))  # 0.1 nT: 1 decimal in nT, 4 in µT, 6 in gauss
    for key, shown in (
        ("north", unit),
        ("east", unit),
        ("down", unit),
        ("horizontal", unit),
        ("total", unit),
        ("inclination", "deg"),
        ("declination", "deg"),
    ):
        if key in d:
            click.echo(f"  {key:<12} {d[key]:12.{dec if shown == unit else 3}f} {shown}")


@cli.command()
@click.argument("scenario", type=click.Choice(["paper-spin", "tumble", "survey", "level-spin", "tilted-spin"]))
@click.option("-o", "--output", type=click.Path(dir_okay=False), required=True, help="CSV to write.")
@seed_option
@click.option("--duration", type=float, default=None, help="Record length, s (default per scenario).")
@click.option("--rate", type=float, default=10.0, show_default=True, help="Sample rate, Hz.")
@click.option(
    "--truth",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the truth (W, h, R, field) as JSON.",
)
@click.option(
    "--frames",
    "frames_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Also write the record as an MCU frame stream (ADS1256 codes; docs/acquisition.md).",
)
@click.option(
    "--corrupt",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="With --frames: fraction of frames to damage (flipped, dropped or inserted bytes).",
)
@overwrite_option
def simulate(scenario, output, seed, duration, rate, truth, frames_path, corrupt, overwrite):
    """Simulate a calibration manoeuvre with known truth (paper-spin, tumble, survey, level-spin, tilted-spin)."""
    from .._simulate import simulate as run_simulation
    from ..errors import UsageError
    from ..io import atomic_write, plan_outputs, write_table

    plan_outputs(inputs=[], outputs=[output, truth, frames_path], overwrite=overwrite)
    if frames_path is None and corrupt:
        raise UsageError("--corrupt goes with --frames FILE")
    sim = run_simulation(scenario, seed=0 if seed is None else seed, duration_s=duration, rate_hz=rate)
    write_table(output, sim.columns, overwrite=overwrite)
    if truth is not None:
        with atomic_write(truth, overwrite=overwrite) as fh:
            fh.write(json.dumps(sim.truth, indent=2) + "\n")
    if frames_path is not None:
        from ..acquisition import write_frames_for_simulation

        info = write_frames_for_simulation(frames_path, sim.columns, corrupt=corrupt, seed=seed, overwrite=overwrite)
        log.info("wrote %s (%d frames, %d damaged)", frames_path, info["frames"], info["corrupted"])
    log.info("wrote %s (%d samples)", output, sim.b_raw.shape[0])


@cli.command()
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default="seamag-demo",
    show_default=True,
    help="Folder for the demo's files.",
)
@seed_option
@overwrite_option
def demo(out_dir, seed, overwrite):
    """Simulate the paper's dive, calibrate it, check it on a survey, and write the files to --out."""
    from .._demo import run_demo

    click.echo(run_demo(Path(out_dir), seed=0 if seed is None else seed, overwrite=overwrite))
