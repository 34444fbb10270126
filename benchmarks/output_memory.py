"""Memory of long runs: 200,000 drive periods kept as period ends, the refusal of a run too large to
store, and the bytes a stored sample costs (the figure behind ``sim._checks.BYTES_PER_SAMPLE``).

Each case runs in a fresh process so that its peak resident memory (ru_maxrss) is its own:

    python benchmarks/output_memory.py [--periods 200000] [--samples 1000000]

Prints, per case, the peak RSS (MB), the wall time and what came out; the
import of the package and numpy alone is measured too, as the floor. The
``samples`` case runs at the default output with a sample time that gives
`--samples` samples and reports the peak of numpy's traced allocations
(tracemalloc) during the call, per sample.
"""

import argparse
import json
import subprocess
import sys

CASE = r"""
import json, resource, sys, time
import stickskid_ctrl as s
kind, n = sys.argv[1], int(sys.argv[2])
p, d = s.Parameters.dynamic(), s.Sawtooth()
s.simulate(p, d, "linear", 2 * d.period)  # compiled (or loaded) before the clock starts
out = {}
t = time.perf_counter()
if kind == "periods":
    r = s.simulate(p, d, "linear", n * d.period, output="periods")
    out.update(success=r.success, samples=int(r.t.size), periods=int(r.period_displacement.size),
               events=int(r.switch_t.size), mean_step_nm=float(r.period_displacement.mean() * 1e9))
elif kind == "samples":
    import tracemalloc
    t_end = 40 * d.period
    tracemalloc.start()
    r = s.simulate(p, d, "linear", t_end, sample_time=t_end / n)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    out.update(success=r.success, samples=int(r.t.size), traced_peak_MB=peak / 1e6,
               bytes_per_sample=peak / r.t.size)
    del r
elif kind == "refused":
    try:
        s.simulate(p, d, "linear", n * d.period)
    except ValueError as exc:
        out.update(message=str(exc))
out["seconds"] = time.perf_counter() - t
out["peak_rss_MB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps(out))
"""


def run(kind, n):
    res = subprocess.run([sys.executable, "-c", CASE, kind, str(n)], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=200_000)
    ap.add_argument("--samples", type=int, default=1_000_000)
    args = ap.parse_args()
    for kind, n in (("floor", 0), ("refused", args.periods), ("periods", args.periods), ("samples", args.samples)):
        r = run(kind, n)
        extra = {k: v for k, v in r.items() if k not in ("seconds", "peak_rss_MB")}
        print(f"{kind:>8} {n:>8} periods: peak RSS {r['peak_rss_MB']:7.1f} MB, {r['seconds']:8.3f} s  {extra}")


if __name__ == "__main__":
    main()
