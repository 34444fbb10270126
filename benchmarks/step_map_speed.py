"""Benchmark: a data-sheet step map, its time and its thresholds against a fine bisection.

The map of the requirements: 31 amplitudes (0..150 V) x 3 frequencies (1000, 5000, 9800 Hz) x 2
directions, Parameters.dynamic(), one mode, six periods a point, thresholds bisected to 0.25 V.
Timed end to end (worker start-up included) with every core and with one; then every threshold
is checked against an independent bisection to 0.05 V on the hybrid plant (the same reliable-step
definition, started from a bracket of [1, 150] V, not from the map's grid).

    python benchmarks/step_map_speed.py [--mode linear] [--workers N] [--repeat 3]
"""

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from stickskid_ctrl import Parameters, step_map  # noqa: E402
from stickskid_ctrl.analysis.step_map import _threshold_task  # noqa: E402
from stickskid_ctrl.sim.drive import Sawtooth  # noqa: E402

AMPLITUDES = np.linspace(0.0, 150.0, 31)
FREQUENCIES = (1000.0, 5000.0, 9800.0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--mode", default="linear")
    ap.add_argument("--workers", type=int, default=None, help="default: every core")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    p = Parameters.dynamic()
    step_map(p, a.mode, [20.0], workers=1, progress=False)  # compile / load the numba cache
    for workers in (a.workers, 1):
        times = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            m = step_map(p, a.mode, AMPLITUDES, FREQUENCIES, workers=workers, progress=False)
            times.append(time.perf_counter() - t)
        label = "every core" if workers is None else f"{workers} worker(s)"
        print(f"{a.mode}, {m.mean.size} points, {label}: best {min(times):.2f} s, worst {max(times):.2f} s "
              f"over {a.repeat} runs")
    worst = 0.0
    for i, j, k in m.curves():
        d = Sawtooth(amplitude=150.0, frequency=FREQUENCIES[i], direction=int(m.direction[k]))
        ref = _threshold_task((p, a.mode, d, m.periods, m.skip, 1.0, 150.0, 0.05), None)["hi"]
        err = abs(m.threshold[i, j, k] - ref)
        worst = max(worst, err)
        print(f"  {FREQUENCIES[i]:6g} Hz, direction {int(m.direction[k]):+d}: map {m.threshold[i, j, k]:.3f} V, "
              f"bisection to 0.05 V {ref:.3f} V, difference {err:.3f} V")
    print(f"largest threshold difference {worst:.3f} V (target: within 0.5 V)")


if __name__ == "__main__":
    main()
