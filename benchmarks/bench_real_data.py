"""seamag vs peers on every real recording in tests/data, judged on data they were not fitted to.

Prints Markdown tables that docs/real_data.md pastes (one run gives every number there):

1. **Held-out |B| error** (the ranking): ``seamag.holdout_check`` with 5 contiguous time
   blocks; each block is corrected by a fit on the other four and scored by the RMS of
   ``|B_cal| − F`` in % of ``F``, ``F`` = the training blocks' mean corrected magnitude (no
   reference field is known for these recordings). Every method, seamag's and the peers', is
   scored by that one function.
2. **Vector residual against the optical attitude** (BROAD recordings): the corrected vector
   against the constant field seen through the OptiTrack attitude, after the best constant
   rotation (and field) fitted on the training blocks; % of ``|m|``, held-out and in-sample.
3. **In-sample |B| spread** (fit and scored on the same samples; the metric a run-away fit can
   win): ``std(|B_cal|)/mean(|B_cal|)`` in %, plus the circuitpython devices' own stored
   calibrations and the ellipsoid-fit figures of /work/shared/data/README.md (copied into
   ``README_ELLIPSOID``; the benchmark never reads /work/shared).
4. Fits that failed or did not converge (per fold), and the time per fit.

Methods: a hard-iron-only sphere fit (algebraic, here); seamag ``lm``, ``ellipsoid`` and, on
sunsided and ck_explorer, ``pso``/``ga``/``psoga`` (seed 0, default budget, given lm's
estimated magnitude as their reference, which they need); seamag ``vector`` (estimated
field) on the BROAD recordings; magyc's ``ellipsoid_fit_fang`` and ``twostep_hsi``; magcc's
``calibrate_lse`` and ``calibrate_lm``.

Peers are benchmark-only and optional (``pip install magyc==1.0.0 magcc==0.1.1``; see
docs/real_data.md for installing them next to numpy 2); a missing one prints ``n/a``.
Notes on their APIs:

* magyc 1.0.0 pins ``numpy<2`` but its fitting code runs on numpy 2 except for
  one use of ``np.Inf`` (removed in numpy 2) in ``twostep_hsi``: we set
  ``np.Inf = np.inf`` before calling it. magyc's returned
  ``calibrated_magnetic_field`` is computed with ``B.reshape(3, -1)`` on an
  N×3 array (a reshape, not a transpose), so it is wrong for N×3 input; we
  apply the returned hard iron and soft iron ourselves:
  ``B_cal = inv(soft_iron) @ (B - hard_iron)``.
* ``twostep_hsi`` needs a reference field vector (only its norm is used) and a
  noise std in data units: we give it seamag lm's estimated magnitude and
  0.2 % of it.
* magcc 0.1.1's fits live in ``magcc.magcc`` (importing it needs fastapi,
  uvicorn and wmmhr, its declared dependencies); they take the expected field
  magnitude: we give it seamag lm's estimate. Its model: ``B_cal = A (B - h)``
  with A symmetric.

The magnitude handed to the peers and the swarm methods is lm's on the whole record: it sets
only their scale, and every score here is relative.

BROAD attitude: ``opt_quat`` (w, x, y, z; IMU frame to the optical ENU-like frame) becomes
``C_nb = T·R(q)`` with ``T`` the ENU→NED swap (a proper rotation); rows where the cameras lost
the body (NaN quaternion) are dropped from that recording for every method. Trial 32 is used
in its magnet-attached movement phase only, rows ``BROAD32_ROWS``: before row ~10,800 and
after ~27,300 the magnet is off the board (|B| = 44.3 ± 0.8 µT), so the whole record holds
two different sensors.

Timing: BLAS threads are set to 1 (unless set already) when this file is run
on its own; on a loaded 2-core machine multi-threaded OpenBLAS made the
8,000-50,000-row fits 2-5x slower and erratic. Under ``run_all.py`` numpy is
already imported and the setting has no effect.

Run: ``.venv/bin/python benchmarks/bench_real_data.py`` (or ``make bench``).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import seamag  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"

#: Ellipsoid-fit column of /work/shared/data/README.md ("raw → sphere fit → ellipsoid fit").
README_ELLIPSOID = {"sunsided": 0.46, "ck_explorer": 1.27, "broad_trial02": 1.74}
#: Held-out time blocks.
BLOCKS = 5
#: Trial 32's magnet-attached movement phase (0-based rows, end exclusive): movement starts at
#: row 11,807 (the file's ``movement`` flag); the magnet comes off the board at ~27,200.
BROAD32_ROWS = (11_807, 27_000)
#: |B| of the magnet-free, factory-calibrated sensor in the BROAD room (µT; both trials' magnet-free
#: rows): turns the vector residual's % of |m| into µT.
BROAD_FIELD_UT = 44.3
#: Recordings the swarm methods run on (they take 0.3-0.5 s per fit on 10,000 rows).
SWARM_ON = ("sunsided", "ck_explorer")


@dataclass
class Recording:
    name: str
    b: np.ndarray
    units: str
    c_nb: np.ndarray | None = None  # (n, 3, 3) body to NED-like frame


def spread(v: np.ndarray) -> float:
    """Relative std of |v| in %."""
    r = np.linalg.norm(v, axis=1)
    return float(100.0 * np.std(r) / np.mean(r))


# --------------------------------------------------------------------------- data


def _broad(path: Path, rows: tuple[int, int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Readings (µT) and body-to-NED matrices of a BROAD trial, by the converter's one reader."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from broad_to_csv import read_broad

    data = read_broad(path, rows=rows)
    return data["mag"], data["c_nb"]


def load_recordings() -> list[Recording]:
    """Every real recording present in tests/data."""
    recs = []
    sun = DATA / "sunsided_hmc5883l_full_sphere" / "mag.csv"
    if sun.exists():
        recs.append(Recording("sunsided", np.loadtxt(sun, delimiter=",", skiprows=1)[:, 1:4], "G"))
    ck = DATA / "ck_explorer_acc_mag_log" / "acc_mag_log.csv"
    if ck.exists():
        recs.append(Recording("ck_explorer", np.loadtxt(ck, delimiter=",", skiprows=1)[:, 3:6], "G"))
    for name, pattern, rows in (
        ("broad_trial02", "broad_trial02/*.hdf5", None),
        ("broad_trial32", "broad_trial32/*.hdf5", BROAD32_ROWS),
    ):
        files = sorted(DATA.glob(pattern))
        if not files:
            continue
        try:
            b, c_nb = _broad(files[0], rows)
        except ImportError:
            print(f"{name}: h5py not installed, skipped")
            continue
        recs.append(Recording(name, b, "uT", c_nb))
    for path in sorted((DATA / "circuitpython_mag_cal_fixtures").glob("*.json")):
        b, _ = load_device(path)
        recs.append(Recording(f"cp:{path.stem}", b, "uT"))
    return recs


def load_device(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A circuitpython fixture: the valid mag shots (n, 3) and ``conf.calib.mag`` (21,)."""
    d = json.loads(path.read_text())
    flat = [x for x in d["shots"]["mag"] if x is not None and x == x]
    return np.asarray(flat, dtype=float).reshape(-1, 3), np.asarray(d["conf"]["calib"]["mag"], dtype=float)


def apply_device_calibration(b: np.ndarray, calib: np.ndarray, non_linear: bool = True) -> np.ndarray:
    """Apply a device's stored ``conf.calib.mag`` the way ``mag_cal.Sensor.apply`` does.

    Layout (checked on all 9 fixtures): ``calib[0:9]`` is mag_cal's ``transform``
    row-major (``transform.T @ transform`` equals the square of the symmetric
    ellipsoid transform refitted from the same shots to 1e-6), ``calib[9:12]``
    is minus mag_cal's ``centre``, ``calib[12:21]`` are 3 radial-basis weights
    per axis. mag_cal order: subtract the centre, add the per-axis RBF
    correction (on data scaled by ``transform[0, 0]``), then right-multiply by
    ``transform`` (row vectors).
    """
    t = calib[:9].reshape(3, 3)
    v = b + calib[9:12]
    if non_linear:
        w = calib[12:21].reshape(3, 3)
        s = t[0, 0]
        k = w.shape[1]
        centres, eps = np.linspace(-1.0, 1.0, k), 1.5 / k
        v = v.copy()
        for i in range(3):
            g = np.exp(-(((v[:, i : i + 1] * s - centres) / eps) ** 2))
            v[:, i] += g @ w[i] / s
    return v @ t


# --------------------------------------------------------------------------- fits
# A method is scored by seamag.holdout_check: either a seamag method name (with settings) or an
# outside estimator fit(b, reference) -> Calibration | (W, h) with B_cal = W (B - h).


def fit_sphere(b: np.ndarray, _ref=None) -> tuple[np.ndarray, np.ndarray]:
    """Hard-iron-only algebraic sphere fit: |B|² = 2 c·B + d."""
    a = np.column_stack([2.0 * b, np.ones(len(b))])
    c = np.linalg.lstsq(a, np.sum(b * b, axis=1), rcond=None)[0][:3]
    return np.eye(3), c


def _magyc():
    import magyc

    if not hasattr(np, "Inf"):  # magyc 1.0.0 uses np.Inf, removed in numpy 2
        setattr(np, "Inf", np.inf)  # noqa: B010
    return magyc


def peer(name: str, f_lm: float) -> Callable[[np.ndarray, object], tuple[np.ndarray, np.ndarray]]:
    """A peer's fit as ``fit(b, reference) -> (W, h)`` (``f_lm``: the magnitude it is given)."""
    if name == "magyc fang":

        def fit(b, _ref=None):
            hi, si, _ = _magyc().ellipsoid_fit_fang(b)
            return np.linalg.inv(si), np.asarray(hi, dtype=float).ravel()

    elif name == "magyc twostep":

        def fit(b, _ref=None):
            hi, si, _ = _magyc().twostep_hsi(b, np.array([f_lm, 0.0, 0.0]), measurement_noise_std=float(2e-3 * f_lm))
            return np.linalg.inv(si), np.asarray(hi, dtype=float).ravel()

    else:
        func = {"magcc lse": "calibrate_lse", "magcc lm": "calibrate_lm"}[name]

        def fit(b, _ref=None):
            from magcc import magcc

            hi, si, _, _ = getattr(magcc, func)(b, f_lm)
            return np.asarray(si, dtype=float), np.asarray(hi, dtype=float).ravel()

    fit.__name__ = name
    return fit


def swarm(method: str, f_lm: float, units: str) -> Callable[[np.ndarray, object], seamag.Calibration]:
    def fit(b, _ref=None):
        return seamag.calibrate(b, f_lm, method=method, units=units, seed=0)

    fit.__name__ = method
    return fit


PEERS = ("magyc fang", "magyc twostep", "magcc lse", "magcc lm")


def methods_for(rec: Recording, f_lm: float) -> dict[str, tuple[object, dict]]:
    """Column name → (``method`` argument of holdout_check, its settings), for this recording."""
    out: dict[str, tuple[object, dict]] = {"sphere": (fit_sphere, {}), "lm": ("lm", {}), "ellipsoid": ("ellipsoid", {})}
    if rec.c_nb is not None:
        out["vector"] = ("vector", {"estimate_field": True})
    if rec.name in SWARM_ON:
        for m in ("pso", "ga", "psoga"):
            if m in seamag.METHODS:
                out[m] = (swarm(m, f_lm, rec.units), {})
    for name in PEERS:
        out[name] = (peer(name, f_lm), {})
    return out


#: The module each peer needs (a missing one prints n/a, not a failed fit).
PEER_MODULES = {"magyc fang": "magyc", "magyc twostep": "magyc", "magcc lse": "magcc.magcc", "magcc lm": "magcc.magcc"}


COLUMNS = ("sphere", "lm", "ellipsoid", "vector", "pso", "ga", "psoga", *PEERS)


def timed(fn: Callable[[], object]) -> tuple[object, float]:
    """Result and best wall time (s) of 5 runs (3 if one takes over 0.1 s)."""
    t0 = time.perf_counter()
    out = fn()
    best = time.perf_counter() - t0
    for _ in range(4 if best < 0.1 else 2):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def plausibility(result, b: np.ndarray, units: str) -> str | None:
    """Words when a whole-record correction is outside seamag's physical region, else None.

    The one region (``seamag._region``: det W > 0, singular values of W in [0.1, 10] and at most
    3 : 1 apart, |h| at most 5× the field), with the raw readings' median |B| standing for the
    field and W taken in the gauge in which the corrected readings keep that magnitude, so that a
    peer that normalises to a unit sphere is judged like one that keeps the data's unit. The
    matrix is judged by its scalar reduction ``R`` (``W = Q·R``): a magnitude fit cannot see a
    rotation or reflection ``Q`` (magyc's fang returns ``det W < 0``), so neither counts here.
    """
    from seamag._model import scalar_reduction
    from seamag._region import region_problems

    w, h = (result.matrix, result.offset) if isinstance(result, seamag.Calibration) else result
    w, h = np.asarray(w, dtype=float), np.asarray(h, dtype=float)
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(h))):
        return "non-finite correction"
    raw = float(np.median(np.linalg.norm(b, axis=1)))
    cal = float(np.median(np.linalg.norm((b - h) @ w.T, axis=1)))
    if not cal > 0:
        return "every reading is corrected to zero"
    return "; ".join(region_problems(scalar_reduction(w)[1] * (raw / cal), h, raw, units)) or None


def _one_fit(method, settings, rec: Recording) -> Callable[[], object]:
    if callable(method):
        return lambda: method(rec.b, None)
    kw = dict(settings)
    if method == "vector":
        kw["attitude"] = rec.c_nb
    return lambda: seamag.calibrate(rec.b, method=method, units=rec.units, **kw)


def evaluate(rec: Recording, method, settings) -> dict:
    """Held-out and in-sample scores, failures and time of one method on one recording."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = seamag.holdout_check(rec.b, method=method, blocks=BLOCKS, attitude=rec.c_nb, units=rec.units, **settings)
        if res.in_sample.get("error") is not None:
            return {"res": res, "time": math.nan, "implausible": None}
        whole, t = timed(_one_fit(method, settings, rec))
    return {"res": res, "time": t, "implausible": plausibility(whole, rec.b, rec.units)}


def import_peers() -> set[str]:
    """Import the peers once up front (no fit's time includes an import); the modules missing."""
    missing = set()
    for module in sorted(set(PEER_MODULES.values())):
        try:
            _magyc() if module == "magyc" else __import__(module)
        except ImportError as exc:
            print(f"peer not installed: {module} ({exc.name} missing; its columns print n/a)")
            missing.add(module)
    return missing


# --------------------------------------------------------------------------- tables


def _cell(x: float, digits: int, best: bool = False) -> str:
    if x is None or not math.isfinite(x):
        return "fail"
    s = f"{x:.{digits}f}"
    return f"**{s}**" if best else s


def markdown(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def _ranked_rows(recs, results, cols, score, digits, extra=None, held_out=True):
    """One row per recording: the score per column, the best in bold, and the ranking.

    Held-out: ranked first the corrections that are physically plausible and scored on every
    fold, by score; then those with failed folds (cell: ``score (k/5)``, pooled over the k
    scored folds); last the implausible ones. The bold cell is the best of the first group.
    In-sample (``held_out=False``): by the score alone. Implausible corrections are marked †.
    """
    rows = []
    for rec in recs:
        got = results[rec.name]
        vals, tier = {}, {}
        for c in cols:
            r = got.get(c)
            if r is None or "missing" in r:
                continue
            vals[c] = score(r["res"])
            if not held_out:  # in-sample: ranked by the score alone, to show what a run-away wins
                tier[c] = 0
            else:
                tier[c] = 2 if r.get("implausible") else (1 if r["res"].failed else 0)
        finite = {c: v for c, v in vals.items() if math.isfinite(v)}
        first = [v for c, v in finite.items() if tier[c] == 0]
        best = min(first) if first else None
        cells = []
        for c in cols:
            r = got.get(c)
            if r is None:
                cells.append("–")
            elif "missing" in r:
                cells.append("n/a")
            else:
                cell = _cell(vals[c], digits, tier[c] == 0 and vals[c] == best)
                if tier[c] == 1 and math.isfinite(vals[c]):
                    cell += f" ({r['res'].n_scored}/{BLOCKS})"
                cells.append(cell + ("†" if r.get("implausible") else ""))
        order = sorted(finite, key=lambda c: (tier[c], finite[c]))
        rank = " < ".join(order[:3]) + (" …" if len(order) > 3 else "")
        rows.append([rec.name, len(rec.b), *cells, *(extra(rec) if extra else []), rank])
    return rows


def main() -> None:
    missing = import_peers()
    recs = load_recordings()
    results: dict[str, dict[str, dict]] = {}
    for rec in recs:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f_lm = float(seamag.calibrate(rec.b, units=rec.units).reference["total"])
        results[rec.name] = {
            name: {"missing": PEER_MODULES[name]} if PEER_MODULES.get(name) in missing else evaluate(rec, m, kw)
            for name, (m, kw) in methods_for(rec, f_lm).items()
        }
        print(f"<!-- {rec.name}: done -->", flush=True)
    cols = [c for c in COLUMNS if any(c in results[r.name] for r in recs)]

    print(f"\n### Held-out |B| error, % of F ({BLOCKS} contiguous time blocks, each fitted on the others)\n")
    print(
        markdown(
            ["recording", "n", *cols, "ranking (held-out)"],
            _ranked_rows(recs, results, cols, lambda r: r.rmse_pct, 3),
        )
    )

    vec_recs = [r for r in recs if r.c_nb is not None]
    if vec_recs:
        print(
            "\n### Vector residual against the optical attitude, % of |m| "
            f"(× {BROAD_FIELD_UT / 100:.3f} = µT): held-out, then in-sample\n"
        )
        print(
            markdown(
                ["recording", "n", *cols, "ranking (held-out)"],
                _ranked_rows(vec_recs, results, cols, lambda r: r.vector_rmse_pct, 2),
            )
        )
        print()
        print(
            markdown(
                ["recording (in-sample)", "n", *cols, "ranking (in-sample)"],
                _ranked_rows(
                    vec_recs, results, cols, lambda r: r.in_sample.get("vector_rmse_pct", math.nan), 2, held_out=False
                ),
            )
        )

    def device(rec):
        if rec.name.startswith("cp:"):
            _, calib = load_device(DATA / "circuitpython_mag_cal_fixtures" / f"{rec.name[3:]}.json")
            return [
                f"{spread(apply_device_calibration(rec.b, calib)):.4f}",
                f"{spread(apply_device_calibration(rec.b, calib, non_linear=False)):.4f}",
                "–",
            ]
        ref = README_ELLIPSOID.get(rec.name)
        return ["–", "–", "–" if ref is None else f"{ref:.2f}"]

    print("\n### In-sample |B| spread, % (fitted and scored on the same samples: a run-away can win it)\n")
    print(
        markdown(
            ["recording", "n", "raw", *cols, "device", "device lin", "README ell.", "ranking (in-sample)"],
            [
                [row[0], row[1], f"{spread(rec.b):.2f}", *row[2:]]
                for rec, row in zip(
                    recs,
                    _ranked_rows(
                        recs, results, cols, lambda r: r.in_sample.get("spread_pct", math.nan), 4, device, False
                    ),
                )
            ],
        )
    )

    print("\n### Fits that failed, did not report convergence, or are physically implausible\n")
    notes = []
    for rec in recs:
        for name, r in results[rec.name].items():
            if "missing" in r:
                continue
            res = r["res"]
            fails = [b for b in res.blocks if b.status != "scored"]
            unconv = [b for b in res.blocks if b.status == "scored" and b.fit_success is False]
            whole = res.in_sample
            bits = []
            if whole.get("error"):
                bits.append(f"whole record failed ({whole['error'][:80]})")
            elif whole.get("fit_success") is False:
                bits.append("whole-record fit not converged")
            if fails:
                bits.append(f"{len(fails)}/{BLOCKS} folds failed ({fails[0].error[:80]})")
            if unconv:
                bits.append(f"{len(unconv)}/{BLOCKS} folds not converged")
            if r.get("implausible"):
                bits.append(f"whole-record correction implausible: {r['implausible']}")
            if bits:
                notes.append(f"- {rec.name}, {name}: " + "; ".join(bits))
    print("\n".join(notes) or "- none")

    print("\n### Time per fit on the whole record, ms (best of 3-5 runs)\n")
    rows = []
    for rec in recs:
        got = results[rec.name]
        cells = []
        for c in cols:
            r = got.get(c)
            if r is None:
                cells.append("–")
            elif "missing" in r:
                cells.append("n/a")
            elif not math.isfinite(r["time"]):
                cells.append("fail")
            else:
                cells.append(f"{r['time'] * 1e3:.1f}" if r["time"] < 1.0 else f"{r['time'] * 1e3:.0f}")
        rows.append([rec.name, len(rec.b), *cells])
    print(markdown(["recording", "n", *cols], rows))
    missing = sorted({r["missing"] for got in results.values() for r in got.values() if "missing" in r})
    if missing:
        print(f"\nn/a: not installed: {', '.join(missing)}")


if __name__ == "__main__":
    main()
