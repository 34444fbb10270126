"""Benchmark: the contact fitted from noisy step maps, over many noise seeds.

For each plant, the step map of the requirements (31 amplitudes 0..150 V x 1000, 5000, 9800 Hz x both
directions, linear mode) and a skid record (the position through 4 skids, or --skids, of 150 V at 9800 Hz,
forward, at 100 MHz) are computed once on the hybrid plant; each seed measures the map with 2 % Gaussian noise
on every period's step (StepData.from_map) and the record with 0.3 pm of white noise per sample, and
fits mu_s, mu_c and q33 from a prior 30 % off (mu_s x 1.3, q33 x 0.7, mu_c x 0.7). Reported: the
errors, the coverage of the 95 % intervals, chi2, the fit time, and that mu_c is refused without the
record (naming the rate it needs).

    python benchmarks/contact_coverage.py [--plants dynamic,untuned] [--seeds 50] [--skids 4] [--random-grid]
                                          [--workers 1] [--out DIR]
    python benchmarks/contact_coverage.py --summary DIR [--skids 4] [--random-grid]

The map's thresholds are the same in every seed (their bisection error shared by all fits); with
--random-grid each seed's thresholds are those of a bisection on a grid placed at random, as a lab's would be.
Each fit runs in one process (workers=1 inside); --workers sets how many fits run at once. With --out,
each plant's fits go to DIR/contact_PLANT_Kskids[_random_grid].csv one row per fit as it ends (its wall
and CPU time, and the machine's 1-minute load average when it ended), and a rerun with the same --out
resumes where it stopped; --summary DIR prints the table of the rows written so far without fitting.
"""

import argparse
import csv
import dataclasses
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from stickskid_ctrl import (IdentifiabilityError, Parameters, Sawtooth, SkidRecord, StepData,  # noqa: E402
                            identify_contact, step_map, with_layer_frequencies)
from stickskid_ctrl.campaign import run_campaign  # noqa: E402

PLANTS = {
    "dynamic": Parameters.dynamic(),
    # a layer not tuned to the drive: neither resonance period divides the 2 us fall time
    "untuned": with_layer_frequencies(Parameters.dynamic(), 640e3, 0.03, 410e3, 0.03),
}
AMPLITUDES = np.linspace(0.0, 150.0, 31)
FREQUENCIES = (1000.0, 5000.0, 9800.0)
FIT = ("mu_s", "mu_c", "q33")
RECORD_DRIVE = Sawtooth(amplitude=150.0, frequency=9800.0)
RECORD_RATE, RECORD_NOISE = 1e8, 3e-13


def prior_of(truth):
    return dataclasses.replace(truth, mu_s=1.3 * truth.mu_s, mu_c=0.7 * truth.mu_c, q33=0.7 * truth.q33)


def measured(m, clean, seed, exact=None):
    """The map with 2 % noise per step and the record with its noise, seeded.

    With `exact` (each curve's threshold, V, to 5 mV), the thresholds are those of a bisection to the
    map's resolution on a grid placed at random for this seed: the smallest grid amplitude above each.
    """
    data = StepData.from_map(m, noise=0.02, seed=seed)
    noise = RECORD_NOISE * np.random.default_rng([seed, 1]).standard_normal(clean.t.size)
    data = dataclasses.replace(data, skid_record=dataclasses.replace(clean, position=clean.position + noise))
    if exact is None:
        return data
    res = m.resolution
    offset = np.random.default_rng([seed, 2]).uniform(0.0, res)
    return dataclasses.replace(data, thresholds=[dict(t, amplitude=float(offset + res * np.ceil((x - offset) / res)))
                                                 for t, x in zip(data.thresholds, exact)])


def fit_task(item, rng):
    truth, m, clean, seed, exact = item
    data = measured(m, clean, seed, exact)
    t, cpu = time.perf_counter(), time.process_time()
    res = identify_contact(data, prior_of(truth), fit=FIT, workers=1)
    row = {"fit_time": time.perf_counter() - t, "fit_cpu": time.process_time() - cpu,
           "load_1min": os.getloadavg()[0], "success": res.success, "chi2": res.chi2, "nfev": res.nfev}
    for n in FIT:
        e = res.estimates[n]
        row[f"{n}_error"] = e.value / getattr(truth, n) - 1
        row[f"{n}_rel_se"] = e.stderr / e.value
        row[f"{n}_covered"] = e.covers(getattr(truth, n))
    return row


def summary(name, rows):
    """Print the errors, coverages, chi2 and fit times of the fits in `rows` (dicts as fit_task returns)."""
    if not rows:
        print(f"{name}: no fits yet")
        return
    ok = np.array([bool(r["success"]) for r in rows])
    print(f"{name}: {len(rows)} seeds")
    for n in FIT:
        err = np.abs([r[f"{n}_error"] for r in rows])
        cov = np.array([bool(r[f"{n}_covered"]) for r in rows])
        rel_se = np.array([r[f"{n}_rel_se"] for r in rows])
        z = np.array([r[f"{n}_error"] for r in rows]) / rel_se  # error in standard errors: N(0, 1) if honest
        print(f"  {n}: |error| median {100 * np.median(err):.3g} %, worst {100 * err.max():.3g} %, "
              f"within 5 %: {np.sum(err < 0.05)}/{err.size}; 95 % coverage {cov.sum()}/{cov.size} "
              f"({100 * cov.mean():.0f} %); median relative se {100 * np.median(rel_se):.3g} %; "
              f"error / se: mean {z.mean():+.2f}, sd {z.std(ddof=1) if z.size > 1 else np.nan:.2f}")
    wall, cpu = [np.array([r[k] for r in rows]) for k in ("fit_time", "fit_cpu")]
    load = np.array([r["load_1min"] for r in rows])
    print(f"  {ok.sum()}/{ok.size} fits `success`, chi2/dof median {np.median([r['chi2'] for r in rows]):.3g}, "
          f"worst {max(r['chi2'] for r in rows):.3g}; map evaluations median {np.median([r['nfev'] for r in rows]):.0f}, "
          f"worst {max(r['nfev'] for r in rows)}")
    print(f"  fit time: wall median {np.median(wall):.1f} s, worst {wall.max():.1f} s; CPU median "
          f"{np.median(cpu):.1f} s, worst {cpu.max():.1f} s; 1-minute load average at the fits' ends "
          f"{load.min():.1f}-{load.max():.1f} (median {np.median(load):.1f}) on {os.cpu_count()} cores", flush=True)


def read_rows(path):
    """The fits written so far to a campaign CSV, as dicts of numbers and bools."""
    def value(text):
        if text in ("True", "False"):
            return text == "True"
        try:
            return float(text)
        except ValueError:
            return text
    with open(path, newline="") as fh:
        return [{k: value(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def csv_name(plant, a):
    """The file of a plant's fits in the run's folder, named by the record's length and the thresholds' grid."""
    return f"contact_{plant}_{a.skids}skids{'_random_grid' if a.random_grid else ''}.csv"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", default="dynamic,untuned")
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--skids", type=int, default=4, help="skids (periods) in the skid record")
    ap.add_argument("--random-grid", action="store_true",
                    help="thresholds bisected on a grid placed at random per seed (default: the map's, in every seed)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None, help="folder for one CSV of runs per plant (resumable)")
    ap.add_argument("--summary", default=None, help="folder of a run: print its table so far, fit nothing")
    a = ap.parse_args()
    if a.summary is not None:
        for name in a.plants.split(","):
            path = Path(a.summary) / csv_name(name, a)
            summary(name, read_rows(path) if path.exists() else [])
        return
    for name in a.plants.split(","):
        truth = PLANTS[name]
        t = time.perf_counter()
        m = step_map(truth, "linear", AMPLITUDES, FREQUENCIES, workers=1, progress=False)
        print(f"{name}: map of {m.mean.size} points in {time.perf_counter() - t:.1f} s; thresholds "
              f"{np.round(m.threshold.ravel(), 2).tolist()} V", flush=True)
        clean = SkidRecord.simulate(truth, "linear", RECORD_DRIVE, periods=a.skids, sample_rate=RECORD_RATE,
                                    noise_std=RECORD_NOISE, seed=0)
        clean = dataclasses.replace(clean, position=clean.predict(truth))
        try:
            identify_contact(StepData.from_map(m, noise=0.02, seed=0), prior_of(truth), fit=("mu_s", "mu_c"),
                             workers=1)
            print("  mu_c NOT refused without the record")
        except IdentifiabilityError as err:
            msg = str(err)
            print(f"  mu_c refused without the record: ...{msg[msg.index('to fix `mu_c`'):][:200]}...")
        out = None if a.out is None else Path(a.out) / csv_name(name, a)
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
        exact = None
        if a.random_grid:  # each curve's threshold to 5 mV (the smallest amplitude found to step, less half of it)
            fine = step_map(truth, "linear", AMPLITUDES, FREQUENCIES, workers=1, progress=False, resolution=0.005)
            exact = [t["amplitude"] - 0.0025 for t in fine.threshold_rows()]
        rows = run_campaign(fit_task, [(truth, m, clean, s, exact) for s in range(a.seeds)], workers=a.workers, out=out,
                            resume=out is not None and out.exists())
        summary(name, rows)


if __name__ == "__main__":
    main()
