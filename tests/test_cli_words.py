"""What the command line says on stderr (QA task K, F8/F11/F17): one line each, no Python internals.

The library raises Python warnings for Python callers; the CLI turns each into one ``seamag: ...``
log line (``-q`` silences them), and none at all where the command's card already printed it. An
error's message is worded (settings as flags) from the command that ran, whatever the state of the
other commands' modules. Real recordings from tests/data and seeded synthetic records.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import numpy as np
import pytest

from seamag.cli import COMMANDS, flag_names, main

DATA = Path(__file__).parent / "data"
PX4 = DATA / "pyulog_sample_flight" / "sample_mag_att.ulg"


def seamag(folder: Path, *args: str) -> subprocess.CompletedProcess:
    """``seamag ARGS...`` in a process of its own (Python's own warning display, not pytest's).

    The warm ``seamag`` in ``folder`` (tests/support/warm.py): a process forked from one that has
    imported seamag, as a fresh interpreter has it; where importing seamag warns, it starts a
    fresh interpreter instead, so an import's warning is never hidden from these tests.
    """
    return subprocess.run([str(folder / "seamag"), *args], capture_output=True, text=True, timeout=120)


def python_warning_lines(stderr: str) -> list[str]:
    """Lines of Python's warning display: ``/path/file.py:123: SomeWarning: ...`` and its source line."""
    return [line for line in stderr.splitlines() if ".py:" in line or "Warning:" in line or line.startswith("  ")]


def test_a_vector_fit_prints_no_python_warning_even_quiet(tmp_path, warm_seamag):
    # the PX4 flight turns 28° of heading: a vector fit is weakly determined and refused (exit 4)
    res = seamag(warm_seamag, "-q", "calibrate", str(PX4), "--site", "47.4,8.5,-400", "--date", "2016-12-01",
                 "--method", "vector", "-o", str(tmp_path / "v.cal.json"))  # fmt: skip
    assert res.returncode == 4, res.stderr
    assert python_warning_lines(res.stderr) == [], res.stderr
    assert [line for line in res.stderr.splitlines() if line] == [res.stderr.strip()]  # -q: the error line alone
    assert res.stderr.startswith("seamag: error: ")


def test_compasses_says_each_warning_once_as_a_log_line(warm_seamag):
    res = seamag(warm_seamag, "compasses", str(PX4), "--reference", "47943")
    assert res.returncode == 0, res.stderr
    assert python_warning_lines(res.stderr) == [], res.stderr
    weak = [line for line in res.stderr.splitlines() if "weakly determined" in line]
    assert weak and all(line.startswith("seamag: ") for line in weak)
    assert len(weak) == len(set(weak))  # said once per run
    quiet = seamag(warm_seamag, "-q", "compasses", str(PX4), "--reference", "47943")
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr  # -q: only errors


def test_a_warning_the_card_prints_is_not_repeated_on_stderr(capsys, tmp_path):
    spin = tmp_path / "spin.csv"
    assert main(["simulate", "paper-spin", "-o", str(spin), "--duration", "300", "--seed", "2"]) == 0
    capsys.readouterr()
    code = main(["calibrate", str(spin), "--site", "-37.65,50.40,3000", "--date", "2019-01-01"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "weakly determined" in out  # the card says it
    assert "weakly determined" not in err, err  # so stderr does not


def test_the_warning_is_still_a_python_warning_for_python_callers():
    import seamag
    from seamag.errors import IdentifiabilityWarning

    rng = np.random.default_rng(4)
    psi = np.linspace(0, 4 * np.pi, 800)  # a level spin: the vertical component never changes
    b = np.column_stack([2e4 * np.cos(psi), -2e4 * np.sin(psi), np.full_like(psi, 3e4)]) + [300, -200, 150]
    b += rng.normal(0, 5, b.shape)
    with pytest.warns(IdentifiabilityWarning, match="weakly determined"):
        seamag.calibrate(b, reference=float(np.hypot(2e4, 3e4)))


def test_an_error_is_worded_when_another_commands_module_is_broken(capsys, tmp_path, monkeypatch):
    # F17: wording one command's error imported every command; one broken module turned exit 2 into exit 1
    monkeypatch.setitem(COMMANDS, "broken", ("_no_such_module", "A command whose module does not import."))
    rng = np.random.default_rng(7)
    record = tmp_path / "r.csv"
    record.write_text("x,y,z\n" + "\n".join(",".join(f"{v:.3f}" for v in row) for row in rng.normal(0, 3e4, (50, 3))))
    code = main(["calibrate", str(record), "--survey-attitudes", "10,10", "--reference", "48000"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("seamag: error: --survey-attitudes needs the field vector") and "Traceback" not in err
    assert flag_names(["calibrate"])["survey_attitudes"] == "--survey-attitudes"


def test_a_setting_is_spelt_as_its_flag_where_it_reads_as_one():
    # F22: "lat, lon and depth --columns (see columns)": the first mention of the word was not the setting
    from seamag.cli import in_flags
    from seamag.errors import InputDataError

    exc = InputDataError("s.csv: the anomaly needs the columns lat, lon, depth; name them with columns lat=COL",
                         setting="columns")  # fmt: skip
    assert in_flags(exc, ["anomaly"]) == (
        "s.csv: the anomaly needs the columns lat, lon, depth; name them with --columns lat=COL"
    )
    exc = InputDataError("x.csv: igrf_track needs a lat, lon and depth column (see columns)",
                         setting=("igrf_track", "columns"))  # fmt: skip
    assert in_flags(exc, ["calibrate"]) == "x.csv: --igrf-track needs a lat, lon and depth column (see --columns)"
