"""Closed-loop campaign: random targets on the nominal plant and on perturbed plants.

For each of ``--targets`` random targets (x uniform in +-10 um, theta in
+-1 mrad) the default :class:`~stickskid_ctrl.positioning.controller.PositioningController`
(designed on ``Parameters.dynamic()``) brings the hybrid plant there, once on
the nominal plant and once on a plant perturbed within N +-30 %, mu_s and
mu_c +-20 %, q33 +-10 % (uniform), each run with its own sensor seed. A run
succeeds when its true final errors are within 1 nm and 0.1 urad and it
settles within 1.2 x the time of its steps at full frequency + 5 ms.
Perturbed plants on which a mode is not reachable (the stick travel does not
cover the smallest reliable step) are refused by the loop; they are counted
apart.

Prints the success rate, worst and median final errors and settling times
(also relative to the budget) and the closed-loop real-time factor (wall
time / simulated time).

Each move is a run of :func:`stickskid_ctrl.campaign.run_campaign`, seeded
from (seed, run index): the results are the same on one worker, on every
core (the default) or on a Dask cluster (``--scheduler``).

    python benchmarks/closed_loop_campaign.py [--targets 100] [--seed 0] [--workers N]
        [--scheduler tcp://host:8786] [--out runs.csv [--resume]]

``--box wide`` draws ``--plants`` random plants instead (seeded): the layer's
transversal resonance f1 in 200 kHz-1.2 MHz, f2/f1 in 0.4-0.9, damping
ratios in 0.01-0.1, sigma1 log-uniform in 0.3-300 s/m, N from 0.5x to 3x
the dynamic set's, q31 in 0.5-1, and for half of them another geometry
(hemisphere radius x0.6-1.6, spindle radius x0.5-2, electrode radius and
layer thickness x0.7-1.5, mass and inertias from them). For each it decides
from simulation alone whether the plant steps (the default sawtooth, both
directions, both modes: the positions mid-ramp of periods 4-10 advance in
the drive's direction by steps within 10 % of each other), designs the
controller on the draw (its drive from :func:`design_drive`), runs it on the
draw perturbed by N +-30 %, mu +-20 %, q33 +-10 % to a target in
+-10 um x +-1 mrad, and prints plants drawn, steppable, accepted, refused by
reason, false refusals (steppable and refused for a reason other than a
stick travel short of the smallest step), runs within tolerance, worst
errors and settling against the budget.

    python benchmarks/closed_loop_campaign.py --box wide [--plants 200] [--seed 0] [--out wide.csv]

``--only 22 74`` runs those plants of the wide campaign alone (the same draws,
targets and sensor seeds as in the whole campaign), one line each.
"""

import argparse
import dataclasses
import time

import numpy as np

from stickskid_ctrl import Parameters, Sawtooth, simulate
from stickskid_ctrl.campaign import run_campaign
from stickskid_ctrl.ident.experiment import with_layer_frequencies
from stickskid_ctrl.positioning.closed_loop import perturbed, run_closed_loop
from stickskid_ctrl.positioning.controller import PositioningController


def one_run(item, rng):
    """One closed-loop move (a campaign task): item = (kind, target); rng draws the plant and sensor noise."""
    kind, target = item
    model = Parameters.dynamic()
    ctl = _controller(model)
    plant = perturbed(model, rng) if kind == "perturbed" else model
    sensor = dataclasses.replace(ctl.sensor, seed=int(rng.integers(2**31)))
    row = {"kind": kind, "target_x": target[0], "target_theta": target[1], "refused": "", "ok": None,
           "error_x": None, "error_theta": None, "settling_time": None, "settling_ratio": None,
           "wall_time": None, "t_end": None, "message": ""}
    try:
        r = run_closed_loop(plant, ctl, target=target, sensor=sensor)
    except ValueError as exc:
        return {**row, "refused": str(exc)}
    ok = r.success and r.reached and r.settling_time <= r.settling_budget
    return {**row, "ok": bool(ok), "error_x": float(r.final_error[0]), "error_theta": float(r.final_error[1]),
            "settling_time": float(r.settling_time), "settling_ratio": float(r.settling_time / r.settling_budget),
            "wall_time": float(r.wall_time), "t_end": float(r.t_end), "message": r.message}


_CONTROLLERS = {}  # per process; a plain dict, not functools.cache: Dask ships this script's functions by value


def _controller(model):
    """The controller designed on the model, once per process."""
    if model not in _CONTROLLERS:
        _CONTROLLERS[model] = PositioningController(model)
    return _CONTROLLERS[model]


def campaign(n, seed, verbose, **runner):
    """n random targets, each run on the nominal and on a perturbed plant; rows grouped by kind."""
    rng = np.random.default_rng(seed)
    targets = [(rng.uniform(-10e-6, 10e-6), rng.uniform(-1e-3, 1e-3)) for _ in range(n)]
    items = [(kind, target) for target in targets for kind in ("nominal", "perturbed")]
    if runner.get("scheduler") is None:
        _controller(Parameters.dynamic())  # designed here once: forked workers inherit it
    runs = run_campaign(one_run, items, seed=seed, **runner)
    rows = {"nominal": [], "perturbed": []}
    refused = []
    for k, row in enumerate(runs):
        i, kind = k // 2, row["kind"]
        if row["refused"]:
            refused.append((i, row["refused"]))
            if verbose:
                print(f"{i:3d} {kind:9s} refused: {row['refused']}")
            continue
        rows[kind].append((row["ok"], abs(row["error_x"]), abs(row["error_theta"]), row["settling_time"],
                           row["settling_ratio"], row["wall_time"], row["t_end"]))
        if verbose or not row["ok"]:
            print(f"{i:3d} {kind:9s} target {row['target_x'] * 1e6:+7.3f} um {row['target_theta'] * 1e3:+7.4f} mrad: "
                  f"error {row['error_x'] * 1e9:+.3f} nm {row['error_theta'] * 1e6:+.4f} urad, "
                  f"settling {row['settling_time'] * 1e3:6.2f} ms / ratio {row['settling_ratio']:.3f}, "
                  f"{'ok' if row['ok'] else 'MISSED: ' + row['message']}", flush=True)
    return rows, refused


# ------------------------------------------------------------------ wide box
def wide_plant(rng):
    """A plant drawn from the wide box (see the module's notes)."""
    p = Parameters.dynamic()
    if rng.uniform() < 0.5:
        rs = p.rs * rng.uniform(0.6, 1.6)
        R = p.R * rng.uniform(0.5, 2.0)
        # same sapphire: m, J_C and J_O follow rs and R
        p = dataclasses.replace(p, rs=rs, R=R, ri=p.ri * rng.uniform(0.7, 1.5), e=p.e * rng.uniform(0.7, 1.5))
    f1 = rng.uniform(200e3, 1.2e6)
    f2 = f1 * rng.uniform(0.4, 0.9)
    z1, z2 = rng.uniform(0.01, 0.1, 2)
    p = dataclasses.replace(p, sigma1=float(np.exp(rng.uniform(np.log(0.3), np.log(300.0)))),
                            N=p.N * rng.uniform(0.5, 3.0), q31=rng.uniform(0.5, 1.0))
    return with_layer_frequencies(p, f1, z1, f2, z2)


def steps_uniformly(params):
    """The independent verdict: periods 4-10 of the default drive, read mid-ramp, step within 10 %."""
    for mode in ("linear", "angular"):
        for direction in (1, -1):
            d = Sawtooth(direction=direction)
            mid = d.ramp_time / 2 if direction == 1 else d.fall_time + d.lull + d.ramp_time / 2
            r = simulate(params, d, mode, 10 * d.period + mid + 1e-7, sample_time=d.period / 64)
            if not r.success:
                return False
            t = np.arange(3, 11) * d.period + mid
            i = np.minimum(np.searchsorted(r.t, t), r.t.size - 1)
            s = np.diff(r.position[i]) * direction
            if np.any(r.phase[i] != 0) or np.any(s <= 0) or (s.max() - s.min()) > 0.1 * s.max():
                return False
    return True


def wide_run(item, rng):
    """One wide-box plant (a campaign task): draw, verdict, controller on the draw, run on a perturbed copy."""
    draw = wide_plant(rng)
    target = (rng.uniform(-10e-6, 10e-6), rng.uniform(-1e-3, 1e-3))
    row = {"plant": item, "steppable": steps_uniformly(draw), "accepted": False, "refused": "", "ok": None,
           "error_x": None, "error_theta": None, "settling_ratio": None, "wall_time": None, "t_end": None,
           "message": "", "own_design": ""}
    try:
        ctl = PositioningController(draw)
    except ValueError as exc:
        return {**row, "refused": str(exc)}
    row["accepted"] = True
    plant = perturbed(draw, rng)
    sensor = dataclasses.replace(ctl.sensor, seed=int(rng.integers(2**31)))
    try:
        r = run_closed_loop(plant, ctl, target=target, sensor=sensor)
    except ValueError as exc:
        # the true reason: the perturbed plant with the controller's drive (run_closed_loop's check);
        # and whether a controller designed on the perturbed plant itself would take it
        try:
            PositioningController(plant)
            own = "accepted"
        except ValueError as exc2:
            own = f"refused, {_reason_kind(str(exc2))}"
        return {**row, "message": f"perturbed plant refused: {exc}", "own_design": own}
    ok = r.success and r.reached and r.settling_time <= r.settling_budget
    return {**row, "ok": bool(ok), "error_x": float(r.final_error[0]), "error_theta": float(r.final_error[1]),
            "settling_ratio": float(r.settling_time / r.settling_budget), "wall_time": float(r.wall_time),
            "t_end": float(r.t_end), "message": r.message}


def _reason_kind(text):
    for key in ("never re-sticks", "does NOT cover", "below the skid threshold", "still sliding",
                "against the drive", "spread", "impossible", "failed"):
        if key in text:
            return key
    return "other"


def wide_report(rows):
    n = len(rows)
    stepp = [r for r in rows if r["steppable"]]
    acc = [r for r in rows if r["accepted"]]
    print(f"plants drawn {n}; steppable (default drive, independent check) {len(stepp)}; accepted {len(acc)}")
    kinds = {}
    for r in rows:
        if r["refused"]:
            kinds.setdefault(_reason_kind(r["refused"]), []).append(r)
    for k, rs in sorted(kinds.items()):
        print(f"  refused, {k}: {len(rs)} (plants {[r['plant'] for r in rs]})")
    false = [r for r in stepp if r["refused"] and _reason_kind(r["refused"]) != "does NOT cover"]
    print(f"false refusals (steppable, refused for another reason than coverage): {len(false)}")
    for r in false:
        print(f"    plant {r['plant']}: {r['refused'][:300]}")
    ran = [r for r in acc if r["ok"] is not None]
    plant_refused = [r for r in acc if r["ok"] is None]
    print(f"runs: {len(ran)}; perturbed plant refused by the loop: {len(plant_refused)}")
    for r in plant_refused:
        print(f"    plant {r['plant']}: {_reason_kind(r['message'])}; designed on the perturbed plant itself: "
              f"{r.get('own_design') or '?'}; {r['message'][:240]}")
    if ran:
        ok = [r for r in ran if r["ok"]]
        ex = np.array([abs(r["error_x"]) for r in ran])
        et = np.array([abs(r["error_theta"]) for r in ran])
        sr = np.array([r["settling_ratio"] for r in ran])
        print(f"  within tolerance and budget: {len(ok)} / {len(ran)} ({100 * len(ok) / len(ran):.1f} %)")
        print(f"  worst true final |error|: x {ex.max() * 1e9:.3f} nm, theta {et.max() * 1e6:.4f} urad")
        print(f"  settling / budget: median {np.nanmedian(sr):.3f}, worst {np.nanmax(sr):.3f}")
        for r in ran:
            if not r["ok"]:
                print(f"    plant {r['plant']} MISSED: x {r['error_x'] * 1e9:+.3f} nm, theta "
                      f"{r['error_theta'] * 1e6:+.4f} urad, ratio {r['settling_ratio']:.3f}: {r['message']}")


def report(rows, refused):
    allrows = []
    for kind, rs in rows.items():
        if not rs:
            continue
        allrows += rs
        a = np.array(rs, dtype=float)
        print(f"\n{kind}: {len(rs)} runs, success {100 * a[:, 0].mean():.1f} %")
        print(f"  final |error| x:     median {np.median(a[:, 1]) * 1e9:.3f} nm, worst {a[:, 1].max() * 1e9:.3f} nm"
              "  (tolerance 1 nm)")
        print(f"  final |error| theta: median {np.median(a[:, 2]) * 1e6:.4f} urad, "
              f"worst {a[:, 2].max() * 1e6:.4f} urad  (tolerance 0.1 urad)")
        print(f"  settling time:       median {np.median(a[:, 3]) * 1e3:.2f} ms, "
              f"worst {np.nanmax(a[:, 3]) * 1e3:.2f} ms")
        print(f"  settling / budget:   median {np.median(a[:, 4]):.3f}, worst {np.nanmax(a[:, 4]):.3f}"
              "  (budget 1.2 x steps at full frequency + 5 ms)")
    a = np.array(allrows, dtype=float)
    print(f"\nall: {len(allrows)} runs, success {100 * a[:, 0].mean():.1f} %; refused (not reachable): {len(refused)}")
    print(f"closed-loop real-time factor (wall time / simulated time, per core; under 1: faster than the device): "
          f"{a[:, 5].sum() / a[:, 6].sum():.2f} ({a[:, 5].sum():.1f} s of wall time for {a[:, 6].sum() * 1e3:.0f} ms "
          "simulated)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", type=int, default=100, help="random targets, each run nominal and perturbed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verbose", action="store_true", help="one line per run")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: every core)")
    ap.add_argument("--scheduler", default=None, help="a Dask scheduler's address, tcp://host:8786, instead")
    ap.add_argument("--out", default=None, help="CSV file, one row per run as runs finish")
    ap.add_argument("--resume", action="store_true", help="keep the runs already in --out, run the others")
    ap.add_argument("--box", choices=("narrow", "wide"), default="narrow",
                    help="narrow: the dynamic set and its perturbations; wide: random plants of the wide box")
    ap.add_argument("--plants", type=int, default=200, help="plants drawn with --box wide")
    ap.add_argument("--only", type=int, nargs="+", default=None,
                    help="with --box wide: run these plant indices only, in this process, one line each")
    args = ap.parse_args()
    start = time.perf_counter()
    if args.box == "wide" and args.only:
        rows = []
        for i in args.only:  # run i of the whole campaign: its rng is default_rng([seed, i])
            rows.append(wide_run(i, np.random.default_rng([args.seed, i])))
            print(rows[-1], flush=True)
        wide_report(rows)
        return
    if args.box == "wide":
        rows = run_campaign(wide_run, list(range(args.plants)), seed=args.seed, workers=args.workers,
                            scheduler=args.scheduler, out=args.out, resume=args.resume)
        wide_report(rows)
        print(f"campaign wall time {time.perf_counter() - start:.0f} s")
        return
    rows, refused = campaign(args.targets, args.seed, args.verbose, workers=args.workers,
                             scheduler=args.scheduler, out=args.out, resume=args.resume)
    report(rows, refused)
    for i, msg in refused:
        print(f"  refused target {i}: {msg}")
    print(f"campaign wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
