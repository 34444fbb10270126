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
"""

import argparse
import dataclasses
import functools
import time

import numpy as np

from stickskid_ctrl import Parameters
from stickskid_ctrl.campaign import run_campaign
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


@functools.cache
def _controller(model):
    """The controller designed on the model, once per process."""
    return PositioningController(model)


def campaign(n, seed, verbose, **runner):
    """n random targets, each run on the nominal and on a perturbed plant; rows grouped by kind."""
    rng = np.random.default_rng(seed)
    targets = [(rng.uniform(-10e-6, 10e-6), rng.uniform(-1e-3, 1e-3)) for _ in range(n)]
    items = [(kind, target) for target in targets for kind in ("nominal", "perturbed")]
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
    print(f"closed-loop real-time factor (per core): {a[:, 5].sum() / a[:, 6].sum():.1f} x slower than real time "
          f"({a[:, 5].sum():.1f} s of wall time for {a[:, 6].sum() * 1e3:.0f} ms simulated)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", type=int, default=100, help="random targets, each run nominal and perturbed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verbose", action="store_true", help="one line per run")
    ap.add_argument("--workers", type=int, default=None, help="local worker processes (default: every core)")
    ap.add_argument("--scheduler", default=None, help="a Dask scheduler's address, tcp://host:8786, instead")
    ap.add_argument("--out", default=None, help="CSV file, one row per run as runs finish")
    ap.add_argument("--resume", action="store_true", help="keep the runs already in --out, run the others")
    args = ap.parse_args()
    start = time.perf_counter()
    rows, refused = campaign(args.targets, args.seed, args.verbose, workers=args.workers,
                             scheduler=args.scheduler, out=args.out, resume=args.resume)
    report(rows, refused)
    for i, msg in refused:
        print(f"  refused target {i}: {msg}")
    print(f"campaign wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
