"""Many dives: ``seamag.batch`` / ``seamag batch`` on a process pool and on Dask.

One bad file fails alone (its reason in the summary, exit code 3); a rerun skips the files
whose done-marker matches their input's SHA-256; Dask runs the same jobs on a LocalCluster.
"""

import csv
import json
import sys

import numpy as np
import pytest

import seamag
from seamag._batch import batch
from seamag.cli import main
from seamag.errors import UsageError
from seamag.io import write_table

SITE, DATE = "-37.65,50.40,3000", "2019-01-01"


@pytest.fixture
def dives(tmp_path):
    """Three good 40-second tumbles and one file with an unreadable cell."""
    folder = tmp_path / "dives"
    folder.mkdir()
    paths = []
    for k in range(3):
        sim = seamag.simulate("tumble", seed=10 + k, duration_s=40)
        paths.append(write_table(folder / f"dive{k}.csv", sim.columns))
    lines = paths[0].read_text().splitlines()
    cells = lines[7].split(",")  # line 8, data row 7
    cells[1] = "9.1.2"
    lines[7] = ",".join(cells)
    bad = folder / "dive9.csv"
    bad.write_text("\n".join(lines) + "\n")
    return [*paths, bad]


def read_summary(path):
    with open(path, newline="") as fh:
        return {row["name"]: row for row in csv.DictReader(fh)}


def check_first_run(result, out):
    assert [r["status"] for r in result.rows] == ["ok", "ok", "ok", "failed"]
    assert result.exit_code == 3 and result.count("ok") == 3
    bad = result.rows[3]
    assert bad["exit_code"] == 3 and "dive9.csv" in bad["reason"]
    assert all(w in bad["reason"] for w in ("line 8", "row 7", "'x'"))  # the reader's one-line message
    summary = read_summary(out / "summary.csv")
    assert summary["dive9"]["status"] == "failed" and "'9.1.2'" in summary["dive9"]["reason"]
    for k in range(3):
        assert summary[f"dive{k}"]["status"] == "ok"
        assert float(summary[f"dive{k}"]["rmse_after"]) < 10.0 < float(summary[f"dive{k}"]["rmse_before"])
        cal = seamag.load_calibration(out / f"dive{k}.cal.json")
        assert cal.reference["kind"] == "igrf"
        header = (out / f"dive{k}.corrected.csv").open().readline().strip().split(",")
        assert header[-4:] == ["x_cal", "y_cal", "z_cal", "f_cal"]
        assert "wrote" in (out / f"dive{k}.log").read_text()
    assert not any((out / f"dive9{s}").exists() for s in (".cal.json", ".corrected.csv", ".done.json"))
    assert "FAILED" in (out / "dive9.log").read_text()
    assert not list(out.glob("*.part")) and not list(out.glob(".*.part"))


def test_process_pool_one_bad_file_then_rerun_skips(dives, tmp_path):
    out = tmp_path / "out"
    seen = []
    result = batch(dives, out_dir=out, site=SITE, date=DATE, workers=2, progress=seen.append)
    check_first_run(result, out)
    assert sorted(r["name"] for r in seen) == ["dive0", "dive1", "dive2", "dive9"]

    stamps = {p.name: p.stat().st_mtime_ns for p in out.glob("dive[0-2].c*")}
    again = batch(dives, out_dir=out, site=SITE, date=DATE, workers=2)
    assert [r["status"] for r in again.rows] == ["skipped", "skipped", "skipped", "failed"]
    assert again.rows[0]["rmse_after"] == result.rows[0]["rmse_after"]
    assert stamps == {p.name: p.stat().st_mtime_ns for p in out.glob("dive[0-2].c*")}

    # A changed input is not "finished": its old outputs are not replaced without overwrite.
    with open(dives[1], "a") as fh:
        fh.write(dives[1].read_text().splitlines()[-1] + "\n")
    third = batch(dives[:3], out_dir=out, site=SITE, date=DATE, workers=1)
    assert [r["status"] for r in third.rows] == ["skipped", "failed", "skipped"]
    assert third.rows[1]["exit_code"] == 2 and "--overwrite" in third.rows[1]["reason"]
    assert (out / "dive1.cal.json").exists()  # an earlier product is kept
    fourth = batch(dives[:3], out_dir=out, site=SITE, date=DATE, workers=1, overwrite=True)
    assert [r["status"] for r in fourth.rows] == ["ok"] * 3


def test_cli_batch_exit_codes_and_summary(dives, tmp_path, capsys):
    out = tmp_path / "cli-out"
    code = main(["batch", *map(str, dives), "--out", str(out), "--site", SITE, "--date", DATE, "--workers", "2"])
    stdout, stderr = capsys.readouterr()
    assert code == 3
    assert "3 ok, 0 skipped (already done), 1 failed" in stdout and "dive9" in stdout
    lines = stderr.strip().splitlines()
    progress = [ln for ln in lines if ln.startswith("seamag: [")]  # one line per finished file
    assert sorted(ln.split("]")[0] for ln in progress) == [f"seamag: [{k}/4" for k in range(1, 5)]
    assert lines[-1].startswith("seamag: error: 1 of 4 files failed (first: dive9:") and len(lines) == 5
    pattern = str(dives[0].parent / "dive[0-2].csv")
    code = main(["batch", pattern, "--out", str(out), "--reference", "37023.26"])
    stdout, _ = capsys.readouterr()
    assert code == 3 and "exists from another input or other settings" in " ".join(stdout.split())  # not replaced
    assert "--overwrite" in read_summary(out / "summary.csv")["dive0"]["reason"]
    code = main(["batch", pattern, "--out", str(out), "--reference", "37023.26", "--overwrite"])
    stdout, _ = capsys.readouterr()
    assert code == 0 and "3 ok" in stdout
    code = main(["batch", pattern, "--out", str(out), "--reference", "37023.26"])
    stdout, _ = capsys.readouterr()
    assert code == 0 and "0 ok, 3 skipped" in stdout
    code = main(["batch", "--out", str(out)])
    _, stderr = capsys.readouterr()
    assert code == 2 and "no input files" in stderr


def test_manifest_gives_each_file_its_reference(dives, tmp_path):
    manifest = dives[0].parent / "manifest.csv"
    manifest.write_text(
        f'input,name,reference,site,date\ndive0.csv,first,37000,,\ndive1.csv,,,"{SITE}",{DATE}\ndive2.csv,,,,\n'
    )
    result = batch(manifest=manifest, out_dir=tmp_path / "m", reference=37100.0, workers=1)
    assert [r["name"] for r in result.rows] == ["first", "dive1", "dive2"]
    assert [r["reference"] for r in result.rows[::2]] == [37000.0, 37100.0]
    cal1 = seamag.load_calibration(tmp_path / "m" / "dive1.cal.json")
    assert cal1.reference["kind"] == "igrf" and cal1.reference["date"] == DATE
    assert result.exit_code == 0


def test_bad_batch_calls_are_usage_errors(dives, tmp_path):
    with pytest.raises(UsageError, match="no file matches"):
        batch(str(tmp_path / "none*.csv"), out_dir=tmp_path / "o")
    other = tmp_path / "other"
    other.mkdir()
    (other / "dive0.csv").write_text(dives[0].read_text())
    with pytest.raises(UsageError, match="would both write dive0.cal.json"):
        batch([dives[0], other / "dive0.csv"], out_dir=tmp_path / "o")
    with pytest.raises(UsageError, match="workers"):
        batch(dives, out_dir=tmp_path / "o", workers=0)
    (tmp_path / "afile").write_text("")
    with pytest.raises(UsageError, match="not a folder"):
        batch(dives, out_dir=tmp_path / "afile")
    bad_manifest = tmp_path / "manifest.csv"
    bad_manifest.write_text("file_name,reference\nx.csv,1\n")
    with pytest.raises(UsageError, match="needs an 'input' column"):
        batch(manifest=bad_manifest, out_dir=tmp_path / "o")


def test_dask_missing_is_a_usage_error(dives, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if not installed
    with pytest.raises(UsageError, match="pip install 'seamag\\[dask\\]'"):
        batch(dives[:1], out_dir=tmp_path / "o", scheduler="local")


def test_dask_local_cluster(dives, tmp_path):
    distributed = pytest.importorskip("dask.distributed", reason="dask[distributed] is an optional extra")
    out = tmp_path / "dask"
    with (
        distributed.LocalCluster(n_workers=2, processes=False, threads_per_worker=1, dashboard_address=None) as cluster,
        distributed.Client(cluster) as client,
    ):
        result = batch(dives, out_dir=out, site=SITE, date=DATE, scheduler=cluster.scheduler_address)
        check_first_run(result, out)
        again = batch(dives, out_dir=out, site=SITE, date=DATE, scheduler=client)
    assert [r["status"] for r in again.rows] == ["skipped", "skipped", "skipped", "failed"]
    done = json.loads((out / "dive0.done.json").read_text())
    assert done["sha256"] == seamag.io.read_table(dives[0]).sha256
    np.testing.assert_allclose(done["row"]["rmse_after"], result.rows[0]["rmse_after"])
