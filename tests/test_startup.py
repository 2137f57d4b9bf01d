"""Start-up: ``import seamag`` and ``seamag --help`` pull in no heavy module (issue 22).

Each check runs a fresh interpreter under ``python -X importtime`` and reads the modules it
imported from stderr: ``import seamag`` loads neither numpy, scipy, matplotlib nor pyarrow,
nor any CLI module; ``seamag --help`` lists every command with its one-line help without
importing a command's module (nor numpy); ``seamag COMMAND --help`` imports that command's
module alone. The timing against ``python -c pass`` is a benchmark, not a test
(docs/benchmarks.md, "Start-up").
"""

from __future__ import annotations

import os
import subprocess
import sys

import click
import pytest
from click.testing import CliRunner

from seamag.cli import COMMANDS, cli

HEAVY = ("numpy", "scipy", "matplotlib", "pyarrow", "h5py", "dask")
#: The CLI modules that are not a command: the group, the shared options, the entry points.
NOT_COMMANDS = {"seamag.cli", "seamag.cli._app", "seamag.cli._options", "seamag.cli.__main__"}
NOT_COMMANDS |= {"seamag.cli._grouped_settings", "seamag.cli._types"}  # the shared options' parts


#: ``python -m seamag ARGS...`` that also lists ``sys.modules`` on stderr at exit: -X importtime
#: does not see a module that :func:`importlib.import_module` loads (the lazy group's way).
AS_SEAMAG = (
    "import atexit, runpy, sys; "
    "atexit.register(lambda: print('seamag-modules:', *sorted(sys.modules), file=sys.stderr)); "
    "sys.argv = ['seamag', *sys.argv[1:]]; "
    "runpy.run_module('seamag', run_name='__main__', alter_sys=True)"
)


def imported(*args: str) -> tuple[set[str], subprocess.CompletedProcess]:
    """The modules a fresh ``python -X importtime ARGS...`` imported, and the finished process."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", *args], capture_output=True, text=True, timeout=120, check=False
    )
    names = set()
    for line in proc.stderr.splitlines():
        if line.startswith("import time:") and line.count("|") == 2:
            name = line.rsplit("|", 1)[1].strip()
            if name != "package":  # the header line
                names.add(name)
        elif line.startswith("seamag-modules:"):
            names.update(line.split()[1:])
    return names, proc


def heavy_in(modules: set[str]) -> set[str]:
    """The modules of ``modules`` that belong to a :data:`HEAVY` package."""
    return {m for m in modules if m.split(".")[0] in HEAVY}


def command_modules(modules: set[str]) -> set[str]:
    """The CLI command modules among ``modules``."""
    return {m for m in modules if m.startswith("seamag.cli") and m not in NOT_COMMANDS}


def test_parser_reads_importtime():
    """The parser sees what a script imports (else the checks below could not fail)."""
    modules, proc = imported("-c", "import json, numpy")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {"json", "numpy"} <= modules
    assert "numpy" in heavy_in(modules)


def test_import_seamag_is_light():
    modules, proc = imported("-c", "import seamag")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "seamag" in modules
    assert heavy_in(modules) == set(), sorted(heavy_in(modules))
    assert {m for m in modules if m.startswith("seamag.cli")} == set()
    assert "click" not in modules


def test_help_imports_no_command_nor_numpy():
    modules, proc = imported("-m", "seamag", "--help")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "seamag.cli._app" in modules
    again, _ = imported("-c", AS_SEAMAG, "--help")  # the same run, every module seen
    assert "seamag.cli._app" in again and heavy_in(again) == set() and command_modules(again) == set()
    assert heavy_in(modules) == set(), sorted(heavy_in(modules))
    assert command_modules(modules) == set(), sorted(command_modules(modules))
    listed = proc.stdout.split("Commands:", 1)[1].split()
    assert [name for name in COMMANDS if name not in listed] == []


@pytest.mark.parametrize("name", ["igrf", "apply"])
def test_command_help_imports_that_command_only(name):
    modules, proc = imported("-c", AS_SEAMAG, name, "--help")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"Usage: seamag {name}" in proc.stdout
    assert command_modules(modules) == {f"seamag.cli.{COMMANDS[name][0]}"}


def test_commands_table_agrees_with_the_commands():
    """Every entry names its module's command, with the help its docstring gives; every command is listed."""
    commands = cli.all_commands()
    assert sorted(commands) == sorted(COMMANDS)
    for name, (module, short) in COMMANDS.items():
        command = commands[name]
        assert command.name == name
        assert command.callback.__module__ == f"seamag.cli.{module}"
        assert command.get_short_help_str(10**6) == short, name


def test_lazy_help_matches_click_default():
    """``seamag --help`` from the table reads as click's own listing of the loaded commands."""
    lazy = CliRunner().invoke(cli, ["--help"], terminal_width=100)
    plain = click.Group(name=cli.name, commands=cli.all_commands(), params=cli.params, help=cli.help)
    plain.context_settings = cli.context_settings
    expected = CliRunner().invoke(plain, ["--help"], terminal_width=100)
    assert lazy.exit_code == 0 and expected.exit_code == 0
    assert lazy.output.split("Commands:")[1] == expected.output.split("Commands:")[1]


def test_unknown_command_is_a_usage_error():
    result = CliRunner().invoke(cli, ["calibrat"])
    assert result.exit_code == 2
    assert "No such command 'calibrat'" in result.output


def test_commands_mapping_loads_on_demand():
    assert cli.commands["igrf"].name == "igrf"
    with pytest.raises(KeyError):
        cli.commands["nope"]
    assert cli.get_command(click.Context(cli), "nope") is None


#: Runs every command's ``--help`` and an option error of each kind in one interpreter, then
#: prints the modules it holds: a command's declaration must not import its body, numpy or the library.
EVERY_HELP = r"""
import contextlib, io, sys
from seamag.cli import COMMANDS, main
codes = {}
for name in COMMANDS:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        codes[name] = main([name, "--help"])
    assert f"Usage: seamag {name}" in out.getvalue(), (name, out.getvalue()[:200])
errors = (["calibrate", "--holdout", "1", "x.csv"], ["apply", "cal.json"], ["simulate", "nope", "-o", "x.csv"],
          ["export", "cal.json", "--to", "nope"], ["batch", "--workers", "zero", "x.csv"])
with contextlib.redirect_stderr(io.StringIO()) as err:
    usage = [main(args) for args in errors]
print("codes:", *sorted(set(codes.values())))
print("usage:", *usage)
print("errors:", err.getvalue().count("seamag: error"))
print("modules:", *sorted(sys.modules))
"""


def test_every_command_help_and_option_error_import_no_library():
    """``seamag COMMAND --help`` and a usage error are answered by click and the declarations alone (issue 22)."""
    proc = subprocess.run([sys.executable, "-c", EVERY_HELP], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = dict(line.split(":", 1) for line in proc.stdout.splitlines() if ":" in line)
    assert lines["codes"].split() == ["0"]
    assert lines["usage"].split() == ["2"] * 5 and lines["errors"].strip() == "5", proc.stdout
    modules = set(lines["modules"].split())
    assert heavy_in(modules) == set(), sorted(heavy_in(modules))
    assert {m for m in modules if m.endswith("_body")} == set()
    assert {f"seamag.cli.{module}" for module, _ in COMMANDS.values()} <= modules
    library = {m for m in modules if m.startswith("seamag") and not m.startswith("seamag.cli")}
    assert library <= {
        "seamag",
        "seamag._version",
        "seamag._lazy",
        "seamag.errors",
        "seamag._startup",
        "seamag._declared",
    }, library


def test_declared_names_are_the_libraries():
    """The declarations' choices and defaults are the library's own objects (one definition, seamag._declared)."""
    from seamag.compensation import DEFAULT_BAND_HZ
    from seamag.export import TARGETS
    from seamag.io.logs import LOG_FORMATS
    from support.internals import SCENARIOS, declared

    assert SCENARIOS is declared.SCENARIOS and TARGETS is declared.TARGETS
    assert DEFAULT_BAND_HZ is declared.DEFAULT_BAND_HZ and LOG_FORMATS is declared.LOG_FORMATS


def test_the_command_line_pins_blas_to_one_thread_unless_told(tmp_path):
    """``python -m seamag`` sets OPENBLAS_NUM_THREADS=1 before numpy loads, and keeps a number the user set."""
    script = (
        "import os, runpy, sys; sys.argv = ['seamag', '--version']; "
        "import atexit; atexit.register(lambda: print('blas:', os.environ.get('OPENBLAS_NUM_THREADS'), "
        "os.environ.get('OMP_NUM_THREADS'), file=sys.stderr)); "
        "runpy.run_module('seamag', run_name='__main__', alter_sys=True)"
    )
    blas = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    env = {k: v for k, v in os.environ.items() if k not in blas}
    plain = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=60)
    told = subprocess.run([sys.executable, "-c", script], env={**env, "OMP_NUM_THREADS": "3"}, capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert plain.returncode == 0 and told.returncode == 0, plain.stderr[-500:] + told.stderr[-500:]
    assert "blas: 1 None" in plain.stderr
    assert "blas: None 3" in told.stderr


#: Calibrate and apply a CSV long enough for the pyarrow reader and writer, then list the modules.
LONG_CSV = r"""
import sys
from seamag.cli import main
csv, cal, out = sys.argv[1:4]
assert main(["simulate", "tumble", "--seed", "1", "--duration", "1200", "--rate", "10", "-o", csv, "-q"]) == 0
assert main(["calibrate", csv, "--reference", "38000", "-o", cal, "-q"]) == 0
assert main(["apply", cal, csv, "-o", out, "-q"]) == 0
print("modules:", *sorted(sys.modules))
"""


def test_reading_and_writing_through_pyarrow_do_not_import_pandas(tmp_path):
    """pyarrow's numpy conversions would import pandas (0.8 s) where it is installed: seamag goes by the buffers."""
    pytest.importorskip("pyarrow")
    pytest.importorskip("pandas")  # without pandas there is nothing to avoid
    paths = [str(tmp_path / name) for name in ("t.csv", "cal.json", "out.csv")]
    proc = subprocess.run(
        [sys.executable, "-c", LONG_CSV, *paths], capture_output=True, text=True, timeout=300, check=False
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    modules = set(proc.stdout.split("modules:", 1)[1].split())
    assert "pyarrow" in modules  # the pyarrow paths ran (12 000 rows: above their thresholds)
    assert "pandas" not in modules
