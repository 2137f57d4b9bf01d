"""Every bad input gets one clear line, the right exit code, no traceback and no partial output.

DESIGN.md: exit codes 0 ok, 2 usage, 3 bad input data, 4 not trustworthy (--strict), 1
unexpected; errors are one line on stderr naming the file, row or column and what to do; a
traceback only with -v; outputs are atomic and never overwrite without --overwrite.
docs/robustness.md lists the same cases with their messages.
"""

import json
import logging
import subprocess
from pathlib import Path

import numpy as np
import pytest

import seamag
from seamag.cli import main
from seamag.errors import CalibrationFileError, InputDataError, OutputExistsError, UsageError
from seamag.io import write_table

REFERENCE = 37023.26  # IGRF-14 total field of the simulated tumble (paper site, 2019-01-01), nT


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_refused(code, err, expected, *words, output=None):
    """One line on stderr with the words, the exit code, no traceback, no output or temp file."""
    assert code == expected, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("seamag: error: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (w, lines[0])
    if output is not None:
        output = Path(output)
        assert not output.exists()
        if output.parent.is_dir():
            assert not list(output.parent.glob(".*.part")) and not list(output.parent.glob("*.part"))


@pytest.fixture(scope="module")
def record():
    sim = seamag.simulate("tumble", seed=4, duration_s=60)
    return {k: np.array(v) for k, v in sim.columns.items()}


@pytest.fixture(scope="module")
def good_csv(record, tmp_path_factory):
    path = tmp_path_factory.mktemp("good") / "good.csv"
    write_table(path, record)
    return path


@pytest.fixture(scope="module")
def cal_json(good_csv):
    path = good_csv.parent / "good.cal.json"
    seamag.calibrate(seamag.io.read_table(good_csv).b, reference=REFERENCE).save(path)
    return path


def variant(tmp_path, record, name, **changes):
    cols = {**record, **changes}
    path = tmp_path / name
    write_table(path, cols)
    return path


# --- files that cannot be read -----------------------------------------------------------------------


def test_empty_file(capsys, tmp_path):
    p = tmp_path / "empty.csv"
    p.write_text("")
    out = tmp_path / "cal.json"
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "-o", out)
    assert_refused(code, err, 3, "empty.csv", "line 1", "empty", output=out)


def test_header_only(capsys, tmp_path):
    p = tmp_path / "header.csv"
    p.write_text("t,x,y,z\n")
    out = tmp_path / "cal.json"
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "-o", out)
    assert_refused(code, err, 3, "header.csv", "header only", output=out)


def test_missing_columns(capsys, tmp_path):
    p = tmp_path / "cols.csv"
    p.write_text("t,a,b\n0,1,2\n")
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE)
    assert_refused(code, err, 3, "cols.csv", "no magnetometer x, y, z columns", "--columns")


def test_non_numeric_cell_names_row_and_column(capsys, tmp_path, good_csv, cal_json):
    lines = good_csv.read_text().splitlines()
    cells = lines[5].split(",")
    cells[2] = "9.1.2"  # column y of data row 5
    lines[5] = ",".join(cells)
    p = tmp_path / "cell.csv"
    p.write_text("\n".join(lines) + "\n")
    out = tmp_path / "cal.json"
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "-o", out)
    assert_refused(code, err, 3, "cell.csv", "line 6 (row 5)", "column 'y'", "'9.1.2'", output=out)
    corrected = tmp_path / "corrected.csv"
    code, _, err = run(capsys, "apply", cal_json, p, "-o", corrected)
    assert_refused(code, err, 3, "line 6 (row 5)", "column 'y'", output=corrected)


def test_nan_and_inf(capsys, tmp_path, record):
    x = record["x"].copy()
    z = record["z"].copy()
    x[7], z[20] = np.nan, np.inf
    p = variant(tmp_path, record, "nan.csv", x=x, z=z)
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE)
    assert_refused(code, err, 3, "nan.csv", "rows 8, 21", "non-finite", "'x', 'z'", "--drop-missing")
    code, out, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--drop-missing", "--json")
    assert code == 0 and json.loads(out)["n_samples"] == x.size - 2


def test_api_nan_and_shape():
    b = seamag.simulate("tumble", seed=1, duration_s=30).b_raw.copy()
    b[3, 1] = np.nan
    with pytest.raises(InputDataError, match=r"1 rows hold NaN or inf \(first rows 4\)"):
        seamag.calibrate(b, reference=REFERENCE)
    with pytest.raises(InputDataError, match=r"expected an \(n, 3\) array"):
        seamag.calibrate(b[:, :2], reference=REFERENCE)
    with pytest.raises(InputDataError, match="cannot be read as numbers"):
        seamag.calibrate([["a", "b", "c"]] * 40, reference=REFERENCE)


# --- time: calibrating does not need it ordered; windows and Table 1 do -----------------------------


def warnings_logged(caplog):
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


def test_time_backwards_is_kept_with_a_warning(capsys, caplog, tmp_path, record):
    p = variant(tmp_path, record, "back.csv", t=record["t"][::-1].copy())
    with caplog.at_level(logging.WARNING, logger="seamag"):
        code, out, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--json")
    assert code == 0 and err == ""
    assert any("time goes backwards" in m and "kept" in m for m in warnings_logged(caplog))
    # The Table-1 sample of --method all falls back to rows (it used to raise IndexError).
    code, out, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--method", "all")
    assert code == 0 and "Table-1" in out
    # Time windows select by time: with time going backwards they are ambiguous.
    windows = tmp_path / "windows.csv"
    windows.write_text("start,end,action\n0,10,exclude\n")
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--windows", windows)
    assert_refused(code, err, 3, "back.csv", "row 2", "time goes backwards", "--windows")


def test_repeated_time_is_kept_with_a_warning(capsys, caplog, tmp_path, record):
    t = record["t"].copy()
    t[10] = t[9]
    p = variant(tmp_path, record, "dup.csv", t=t)
    windows = tmp_path / "windows.csv"
    windows.write_text("start,end,action\n0,5,exclude\n")
    with caplog.at_level(logging.WARNING, logger="seamag"):
        code, out, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--windows", windows, "--json")
    assert code == 0 and err == ""
    assert json.loads(out)["n_samples"] == t.size - 50
    assert any("time repeats at 1 row(s) (first row 11)" in m for m in warnings_logged(caplog))


def test_time_gaps_are_reported_not_fatal(capsys, caplog, tmp_path, record):
    t = record["t"].copy()
    t[300:] += 500.0
    p = variant(tmp_path, record, "gap.csv", t=t)
    with caplog.at_level(logging.WARNING, logger="seamag"):
        code, out, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--json")
    assert code == 0 and err == ""
    assert any("1 gap(s) in time" in m and "500 s" in m and "row 301" in m for m in warnings_logged(caplog))


# --- data that cannot support the calibration -------------------------------------------------------


def test_spikes_suggest_huber(capsys, tmp_path, record):
    x = record["x"].copy()
    x[[50, 200, 420]] += [60000.0, -45000.0, 30000.0]
    p = variant(tmp_path, record, "spikes.csv", x=x)
    code, out, _ = run(capsys, "calibrate", p, "--reference", REFERENCE, "--json")
    plain = json.loads(out)
    assert code == 0
    assert any("3 samples" in w and "--loss huber" in w for w in plain["warnings"])
    code, out, _ = run(capsys, "calibrate", p, "--reference", REFERENCE, "--json", "--loss", "huber")
    robust = json.loads(out)
    assert code == 0 and not any("huber" in w for w in robust["warnings"])
    clean = seamag.calibrate(np.column_stack([record["x"], record["y"], record["z"]]), reference=REFERENCE)
    err_plain = np.abs(np.array(plain["offset"]) - clean.offset).max()
    err_robust = np.abs(np.array(robust["offset"]) - clean.offset).max()
    assert err_robust < 0.1 * err_plain


def test_constant_data(capsys, tmp_path, record):
    n = record["x"].size
    p = variant(tmp_path, record, "const.csv", x=np.full(n, 30000.0), y=np.full(n, 5.0), z=np.full(n, 21000.0))
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE)
    assert_refused(code, err, 3, "const.csv", "constant", "did not turn")


def test_fewer_samples_than_parameters(capsys, tmp_path, record):
    p = variant(tmp_path, {k: v[:8] for k, v in record.items()}, "few.csv")
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE)
    assert_refused(code, err, 3, "few.csv", "8 samples are too few to estimate 9 parameters")


def test_readings_on_a_line(capsys, tmp_path, record):
    u = np.linspace(-1.0, 1.0, record["x"].size)
    p = variant(tmp_path, record, "line.csv", x=20000 + 1e4 * u, y=5000 + 3e3 * u, z=100 - 2e3 * u)
    for method in ("lm", "ellipsoid"):
        code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "--method", method)
        assert_refused(code, err, 3, "line.csv", "one line", "check the x, y, z columns")


def test_readings_in_a_plane(capsys, tmp_path, record):
    """lm flags what a plane cannot determine; the ellipsoid fit refuses (fails loudly; exit 4 if --strict)."""
    a = np.linspace(0.0, 20 * np.pi, record["x"].size)
    f = REFERENCE
    p = variant(tmp_path, record, "plane.csv", x=f * np.cos(a) + 300, y=f * np.sin(a) - 200, z=np.full(a.size, 50.0))
    code, out, _ = run(capsys, "calibrate", p, "--reference", f, "--json")
    doc = json.loads(out)
    assert code == 0 and doc["identifiability"]["rank"] < doc["identifiability"]["n_parameters"]
    assert any("weakly determined" in w and "z offset (h_z)" in w for w in doc["warnings"])
    code, out, _ = run(capsys, "calibrate", p, "--reference", f, "--json", "--method", "ellipsoid")
    assert code == 0 and any("do not determine the ellipsoid" in w for w in json.loads(out)["warnings"])
    for method in ("lm", "ellipsoid"):
        code, _, err = run(capsys, "calibrate", p, "--reference", f, "--method", method, "--strict")
        assert_refused(code, err, 4, "plane.csv", "not trustworthy")


def test_microtesla_given_as_nanotesla(capsys, tmp_path, record):
    p = variant(tmp_path, record, "ut.csv", x=record["x"] / 1e3, y=record["y"] / 1e3, z=record["z"] / 1e3)
    out = tmp_path / "cal.json"
    code, _, err = run(capsys, "calibrate", p, "--reference", REFERENCE, "-o", out)
    assert_refused(code, err, 3, "ut.csv", "looks like µT given against an nT reference", "units", output=out)


def test_reference_far_from_the_data(capsys, tmp_path, good_csv):
    code, _, err = run(capsys, "calibrate", good_csv, "--reference", 3000)
    assert_refused(code, err, 3, "good.csv", "13", "× the reference", "check the units")
    code, out, _ = run(capsys, "calibrate", good_csv, "--reference", 9000, "--json")
    ratio = np.median(np.linalg.norm(seamag.io.read_table(good_csv).b, axis=1)) / 9000
    assert code == 0 and any(f"{ratio:.3g} × the reference field" in w for w in json.loads(out)["warnings"])


@pytest.mark.parametrize("value", ["nan", "inf", "-5", "0"])
def test_reference_not_a_positive_number(capsys, good_csv, value):
    code, _, err = run(capsys, "calibrate", good_csv, "--reference", value)
    assert_refused(code, err, 2, "--reference")
    assert "positive number" in err or "finite number" in err, err


def test_api_reference_of_wrong_length():
    b = seamag.simulate("tumble", seed=2, duration_s=30).b_raw
    with pytest.raises(InputDataError, match="reference: 5 values for 300 samples"):
        seamag.calibrate(b, reference=np.full(5, REFERENCE))
    with pytest.raises(InputDataError, match="finite and positive"):
        seamag.calibrate(b, reference=np.full(b.shape[0], -1.0))
    with pytest.raises(UsageError, match="not a number"):
        seamag.calibrate(b, reference="about 37000")


# --- calibration files ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ('{"format": "seamag-calibration", "vers', ["not valid JSON", "line 1, column"]),
        ("", ["not valid JSON"]),
        ('{"format": "imucal", "version": 1}', ["not a seamag calibration file", "'imucal'"]),
        ("[1, 2, 3]", ["not a seamag calibration file"]),
        (
            '{"format": "seamag-calibration", "version": 99, "matrix": [[1,0,0],[0,1,0],[0,0,1]], "offset": [0,0,0]}',
            ["version 99 is not known", "upgrade seamag"],
        ),
        ('{"format": "seamag-calibration", "version": 1, "offset": [0, 0, 0]}', ["damaged", "'matrix'"]),
        ('{"format": "seamag-calibration", "version": 1, "matrix": [[1, 0], [0, 1]], "offset": [0, 0, 0]}', ["3×3"]),
    ],
    ids=["truncated", "empty", "format-tag", "not-object", "version", "no-matrix", "bad-shape"],
)
def test_bad_calibration_file(capsys, tmp_path, good_csv, text, words):
    cal = tmp_path / "bad.cal.json"
    cal.write_text(text)
    out = tmp_path / "corrected.csv"
    code, _, err = run(capsys, "apply", cal, good_csv, "-o", out)
    assert_refused(code, err, 3, "bad.cal.json", *words, output=out)
    with pytest.raises(CalibrationFileError):
        seamag.load_calibration(cal)


def _edited(cal_json, tmp_path, edit, name="edited.cal.json"):
    doc = json.loads(Path(cal_json).read_text())
    edit(doc)
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda d: d.update(offset=[True, False, 1.0]), ["entry 'offset[0]'", "a finite number, found true"]),
        (lambda d: d.update(offset=["884.5", 0, 0]), ["entry 'offset[0]'", 'found "884.5"']),
        (lambda d: d["matrix"][1].append(0.0), ["entry 'matrix[1]'", "expected 3 entries"]),
        (lambda d: d.update(units="furlongs"), ["entry 'units'", "a known unit"]),
        (lambda d: d.update(mode="sideways"), ["entry 'mode'", "one of scalar, vector, offset"]),
        (lambda d: d["reference"].update(total="37023"), ["entry 'reference.total'"]),
        (lambda d: d.update(state={"names": ["current"], "coefficients": [[1.0, 2.0]]}), ["'state.coefficients[0]'"]),
        (lambda d: d.update(temperature={"reference": 20.0}), ["'temperature.coefficients': missing"]),
    ],
    ids=["booleans", "strings", "shape", "units", "mode", "reference", "state", "temperature"],
)
def test_calibration_file_against_its_schema(capsys, tmp_path, good_csv, cal_json, edit, words):
    """Booleans and strings are not numbers (an offset of true was applied as 1 nT), shapes and units checked."""
    cal = _edited(cal_json, tmp_path, edit)
    out = tmp_path / "corrected.csv"
    code, _, err = run(capsys, "apply", cal, good_csv, "-o", out)
    assert_refused(code, err, 3, "edited.cal.json", "damaged or edited", *words, output=out)


def test_calibration_file_with_a_repeated_key_or_nan_is_refused(capsys, tmp_path, good_csv, cal_json):
    text = Path(cal_json).read_text()
    twice = tmp_path / "twice.cal.json"
    twice.write_text(text.replace('"offset": [', '"offset": [0, 0, 0], "offset": [', 1))  # which one holds?
    code, _, err = run(capsys, "apply", twice, good_csv, "-o", tmp_path / "a.csv")
    assert_refused(code, err, 3, "twice.cal.json", "the key 'offset' appears twice")
    nan = tmp_path / "nan.cal.json"
    nan.write_text(text.replace('"offset": [', '"offset": [NaN, ', 1))
    with pytest.raises(CalibrationFileError, match="NaN is not a number JSON allows"):
        seamag.load_calibration(nan)


def test_calibration_file_with_a_byte_order_mark_is_read(capsys, tmp_path, good_csv, cal_json):
    bom = tmp_path / "bom.cal.json"
    bom.write_bytes(b"\xef\xbb\xbf" + Path(cal_json).read_bytes())  # as Windows Notepad saves it
    assert seamag.load_calibration(bom) == seamag.load_calibration(cal_json)
    code, _, err = run(capsys, "apply", bom, good_csv, "-o", tmp_path / "bom.csv")
    assert code == 0, err


def test_unknown_units_are_a_usage_error(capsys, tmp_path, good_csv):
    code, _, err = run(capsys, "calibrate", good_csv, "--reference", REFERENCE, "--units", "furlongs")
    assert_refused(code, err, 2, "--units 'furlongs': not a unit seamag knows", "nT", "counts")
    out = tmp_path / "never"
    code, _, err = run(capsys, "batch", good_csv, "--out", out, "--reference", REFERENCE, "--units", "furlongs")
    assert code == 2 and "not a unit seamag knows" in err and not out.exists()  # once, before any folder


def test_an_impossible_search_is_refused_with_its_estimate(capsys, good_csv):
    args = ("calibrate", good_csv, "--reference", REFERENCE, "--method", "pso", "--seed", "1")
    code, _, err = run(capsys, *args, "--set", f"population={10**8}", "--set", f"iterations={10**8}")
    assert_refused(
        code, err, 2, "population 100000000 × iterations 100000000 × 600 samples", "6e+18 sample evaluations"
    )
    code, _, err = run(capsys, *args, "--set", f"population={10**8}", "--set", "iterations=1")
    assert_refused(code, err, 2, "GiB of memory", "lower population or iterations")
    from support.internals import MAX_SAMPLE_EVALUATIONS, search_budget

    paper = search_budget(100, 200, 600)  # the paper's budget: far inside the limits
    assert paper["sample_evaluations"] == 100 * 201 * 600 < MAX_SAMPLE_EVALUATIONS
    assert paper["memory_bytes"] < 5e6


def test_calibration_file_missing(capsys, tmp_path, good_csv):
    out = tmp_path / "corrected.csv"
    code, _, err = run(capsys, "apply", tmp_path / "nope.json", good_csv, "-o", out)
    assert_refused(code, err, 2, "nope.json", "not found", output=out)  # a path naming nothing: usage (2)
    code, _, err = run(capsys, "apply", tmp_path / "nope.json", tmp_path / "nope.csv", "-o", out)
    assert_refused(code, err, 2, "nope", output=out)  # the same code for a missing input (issue 20)


# --- outputs ------------------------------------------------------------------------------------------------


def test_output_folder_does_not_exist(capsys, tmp_path, good_csv, cal_json):
    out = tmp_path / "no" / "such" / "cal.json"
    code, _, err = run(capsys, "calibrate", good_csv, "--reference", REFERENCE, "-o", out)
    assert_refused(code, err, 2, "does not exist", "create it")
    code, _, err = run(capsys, "apply", cal_json, good_csv, "-o", tmp_path / "missing" / "c.csv")
    assert_refused(code, err, 2, "does not exist")
    with pytest.raises(UsageError, match="does not exist"):
        seamag.load_calibration(cal_json).save(out)


def test_output_is_a_folder(capsys, tmp_path, good_csv, cal_json):
    folder = tmp_path / "afolder"
    folder.mkdir()
    # click refuses before seamag runs: exit 2 and the reason (click's own three-line usage message).
    code, _, err = run(capsys, "apply", cal_json, good_csv, "-o", folder)
    assert code == 2 and "is a directory" in err and "Traceback" not in err
    assert list(folder.iterdir()) == []
    with pytest.raises(UsageError, match="is a folder"):
        seamag.load_calibration(cal_json).save(folder, overwrite=True)


def test_output_exists_without_overwrite(capsys, tmp_path, good_csv, cal_json):
    out = tmp_path / "corrected.csv"
    out.write_text("keep me\n")
    code, _, err = run(capsys, "apply", cal_json, good_csv, "-o", out)
    assert_refused(code, err, 2, "output exists", "--overwrite")
    assert out.read_text() == "keep me\n" and not list(tmp_path.glob("*.part"))
    code, _, err = run(capsys, "apply", cal_json, good_csv, "-o", out, "--overwrite")
    assert code == 0 and out.read_text().startswith("t,x,y,z")
    with pytest.raises(OutputExistsError):
        seamag.load_calibration(cal_json).save(cal_json)


def test_apply_failing_late_leaves_no_partial_file(capsys, tmp_path, cal_json):
    """A bad row far into a long file: the error comes after chunks were processed, still no output."""
    sim = seamag.simulate("tumble", seed=5, duration_s=7500)  # 75 000 rows: three chunks of apply's 25 000
    cols = dict(sim.columns)
    p = tmp_path / "long.csv"
    write_table(p, {k: cols[k] for k in ("t", "x", "y", "z")})
    with open(p, "a") as fh:
        fh.write("7500.0,1.0,oops,3.0\n")
    out = tmp_path / "long.corrected.csv"
    code, _, err = run(capsys, "apply", cal_json, p, "-o", out)
    assert_refused(code, err, 3, "row 75001", "column 'y'", "'oops'", output=out)


# --- the same through a real process: no traceback, one line; -v adds it --------------------------------


def seamag_process(folder, *args):
    """``seamag ARGS...`` in a process of its own: the warm ``seamag`` in ``folder`` (tests/support/warm.py)."""
    return subprocess.run([str(folder / "seamag"), *map(str, args)], capture_output=True, text=True, timeout=120)


def test_subprocess_errors_are_one_line(tmp_path, good_csv, warm_seamag):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    broken = tmp_path / "broken.json"
    broken.write_text("{")
    cases = [
        (["calibrate", empty, "--reference", REFERENCE], 3, "empty"),
        (["apply", broken, good_csv, "-o", tmp_path / "o.csv"], 3, "not valid JSON"),
        (["calibrate", good_csv, "--reference", REFERENCE, "-o", tmp_path / "x" / "c.json"], 2, "does not exist"),
    ]
    for args, expected, word in cases:
        proc = seamag_process(warm_seamag, *args)
        assert_refused(proc.returncode, proc.stderr, expected, word)
        assert proc.stdout == ""
    assert not (tmp_path / "o.csv").exists()


def test_subprocess_verbose_shows_the_traceback(tmp_path, warm_seamag):
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    proc = seamag_process(warm_seamag, "-v", "calibrate", empty, "--reference", REFERENCE)
    assert proc.returncode == 3
    assert "Traceback" in proc.stderr and proc.stderr.strip().splitlines()[-1].startswith("seamag: error:")
