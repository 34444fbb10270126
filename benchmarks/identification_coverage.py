"""Coverage of identify_piezo's 95 % intervals over 50 noise seeds, and fit times.

For each experiment below, the same truth is measured 50 times with fresh
sensor noise (seeds 0..49) and identified from the quasi-static paper prior
(so nothing of the truth's layer leaks into the start). Printed per
experiment: the share of seeds whose 95 % interval holds the true a1, b1,
a2, b2 (a calibrated interval gives about 95 %; the binomial spread over 50
seeds is about +-3 %, and 43/50 happens about once in 80 campaigns), the
standardised errors ln(estimate / truth) / se (mean 0, standard deviation 1
when the intervals are right), the largest relative error of the layer's natural
frequencies and damping ratios, and the wall time of one fit (mean, max).

Run: ``python benchmarks/identification_coverage.py [--seeds 50]``.
"""

import argparse
import time

import numpy as np

from stickskid_ctrl import Parameters
from stickskid_ctrl.ident.experiment import Excitation, Experiment, simulate_experiment, with_layer_frequencies
from stickskid_ctrl.ident.identify import identify_piezo

NAMES = ("a1", "b1", "a2", "b2")


def campaign(label, truth, experiment, seeds):
    (f1, z1), (f2, z2) = truth.layer_frequencies()
    covered, errors, zs, fit_times, sim_times, failed = [], [], [], [], [], 0
    for seed in range(seeds):
        w = time.perf_counter()
        rec = simulate_experiment(truth, experiment, seed=seed)
        sim_times.append(time.perf_counter() - w)
        res = identify_piezo(rec, Parameters.paper())
        fit_times.append(res.fit_time)
        failed += not res.success
        c = res.covers(truth)
        covered.append([c[k] for k in NAMES])
        # standardised error of ln(value): about N(0, 1) when the intervals are right
        est = res.estimates
        zs.append([np.log(est[k].value / getattr(truth, k)) / (est[k].stderr / est[k].value) for k in NAMES])
        (g1, y1), (g2, y2) = res.params.layer_frequencies()
        errors.append([g1 / f1 - 1, y1 / z1 - 1, g2 / f2 - 1, y2 / z2 - 1])
    cov = 100 * np.mean(covered, axis=0)
    err = 100 * np.max(np.abs(errors), axis=0)
    print(f"\n{label}  ({rec.t.size} samples of {', '.join(rec.signal_names)} at {rec.sample_rate / 1e6:g} MHz)")
    print("  coverage of the 95 % intervals: " + ", ".join(f"{k} {v:.0f} %" for k, v in zip(NAMES, cov)))
    z = np.asarray(zs)
    print("  standardised errors (mean, std; 0 and 1 if calibrated): "
          + ", ".join(f"{k} {m:+.2f} {s:.2f}" for k, m, s in zip(NAMES, z.mean(axis=0), z.std(axis=0))))
    print(f"  largest error: f1 {err[0]:.2g} %, zeta1 {err[1]:.2g} %, f2 {err[2]:.2g} %, zeta2 {err[3]:.2g} %")
    print(f"  fit time: mean {np.mean(fit_times):.3f} s, max {np.max(fit_times):.3f} s; "
          f"simulating the record: mean {np.mean(sim_times):.2f} s; fits flagged unsuccessful: {failed}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    n = ap.parse_args().seeds
    dyn = Parameters.dynamic()
    other = with_layer_frequencies(dyn, 750e3, 0.01, 320e3, 0.008)
    free = Experiment()
    campaign("free actuator, 10 V multisine, 1 % noise, dynamic set", dyn, free, n)
    campaign("free actuator, 10 V multisine, 5 % noise, dynamic set", dyn, Experiment(noise=0.05), n)
    campaign("free actuator, 10 V PRBS, 1 % noise, 750 kHz / 320 kHz set", other,
             Experiment(excitation=Excitation("prbs", f_max=2.5e6)), n)
    campaign("rolling in stick (linear), 0.05 V chirp, 1 % noise, dynamic set, dz and x", dyn,
             Experiment(condition="stick", excitation=Excitation("chirp", amplitude=0.05), signals=("dz", "x")), n)


if __name__ == "__main__":
    main()
