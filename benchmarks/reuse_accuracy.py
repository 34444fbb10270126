"""Accuracy of reused skids: runs with ``reuse_skids=True`` and ``False`` against a reference 1000 times tighter.

For the dynamic set, the paper set and `--plants` plants drawn from the wide
box (``closed_loop_campaign.wide_plant``, seeded), in both modes, `--periods`
periods of the default sawtooth at rtol 1e-6 are run three ways: with skids
reused (the default), with every skid integrated, and with every skid
integrated at rtol 1e-9 (the reference). Printed per case: the skids
reused, the largest error of each run's position against the reference
over all samples (relative to the largest period step), their ratio, and
whether the two runs have the same sequence of events::

    python benchmarks/reuse_accuracy.py [--periods 40] [--plants 12] [--seed 7]

A ratio near 1 says that copying a recorded skid whose onset matches within
the key's tolerance (``sim._memo.KAPPA`` of the error scale) costs nothing in
accuracy against what the integrator itself commits.
"""

import argparse
import os
import sys

import numpy as np

from stickskid_ctrl import Parameters, Sawtooth, simulate

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from closed_loop_campaign import wide_plant  # noqa: E402 - the wide box, drawn as the campaign draws it


def case(p, mode, periods):
    """(skids reused, switches, error without reuse, error with reuse, same events) of one plant and mode;
    None when a run fails."""
    d = Sawtooth()
    t_end = periods * d.period
    fresh = simulate(p, d, mode, t_end, reuse_skids=False)
    reused = simulate(p, d, mode, t_end)
    ref = simulate(p, d, mode, t_end, reuse_skids=False, rtol=1e-9)
    if not (fresh.success and reused.success and ref.success):
        return None
    step = max(np.max(np.abs(fresh.period_displacement)), 1e-300)
    e_fresh = np.max(np.abs(fresh.position - ref.position)) / step
    e_reused = np.max(np.abs(reused.position - ref.position)) / step
    same = bool(np.array_equal(reused.switch_kind, fresh.switch_kind))
    return reused.stats["n_reused_skids"], fresh.n_switches, e_fresh, e_reused, same


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=40)
    ap.add_argument("--plants", type=int, default=12, help="plants drawn from the wide box")
    ap.add_argument("--seed", type=int, default=7, help="plant i is drawn with default_rng([seed, i])")
    a = ap.parse_args()
    plants = [("dynamic", Parameters.dynamic()), ("paper", Parameters.paper())]
    plants += [(f"wide {i}", wide_plant(np.random.default_rng([a.seed, i]))) for i in range(a.plants)]
    print(f"{'plant':8s} {'mode':7s} {'reused':>6s} {'switches':>8s} {'error, integrated':>17s} "
          f"{'error, reused':>13s} {'ratio':>6s} same events")
    worst = 0.0
    for name, p in plants:
        for mode in ("linear", "angular"):
            c = case(p, mode, a.periods)
            if c is None:
                print(f"{name:8s} {mode:7s} (a run fails)")
                continue
            n_reused, n_sw, e_fresh, e_reused, same = c
            ratio = e_reused / e_fresh if e_fresh > 0 else (1.0 if e_reused == 0 else np.inf)
            worst = max(worst, ratio)
            print(f"{name:8s} {mode:7s} {n_reused:6d} {n_sw:8d} {e_fresh:17.3g} {e_reused:13.3g} {ratio:6.2f} {same}",
                  flush=True)
    print(f"largest ratio {worst:.3g} (errors relative to the largest period step)")


if __name__ == "__main__":
    main()
