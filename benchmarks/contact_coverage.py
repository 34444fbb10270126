"""Benchmark: the contact fitted from noisy step maps, over many noise seeds.

For each plant, the step map of the requirements (31 amplitudes 0..150 V x 1000, 5000, 9800 Hz x both
directions, linear mode) and a skid record (the position through 4 skids of 150 V at 9800 Hz, forward,
at 100 MHz) are computed once on the hybrid plant; each seed measures the map with 2 % Gaussian noise
on every period's step (StepData.from_map) and the record with 0.3 pm of white noise per sample, and
fits mu_s, mu_c and q33 from a prior 30 % off (mu_s x 1.3, q33 x 0.7, mu_c x 0.7). Reported: the
errors, the coverage of the 95 % intervals, chi2, the fit time, and that mu_c is refused without the
record (naming the rate it needs).

    python benchmarks/contact_coverage.py [--plants dynamic,untuned] [--seeds 50] [--workers 1] [--out DIR]

Each fit runs in one process (workers=1 inside); --workers sets how many fits run at once.
"""

import argparse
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


def measured(m, clean, seed):
    """The map with 2 % noise per step and the record with its noise, seeded."""
    data = StepData.from_map(m, noise=0.02, seed=seed)
    noise = RECORD_NOISE * np.random.default_rng([seed, 1]).standard_normal(clean.t.size)
    return dataclasses.replace(data, skid_record=dataclasses.replace(clean, position=clean.position + noise))


def fit_task(item, rng):
    truth, m, clean, seed = item
    data = measured(m, clean, seed)
    t = time.perf_counter()
    res = identify_contact(data, prior_of(truth), fit=FIT, workers=1)
    row = {"fit_time": time.perf_counter() - t, "success": res.success, "chi2": res.chi2, "nfev": res.nfev}
    for n in FIT:
        e = res.estimates[n]
        row[f"{n}_error"] = e.value / getattr(truth, n) - 1
        row[f"{n}_rel_se"] = e.stderr / e.value
        row[f"{n}_covered"] = e.covers(getattr(truth, n))
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--plants", default="dynamic,untuned")
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None, help="folder for one CSV of runs per plant (resumable)")
    a = ap.parse_args()
    for name in a.plants.split(","):
        truth = PLANTS[name]
        t = time.perf_counter()
        m = step_map(truth, "linear", AMPLITUDES, FREQUENCIES, workers=1, progress=False)
        print(f"{name}: map of {m.mean.size} points in {time.perf_counter() - t:.1f} s; thresholds "
              f"{np.round(m.threshold.ravel(), 2).tolist()} V", flush=True)
        clean = SkidRecord.simulate(truth, "linear", RECORD_DRIVE, periods=4, sample_rate=RECORD_RATE,
                                    noise_std=RECORD_NOISE, seed=0)
        clean = dataclasses.replace(clean, position=clean.predict(truth))
        try:
            identify_contact(StepData.from_map(m, noise=0.02, seed=0), prior_of(truth), fit=("mu_s", "mu_c"),
                             workers=1)
            print("  mu_c NOT refused without the record")
        except IdentifiabilityError as err:
            msg = str(err)
            print(f"  mu_c refused without the record: ...{msg[msg.index('to fix `mu_c`'):][:200]}...")
        out = None if a.out is None else Path(a.out) / f"contact_{name}.csv"
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
        rows = run_campaign(fit_task, [(truth, m, clean, s) for s in range(a.seeds)], workers=a.workers, out=out,
                            resume=out is not None and out.exists())
        ok = np.array([r["success"] for r in rows])
        for n in FIT:
            err = np.abs([r[f"{n}_error"] for r in rows])
            cov = np.mean([r[f"{n}_covered"] for r in rows])
            se = np.median([r[f"{n}_rel_se"] for r in rows])
            print(f"  {n}: |error| median {100 * np.median(err):.2f} %, worst {100 * err.max():.2f} %, "
                  f"within 5 %: {100 * np.mean(err < 0.05):.0f} %; 95 % coverage {100 * cov:.0f} %; "
                  f"median relative se {100 * se:.2f} %")
        times = [r["fit_time"] for r in rows]
        print(f"  {a.seeds} fits: {100 * ok.mean():.0f} % success, chi2/dof median "
              f"{np.median([r['chi2'] for r in rows]):.2f}; fit time median {np.median(times):.1f} s, "
              f"worst {max(times):.1f} s", flush=True)


if __name__ == "__main__":
    main()
