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

    python benchmarks/closed_loop_campaign.py [--targets 100] [--seed 0]
"""

import argparse
import dataclasses
import time

import numpy as np

from stickskid_ctrl import Parameters
from stickskid_ctrl.positioning.closed_loop import perturbed, run_closed_loop
from stickskid_ctrl.positioning.controller import PositioningController


def campaign(n, seed, verbose):
    model = Parameters.dynamic()
    ctl = PositioningController(model)
    rng = np.random.default_rng(seed)
    rows = {"nominal": [], "perturbed": []}
    refused = []
    for i in range(n):
        target = (rng.uniform(-10e-6, 10e-6), rng.uniform(-1e-3, 1e-3))
        plant_p = perturbed(model, rng)
        for kind, plant in (("nominal", model), ("perturbed", plant_p)):
            sensor = dataclasses.replace(ctl.sensor, seed=int(rng.integers(2**31)))
            try:
                r = run_closed_loop(plant, ctl, target=target, sensor=sensor)
            except ValueError as exc:
                refused.append((i, str(exc)))
                if verbose:
                    print(f"{i:3d} {kind:9s} refused: {exc}")
                continue
            ok = r.success and r.reached and r.settling_time <= r.settling_budget
            rows[kind].append((ok, abs(r.final_error[0]), abs(r.final_error[1]), r.settling_time,
                               r.settling_time / r.settling_budget, r.wall_time, r.t_end))
            if verbose or not ok:
                print(f"{i:3d} {kind:9s} target {target[0] * 1e6:+7.3f} um {target[1] * 1e3:+7.4f} mrad: "
                      f"error {r.final_error[0] * 1e9:+.3f} nm {r.final_error[1] * 1e6:+.4f} urad, "
                      f"settling {r.settling_time * 1e3:6.2f} ms / budget {r.settling_budget * 1e3:6.2f} ms, "
                      f"{'ok' if ok else 'MISSED: ' + r.message}", flush=True)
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
    print(f"closed-loop real-time factor: {a[:, 5].sum() / a[:, 6].sum():.1f} x slower than real time "
          f"({a[:, 5].sum():.1f} s of wall time for {a[:, 6].sum() * 1e3:.0f} ms simulated)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--targets", type=int, default=100, help="random targets, each run nominal and perturbed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--verbose", action="store_true", help="one line per run")
    args = ap.parse_args()
    start = time.perf_counter()
    rows, refused = campaign(args.targets, args.seed, args.verbose)
    report(rows, refused)
    for i, msg in refused:
        print(f"  refused target {i}: {msg}")
    print(f"campaign wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
