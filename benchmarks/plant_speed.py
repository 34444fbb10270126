"""Benchmark: drive periods simulated per wall-clock second.

Simulates 1000 periods of the default Sawtooth (150 V, 9800 Hz) with
Parameters.dynamic() in linear mode at the default accuracy (rtol = 1e-6,
at which tightening tenfold changes the steps by < 0.1 %), on one core, and
prints periods per second and the real-time factor (simulated time / wall
time; real time is 9800 periods per second). Also times the quasi-static
paper set and the all-Runge-Kutta stick solver for comparison.

    python benchmarks/plant_speed.py [--periods 1000] [--repeat 3]
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from stickskid_ctrl import Parameters, Sawtooth, simulate  # noqa: E402


def bench(params, mode, periods, repeat, **kw):
    d = Sawtooth()
    simulate(params, d, mode, 2 * d.period, **kw)  # compile / warm up
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        r = simulate(params, d, mode, periods * d.period, **kw)
        best = min(best, time.perf_counter() - t)
    assert r.success, r.message
    return periods / best, r


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    cases = [
        ("dynamic set, linear mode (the benchmark)", Parameters.dynamic(), "linear", {}),
        ("dynamic set, angular mode", Parameters.dynamic(), "angular", {}),
        ("dynamic set, linear, coarse output (sample_time 10 us)", Parameters.dynamic(), "linear",
         {"sample_time": 1e-5}),
        ("paper set (quasi-static, 12 MHz ringing), linear", Parameters.paper(), "linear", {}),
        ("dynamic set, linear, stick_solver='rk'", Parameters.dynamic(), "linear", {"stick_solver": "rk"}),
    ]
    for label, p, mode, kw in cases:
        n = a.periods if kw.get("stick_solver") != "rk" else max(a.periods // 5, 10)
        rate, r = bench(p, mode, n, a.repeat, **kw)
        print(f"{label}: {rate:8.0f} periods/s, real-time factor {rate / 9800:.3f} "
              f"({n} periods, mean step {r.period_displacement.mean():.4g} {r.position_unit}, "
              f"{r.n_switches / n:.2f} switches/period, {r.stats['nfev'] / n:.0f} f-evals/period)")


if __name__ == "__main__":
    main()
