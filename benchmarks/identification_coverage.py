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

The lab part (``--part lab``) measures the fit on records with what a lab
log adds, each nuisance alone and all together, drawn per run from the
ranges a lab meets: an offset up to 10 % and a drift up to 5 % of the
signal's range, a delay of 0.1-1 us, a first-order sensor of 2-5 times the
fastest resonance, AR(1) noise with a pole of 0.9-0.98 at 1-5 %, and a log
that starts 0.05-0.5 ms into the drive; on two layers tuned to nothing, from
the paper prior with every nuisance left to detection. Printed per case:
the largest error of f and zeta, the share of runs whose 95 % interval holds
the true f1, zeta1, f2, zeta2, the share of fits that report success, and
the fit time. The runs go through :func:`stickskid_ctrl.campaign.run_campaign`
(``--workers``, ``--out`` CSV one row per run, ``--resume``).

Run: ``python benchmarks/identification_coverage.py [--seeds 50] [--part clean|lab|all]
[--cases delay,all] [--workers N] [--out lab.csv] [--resume]``; ``--summary a.csv b.csv
[--markdown]`` prints the lab table of runs already made (a campaign run in pieces, case by
case), with ``--markdown`` also as the tables of docs/benchmarks.md and README.
"""

import argparse
import csv
import os
import time

# one BLAS thread per process (the workers are the parallelism): the trust-region's SVDs of
# the Jacobian, 1 ms alone, wait 0.3 s for their threads on a loaded machine
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from stickskid_ctrl import Parameters  # noqa: E402
from stickskid_ctrl.campaign import run_campaign  # noqa: E402
from stickskid_ctrl.ident.experiment import (Excitation, Experiment, simulate_experiment,  # noqa: E402
                                             with_layer_frequencies)
from stickskid_ctrl.ident.identify import identify_piezo  # noqa: E402
from stickskid_ctrl.ident.nuisance import Sensor  # noqa: E402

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


# two layers tuned to nothing (neither is a set the package ships)
LAB_LAYERS = {
    "640/410 kHz, zeta 0.03": (640e3, 0.03, 410e3, 0.03),
    "870/280 kHz, zeta 0.012/0.02": (870e3, 0.012, 280e3, 0.02),
}
LAB_CASES = ("none", "start anywhere", "offset and drift", "delay", "sensor bandwidth", "AR(1) noise", "all")
QUANTITIES = ("f1", "zeta1", "f2", "zeta2")


def lab_experiment(case, f_fast, rng):
    """The Experiment of one lab run: the nuisances of `case`, drawn from their ranges."""
    every = case == "all"
    sensor, exp = {}, {}
    if every or case == "start anywhere":
        exp["log_start"] = float(rng.uniform(0.05e-3, 0.5e-3))
    if every or case == "offset and drift":
        sensor.update(offset=float(rng.uniform(-0.1, 0.1)), drift=float(rng.uniform(-0.05, 0.05)))
    if every or case == "delay":
        sensor["delay"] = float(rng.uniform(0.1e-6, 1e-6))
    if every or case == "sensor bandwidth":
        sensor["bandwidth"] = float(rng.uniform(2, 5) * f_fast)
    if every or case == "AR(1) noise":
        sensor["noise_pole"] = float(rng.uniform(0.9, 0.98))
        exp["noise"] = float(rng.uniform(0.01, 0.05))
    return Experiment(sensor=Sensor(**sensor), **exp)


def lab_run(item, rng):
    """One lab run (a run_campaign task): simulate the record, fit it from the paper prior.

    The run draws from its own generator, of (layer, case, seed) (`rng`, of
    its place in the list, is not used): a case run alone (``--cases``)
    gives the rows it has in the whole campaign."""
    layer, case, seed = item
    rng = np.random.default_rng([11, list(LAB_LAYERS).index(layer), LAB_CASES.index(case), seed])
    truth = with_layer_frequencies(Parameters.dynamic(), *LAB_LAYERS[layer])
    truth_fz = np.ravel(truth.layer_frequencies())
    exp = lab_experiment(case, max(truth_fz[0], truth_fz[2]), rng)
    rec = simulate_experiment(truth, exp, seed=int(rng.integers(2**31)))
    row = {"layer": layer, "case": case, "run": seed}
    try:
        res = identify_piezo(rec, Parameters.paper())
    except ValueError as err:  # a refusal: counted as a failure, its reason kept
        row.update({f"{c}_{k}": float("nan") for c in ("err", "z") for k in QUANTITIES})
        row.update({f"cov_{k}": False for k in QUANTITIES})
        row.update(success=False, fit_time=float("nan"), model="refused", message=str(err)[:120])
        return row
    cov = res.covers(truth)
    est = np.ravel(res.params.layer_frequencies())
    row.update({f"err_{k}": float(e / t - 1) for k, e, t in zip(QUANTITIES, est, truth_fz)})
    # standardised error of ln(value): about N(0, 1) when the intervals are right
    row.update({f"z_{k}": float(np.log(e / t) * res.estimates[k].value / res.estimates[k].stderr)
                for k, e, t in zip(QUANTITIES, est, truth_fz)})
    row.update({f"cov_{k}": bool(cov[k]) for k in QUANTITIES})
    row.update(success=bool(res.success), fit_time=float(res.fit_time),
               model=";".join(f"{k}={v}" for k, v in res.model.items()), message=res.message[:120])
    return row


def lab_campaign(seeds, cases, workers, out, resume):
    # seed by seed, so that an interrupted campaign (--resume) has every case equally far
    items = [(layer, case, s) for s in range(seeds) for layer in LAB_LAYERS for case in cases]
    rows = run_campaign(lab_run, items, seed=11, workers=workers, out=out, resume=resume)
    lab_summary(rows, seeds)


def lab_summary(rows, seeds):
    """Print the lab table from the rows of lab_run (or of its CSVs)."""
    print(f"\nlab records, {seeds} seeds per case asked, paper prior, every nuisance left to detection")
    print(f"{'layer':<30} {'case':<18} {'runs':>4} {'max |err| f1 f2 %':>18} {'zeta1 zeta2 %':>14} "
          f"{'coverage f1 z1 f2 z2 %':>24} {'success %':>9} {'fit s (mean, max)':>18}")
    for layer in LAB_LAYERS:
        for case in LAB_CASES:
            sel = [r for r in rows if r["layer"] == layer and r["case"] == case]
            if not sel:
                continue
            err = {k: 100 * max(abs(float(r[f"err_{k}"])) if r["model"] != "refused" else np.inf for r in sel)
                   for k in QUANTITIES}
            cov = {k: 100 * np.mean([str(r[f"cov_{k}"]) == "True" for r in sel]) for k in QUANTITIES}
            ok = 100 * np.mean([str(r["success"]) == "True" for r in sel])
            t = [float(r["fit_time"]) for r in sel if r["model"] != "refused"] or [np.nan]
            print(f"{layer:<30} {case:<18} {len(sel):4d} {err['f1']:8.3f} {err['f2']:8.3f} {err['zeta1']:6.2f} "
                  f"{err['zeta2']:6.2f}  {cov['f1']:5.0f} {cov['zeta1']:4.0f} {cov['f2']:4.0f} {cov['zeta2']:4.0f}"
                  f"   {ok:7.0f}   {np.mean(t):7.2f} {np.max(t):7.2f}")
    for r in rows:
        if str(r["success"]) != "True":
            print(f"  not a success: {r['layer']}, {r['case']}, run {r.get('run', '?')}: {r['message']}")


def lab_markdown(rows):
    """The lab table in Markdown: per layer and case (the whole one), then per case over both layers."""
    def stats(sel):
        ok = [r for r in sel if r["model"] != "refused"]
        err = {k: (100 * max(abs(float(r[f"err_{k}"])) for r in ok) if len(ok) == len(sel) else np.inf)
               for k in QUANTITIES}
        cov = {k: 100 * np.mean([str(r[f"cov_{k}"]) == "True" for r in sel]) for k in QUANTITIES}
        succ = sum(str(r["success"]) == "True" for r in sel)
        t = np.mean([float(r["fit_time"]) for r in ok]) if ok else np.nan
        return err, cov, succ, t

    print("\n| layer | case | runs | worst error f1, f2 | worst error ζ1, ζ2 | coverage f1, ζ1, f2, ζ2 | success | fit (mean) |")
    print("|---|---|---|---|---|---|---|---|")
    for layer in LAB_LAYERS:
        for case in LAB_CASES:
            sel = [r for r in rows if r["layer"] == layer and r["case"] == case]
            if sel:
                err, cov, succ, t = stats(sel)
                print(f"| {layer} | {case} | {len(sel)} | {err['f1']:.3f}, {err['f2']:.3f} % | {err['zeta1']:.2f}, "
                      f"{err['zeta2']:.2f} % | {cov['f1']:.0f}, {cov['zeta1']:.0f}, {cov['f2']:.0f}, "
                      f"{cov['zeta2']:.0f} % | {succ}/{len(sel)} | {t:.1f} s |")
    print("\n| case | runs (seeds x layers) | worst error f / ζ | lowest coverage f / ζ | success |")
    print("|---|---|---|---|---|")
    for case in LAB_CASES:
        sel = [r for r in rows if r["case"] == case]
        if sel:
            parts = [stats([r for r in sel if r["layer"] == layer]) for layer in LAB_LAYERS]
            ef = max(max(p[0]["f1"], p[0]["f2"]) for p in parts)
            ez = max(max(p[0]["zeta1"], p[0]["zeta2"]) for p in parts)
            cf = min(min(p[1]["f1"], p[1]["f2"]) for p in parts)
            cz = min(min(p[1]["zeta1"], p[1]["zeta2"]) for p in parts)
            succ = sum(p[2] for p in parts)
            print(f"| {case} | {len(sel)} | {ef:.3f} % / {ez:.2f} % | {cf:.0f} % / {cz:.0f} % | {succ}/{len(sel)} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--part", choices=("clean", "lab", "all"), default="all")
    ap.add_argument("--workers", type=int, default=None, help="worker processes of the lab part (default: every core)")
    ap.add_argument("--out", default=None, help="CSV of the lab runs, one row per run")
    ap.add_argument("--resume", action="store_true", help="keep the runs already in --out")
    ap.add_argument("--cases", default=",".join(LAB_CASES),
                    help=f"lab cases to run, comma-separated among: {', '.join(LAB_CASES)}")
    ap.add_argument("--summary", metavar="CSV", nargs="+", help="only print the lab table of CSVs of lab runs")
    ap.add_argument("--markdown", action="store_true", help="with --summary: also the tables in Markdown")
    args = ap.parse_args()
    n = args.seeds
    if args.summary:
        rows = []
        for path in args.summary:
            with open(path, newline="") as fh:
                rows += list(csv.DictReader(fh))
        lab_summary(rows, n)
        if args.markdown:
            lab_markdown(rows)
        return
    if args.part in ("clean", "all"):
        clean_campaigns(n)
    if args.part in ("lab", "all"):
        cases = [c.strip() for c in args.cases.split(",")]
        bad = [c for c in cases if c not in LAB_CASES]
        if bad:
            ap.error(f"--cases {bad} not among {LAB_CASES}")
        lab_campaign(n, cases, args.workers, args.out, args.resume)


def clean_campaigns(n):
    """The records as simulated (white noise, at rest, ideal sensors)."""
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
