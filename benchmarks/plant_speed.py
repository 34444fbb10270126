"""Benchmark: drive periods of the hybrid plant simulated per wall-clock second.

Each case simulates periods of the default Sawtooth (150 V, 9800 Hz; real
time is 9800 periods per second) on one core and prints periods per second
and the real-time factor (simulated time / CPU time of the run), and the
Runge-Kutta trials per period (accepted and rejected steps: a count, which
the machine's load does not change). With
``--base PATH`` (a checkout of an earlier version of this package, e.g.
made with ``git worktree add /tmp/base <commit>``; may be given more than
once) the same cases run, interleaved run by run, in one more process per
base importing the package from PATH, and each line shows each base's
figure, the ratio of this code's rate to it, and how far the period
displacements of the two versions differ (relative)::

    python benchmarks/plant_speed.py [--base PATH ...] [--periods 1000] [--repeat 5] [--cases 0,1,3]

The figure per case is the best of the repeats (the machine's other load
only ever slows a run down); the load average is printed at the start and
the end. Targets: one sample a period >= 5x real time, default output >=
2x, the quasi-static paper set >= 1x.
"""

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REAL_TIME = 9800.0  # periods per second of the device

# label, parameter set, mode, simulate() keywords, periods as a fraction of --periods, target RT factor
CASES = [
    ("dynamic set, linear, one sample a period", "dynamic", "linear", {"sample_time": "period"}, 1.0, 5.0),
    ("dynamic set, linear, default output", "dynamic", "linear", {}, 1.0, 2.0),
    ("dynamic set, angular, default output", "dynamic", "angular", {}, 1.0, None),
    ("paper set (12 MHz ringing), linear, default output", "paper", "linear", {}, 0.2, 1.0),
    ("paper set, linear, one sample a period", "paper", "linear", {"sample_time": "period"}, 0.2, None),
    ("paper set, linear, skid_solver='rk'", "paper", "linear", {"skid_solver": "rk"}, 0.2, None),
    ("dynamic set, linear, stick_solver='rk'", "dynamic", "linear", {"stick_solver": "rk"}, 0.1, None),
    ("dynamic set, 100 us spans continued (control loop)", "dynamic", "linear", {"span": 1e-4}, 0.1, None),
    ("dynamic set, one sample a period, every skid integrated", "dynamic", "linear",
     {"sample_time": "period", "reuse_skids": False}, 1.0, None),
    ("dynamic set, default output, every skid integrated", "dynamic", "linear", {"reuse_skids": False}, 1.0, None),
]


def _worker():
    """Answer 'index periods' lines on stdin with JSON timings, importing stickskid_ctrl from sys.path."""
    from stickskid_ctrl import Parameters, Sawtooth, simulate

    d = Sawtooth()
    sets = {"paper": Parameters.paper(), "dynamic": Parameters.dynamic()}

    def run(i, periods):
        _, pset, mode, kw, _, _ = CASES[i]
        kw = dict(kw)
        p = sets[pset]
        if kw.get("sample_time") == "period":
            kw["sample_time"] = d.period
        span = kw.pop("span", None)
        kw = {k: v for k, v in kw.items() if k in simulate.__kwdefaults__}  # an older checkout lacks an option
        t = time.process_time()
        if span is None:
            r = simulate(p, d, mode, periods * d.period, **kw)
            disp = r.period_displacement
        else:
            r = simulate(p, d, mode, span, **kw)
            start = r.x[0]
            n_trials = 0
            while r.final_state.t < periods * d.period - 1e-12:
                n_trials += r.stats["naccept"] + r.stats["nreject"]
                r = simulate(p, d, mode, min(r.final_state.t + span, periods * d.period), initial=r, **kw)
            disp = [r.x[-1] - start]
        wall = time.process_time() - t
        assert r.success, r.message
        # Runge-Kutta trials (accepted and rejected) per period: a count, not a time
        trials = (r.stats["naccept"] + r.stats["nreject"] + (0 if span is None else n_trials)) / periods
        return wall, [float(v) for v in disp], trials

    for i in range(len(CASES)):  # compile / warm up
        run(i, 2)
    print("ready", flush=True)
    for line in sys.stdin:
        i, periods = map(int, line.split())
        wall, disp, trials = run(i, periods)
        print(json.dumps({"wall": wall, "disp": disp, "trials": trials}), flush=True)


class _Proc:
    def __init__(self, path):
        env = dict(os.environ, PYTHONPATH=os.path.abspath(path))
        self.p = subprocess.Popen([sys.executable, os.path.abspath(__file__), "--worker"], env=env, text=True,
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, cwd=os.path.abspath(path))
        assert self.p.stdout.readline().strip() == "ready"

    def ask(self, i, periods):
        self.p.stdin.write(f"{i} {periods}\n")
        self.p.stdin.flush()
        return json.loads(self.p.stdout.readline())

    def close(self):
        self.p.stdin.close()
        self.p.wait()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", action="append", default=[], help="checkout of a version to compare with (repeatable)")
    ap.add_argument("--periods", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--cases", default="", help="comma-separated case numbers (default: all)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.worker:
        return _worker()
    here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
    procs = {"this": _Proc(here)}
    for j, path in enumerate(a.base):
        procs[f"base{j + 1}"] = _Proc(path)
    chosen = [int(c) for c in a.cases.split(",") if c] or range(len(CASES))
    print(f"load average {_load()}; " + "; ".join(f"base{j + 1} = {path}" for j, path in enumerate(a.base)))
    print(f"{'case':52s} {'periods/s':>10s} {'RT factor':>9s} {'target':>7s} {'trials/P':>8s}"
          + "".join(f" {'base' + str(j + 1) + ' p/s':>11s} {'ratio':>6s} {'max rel. diff':>13s}"
                    for j in range(len(a.base))))
    for i in chosen:
        label, _, _, _, frac, target = CASES[i]
        n = max(int(a.periods * frac), 10)
        best = {k: float("inf") for k in procs}
        disp = {}
        trials = 0.0
        for _ in range(a.repeat):
            for k, proc in procs.items():
                out = proc.ask(i, n)
                best[k] = min(best[k], out["wall"])
                disp[k] = out["disp"]
                if k == "this":
                    trials = out["trials"]
        rate = n / best["this"]
        line = f"{label:52s} {rate:10.0f} {rate / REAL_TIME:9.3f} {'' if target is None else target:>7} {trials:8.1f}"
        for k in procs:
            if k != "this":
                rb = n / best[k]
                dif = max(abs(x / y - 1) for x, y in zip(disp["this"], disp[k]))
                line += f" {rb:11.0f} {rate / rb:6.2f} {dif:13.2e}"
        print(line, flush=True)
    print(f"load average {_load()}")
    for proc in procs.values():
        proc.close()


def _load():
    try:
        return " ".join(open("/proc/loadavg").read().split()[:3])
    except OSError:  # not Linux
        return "unknown"


if __name__ == "__main__":
    main()
