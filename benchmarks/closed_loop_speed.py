"""Closed-loop speed: wall time of single moves against the time they simulate, side by side with a base checkout.

For each move (default (10 um, 1 mrad) and (1 um, 0.1 mrad) on
``Parameters.dynamic()`` with the default controller) a child process of
this code and one of each base checkout (``--base``, a checkout of the code
to compare with; may be given more than once) take turns, ``--rounds``
times each; every child runs each move once to compile and warm up, then
``--repeats`` times. Printed per move and code: the simulated time, min /
median wall time and CPU time, the real-time factors (time / simulated
time; below 1 is faster than the device; the CPU-time figure is the one an
idle core gives on a shared machine), the `simulate` calls, the final
errors, and the ratios base / this code with the difference of the final
errors, and whether this code's real-time factors are within the required
ones (0.5 and 1). The load average is printed with the figures.

With ``--spans``: the spans of each move that the loop simulates (all but
the compiled stick and fine spans) replayed in this process, ``--rounds`` x
``--repeats`` times by turns, through :func:`stickskid_ctrl.simulate` and
through its lean path :class:`~stickskid_ctrl.sim.spans.SpanSimulator`:
CPU time per span (min / median of the passes), the kernel's share, the
ratio, and whether both gave the same numbers bit for bit; then the whole
move by turns with its spans through either path (CPU time, ratio).

With ``--campaign N``: N moves of random targets (x in +-10 um, theta in
+-1 mrad) through :func:`stickskid_ctrl.campaign.run_campaign` on 1 and on
2 local workers and, with dask installed, on a 2-worker Dask
``LocalCluster`` (this code only), taking turns ``--rounds`` times (at
least once): min / median wall times, the cores the runs obtained, the
ratios (of the mins, of the medians, and turn by turn), and whether the
results are the same bit for bit.

    python benchmarks/closed_loop_speed.py [--base /path/to/checkout ...] [--rounds 2] [--repeats 5]
        [--spans] [--campaign 16]
"""

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import stickskid_ctrl
from stickskid_ctrl import Parameters
from stickskid_ctrl.positioning.closed_loop import run_closed_loop
from stickskid_ctrl.positioning.controller import PositioningController

try:
    from stickskid_ctrl.campaign import available_cores, run_campaign
except ImportError:  # a base checkout older than the campaign runner: its child measures single moves only
    run_campaign = None
try:
    from stickskid_ctrl import simulate
    from stickskid_ctrl.sim.spans import Span, SpanSimulator
except ImportError:  # a base checkout older than the lean path of spans: no --spans figures
    SpanSimulator = None

HERE = Path(__file__).resolve().parents[1]
MOVES = [(10e-6, 1e-3), (1e-6, 1e-4)]
#: The real-time factor each move is to stay within (wall time / simulated time).
REQUIRED = {(10e-6, 1e-3): 0.5, (1e-6, 1e-4): 1.0}


def child(repeats):
    """Measure every move in this process (the checkout on PYTHONPATH); print one JSON line."""
    p = Parameters.dynamic()
    ctl = _controller()
    out = {"package": str(Path(stickskid_ctrl.__file__).parent), "moves": []}
    for target in MOVES:
        r = run_closed_loop(p, ctl, target=target)  # compile, warm caches
        walls, cpus = [], []
        for _ in range(repeats):
            cpu = time.process_time()
            r = run_closed_loop(p, ctl, target=target)
            cpus.append(time.process_time() - cpu)
            walls.append(r.wall_time)
        move = {"target": target, "walls": walls, "cpus": cpus, "t_end": r.t_end, "n_simulate": r.n_simulate,
                "final_error": list(r.final_error), "success": bool(r.success)}
        try:  # the same move with the filterpy reference filters, where the code has them
            ref = PositioningController(p, observer_options={"engine": "filterpy"})
            move["final_error_filterpy"] = list(run_closed_loop(p, ref, target=target).final_error)
        except TypeError:
            pass
        out["moves"].append(move)
    print(json.dumps(out))


def run_child(checkout, repeats):
    env = dict(os.environ, PYTHONPATH=str(checkout))
    res = subprocess.run([sys.executable, __file__, "--child", "--repeats", str(repeats)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def merge(runs):
    """The moves of several child runs, wall times pooled."""
    moves = [dict(m) for m in runs[0]["moves"]]
    for m in moves:
        m["walls"], m["cpus"] = [], []
    for run in runs:
        for m, n in zip(moves, run["moves"]):
            m["walls"] += n["walls"]
            m["cpus"] += n["cpus"]
            assert n["final_error"] == m["final_error"], "a run of the same code ended elsewhere"
    return moves


def load():
    """The 1-minute load average (NaN where the platform has none)."""
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def speed_table(bases, rounds, repeats):
    codes = {"this code": HERE, **{f"base {i + 1}": Path(b).resolve() for i, b in enumerate(bases)}}
    print(f"load average before: {load():.2f}")
    runs = {name: [] for name in codes}
    for _ in range(rounds):  # take turns, so that the load of the machine falls on both
        for name, path in codes.items():
            runs[name].append(run_child(path, repeats))
    merged = {name: merge(r) for name, r in runs.items()}
    print(f"load average after: {load():.2f}")
    for name, r in runs.items():
        print(f"{name}: {r[0]['package']}")
    for i, target in enumerate(MOVES):
        print(f"\nmove to ({target[0] * 1e6:g} um, {target[1] * 1e3:g} mrad), Parameters.dynamic():")
        for name in codes:
            m = merged[name][i]
            w, c = m["walls"], m["cpus"]
            print(f"  {name:9s}: {m['t_end'] * 1e3:6.2f} ms simulated, {len(w)} runs; wall min / median "
                  f"{min(w) * 1e3:6.1f} / {statistics.median(w) * 1e3:6.1f} ms, CPU min / median "
                  f"{min(c) * 1e3:6.1f} / {statistics.median(c) * 1e3:6.1f} ms; real-time factor wall "
                  f"{min(w) / m['t_end']:.3f} / {statistics.median(w) / m['t_end']:.3f}, CPU "
                  f"{min(c) / m['t_end']:.3f} / {statistics.median(c) / m['t_end']:.3f}; "
                  f"{m['n_simulate']} simulate calls; final error "
                  f"{m['final_error'][0]:+.6e} m {m['final_error'][1]:+.6e} rad{'' if m['success'] else ' FAILED'}")
            if "final_error_filterpy" in m:
                de = [abs(x - y) for x, y in zip(m["final_error"], m["final_error_filterpy"])]
                print(f"  {'':9s}  final errors with the filterpy reference observer differ by {de[0]:.2e} m, "
                      f"{de[1]:.2e} rad")
        m, limit = merged["this code"][i], REQUIRED[tuple(target)]
        rtf = [min(m["walls"]) / m["t_end"], statistics.median(m["walls"]) / m["t_end"],
               min(m["cpus"]) / m["t_end"], statistics.median(m["cpus"]) / m["t_end"]]
        print(f"  this code within real-time factor {limit:g}: wall min {'yes' if rtf[0] <= limit else 'NO'}, "
              f"median {'yes' if rtf[1] <= limit else 'NO'}; CPU min {'yes' if rtf[2] <= limit else 'NO'}, "
              f"median {'yes' if rtf[3] <= limit else 'NO'}")
        for name in codes:
            if name == "this code":
                continue
            b, t = merged[name][i], merged["this code"][i]
            de = [abs(x - y) for x, y in zip(b["final_error"], t["final_error"])]
            print(f"  ratio {name} / this code: wall min {min(b['walls']) / min(t['walls']):.2f}x, median "
                  f"{statistics.median(b['walls']) / statistics.median(t['walls']):.2f}x; CPU min "
                  f"{min(b['cpus']) / min(t['cpus']):.2f}x, median "
                  f"{statistics.median(b['cpus']) / statistics.median(t['cpus']):.2f}x; final errors differ by "
                  f"{de[0]:.2e} m, {de[1]:.2e} rad")


def spans(rounds, repeats):
    """Per move, the loop's simulated spans through simulate and through SpanSimulator, side by side."""
    p, ctl = Parameters.dynamic(), _controller()
    lean = SpanSimulator.__call__
    for target in MOVES:
        calls = []

        def record(self, drive, t_end, state, calls=calls):
            calls.append((self.mode, self.sample_time, drive, t_end, state))
            return lean(self, drive, t_end, state)

        SpanSimulator.__call__ = record
        try:
            run_closed_loop(p, ctl, target=target)
        finally:
            SpanSimulator.__call__ = lean

        def full(calls=calls):
            return [simulate(p, d, m, te, initial=st, sample_time=dt) for m, dt, d, te, st in calls]

        def short(calls=calls):
            sims = {m: SpanSimulator(p, m, dt) for m, dt, *_ in calls}  # one per mode, as in a run
            return [sims[m](d, te, st) for m, dt, d, te, st in calls]

        cpu = {"simulate": [], "SpanSimulator": []}
        for _ in range(rounds * repeats):  # by turns, so that the load falls on both
            for name, f in (("simulate", full), ("SpanSimulator", short)):
                c = time.process_time()
                out = f()
                cpu[name].append((time.process_time() - c) / len(calls))
                if name == "simulate":
                    ref = out
        same = all(np.array_equal(a.t, b.t) and np.array_equal(a.position, b.position)
                   and np.array_equal(a.U, b.U) and np.array_equal(a.final_state.y, b.final_state.y)
                   and np.array_equal(a.skids_per_period(), b.skids) for a, b in zip(ref, out))
        kernel = sum(r.stats["wall_time"] for r in ref) / len(calls)
        print(f"\nspans of the move to ({target[0] * 1e6:g} um, {target[1] * 1e3:g} mrad): {len(calls)} spans, "
              f"{sum(r.t.size for r in ref) / len(calls):.0f} samples each on average, "
              f"{'identical' if same else 'DIFFERENT'} bit for bit (load average {load():.2f}):")
        for name, c in cpu.items():
            print(f"  {name:13s}: CPU per span min / median {min(c) * 1e6:7.1f} / {statistics.median(c) * 1e6:7.1f} us"
                  f" (the kernel, wall time of the last pass: {kernel * 1e6:.1f} us)")
        a, b = cpu["simulate"], cpu["SpanSimulator"]
        print(f"  ratio simulate / SpanSimulator: min {min(a) / min(b):.2f}x, median "
              f"{statistics.median(a) / statistics.median(b):.2f}x; per move "
              f"{(statistics.median(a) - statistics.median(b)) * len(calls) * 1e3:.2f} ms less")
        whole = {"simulate": [], "SpanSimulator": []}
        for _ in range(rounds * repeats):  # the whole move, its spans through either path, by turns
            for name, f in (("simulate", _through_simulate), ("SpanSimulator", lean)):
                SpanSimulator.__call__ = f
                try:
                    c = time.process_time()
                    r = run_closed_loop(p, ctl, target=target)
                    whole[name].append(time.process_time() - c)
                finally:
                    SpanSimulator.__call__ = lean
        a, b = whole["simulate"], whole["SpanSimulator"]
        print(f"  whole move, CPU min / median: spans through simulate {min(a) * 1e3:.2f} / "
              f"{statistics.median(a) * 1e3:.2f} ms, through SpanSimulator {min(b) * 1e3:.2f} / "
              f"{statistics.median(b) * 1e3:.2f} ms (real-time factor {min(b) / r.t_end:.3f} / "
              f"{statistics.median(b) / r.t_end:.3f}); ratio min {min(a) / min(b):.3f}x, median "
              f"{statistics.median(a) / statistics.median(b):.3f}x")


def _through_simulate(self, drive, t_end, state):
    """SpanSimulator's call through the public simulate (the path before the lean one)."""
    return Span.of(simulate(self.params, drive, self.mode, t_end, initial=state, sample_time=self.sample_time))


def _move(item, rng):
    """A campaign task: one move to the target `item`."""
    cpu = time.process_time()
    r = run_closed_loop(Parameters.dynamic(), _controller(), target=item)
    return {"error_x": r.final_error[0], "error_theta": r.final_error[1], "t_end": r.t_end,
            "success": bool(r.success), "cpu": time.process_time() - cpu}


@functools.cache
def _controller():
    """The default controller on the dynamic set, designed once per process."""
    return PositioningController(Parameters.dynamic())


def campaign(n, seed, rounds):
    rng = np.random.default_rng(seed)
    targets = [(rng.uniform(-10e-6, 10e-6), rng.uniform(-1e-3, 1e-3)) for _ in range(n)]
    _controller()
    _move(targets[0], None)  # compile and warm up before the clock, and before forking
    engines = {"1 worker": dict(workers=1), "2 workers": dict(workers=2)}
    cluster = _local_cluster()
    if cluster is not None:
        cluster.run(_move, targets[0], None)  # each worker compiles, designs its controller and warms up
        engines["Dask LocalCluster, 2 workers"] = dict(scheduler=cluster)
    walls = {name: [] for name in engines}
    cpus = {name: [] for name in engines}
    rows, loads = {}, []
    for _ in range(rounds):  # take turns, so that a change in the machine's load falls on every engine
        for name, kw in engines.items():
            loads.append(load())
            start = time.perf_counter()
            rows[name] = run_campaign(_move, targets, seed=seed, progress=False, **kw)
            walls[name].append(time.perf_counter() - start)
            cpus[name].append(sum(r["cpu"] for r in rows[name]))
    if cluster is not None:
        local = cluster.cluster
        cluster.close()
        local.close()

    def bits(rs):  # the results without the CPU time each took
        return [[v.hex() if isinstance(v, float) else v for k, v in r.items() if k != "cpu"] for r in rs]

    same = all(bits(r) == bits(rows["1 worker"]) for r in rows.values())
    print(f"\ncampaign of {n} moves ({available_cores()} cores), {rounds} turns of each engine, load average "
          f"{min(loads):.2f}-{max(loads):.2f} before a turn; results {'identical' if same else 'DIFFERENT'} "
          f"bit for bit on {', '.join(engines)}:")
    for name in engines:
        obtained = [c / w for c, w in zip(cpus[name], walls[name])]
        print(f"  {name}: wall min / median {min(walls[name]):.2f} / {statistics.median(walls[name]):.2f} s, "
              f"cores obtained (CPU of the runs / wall) {min(obtained):.2f}-{max(obtained):.2f}")
    one = walls["1 worker"]
    for name in list(engines)[1:]:
        w = walls[name]
        turns = ", ".join(f"{a / b:.2f}" for a, b in zip(one, w))
        print(f"  ratio 1 worker / {name} in wall time: min {min(one) / min(w):.2f}x, median "
              f"{statistics.median(one) / statistics.median(w):.2f}x; turn by turn {turns}")


def _local_cluster():
    """A Dask client on a 2-worker LocalCluster (one thread each), or None without dask."""
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        return None
    return Client(LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", action="append", default=[],
                    help="a checkout of the code to compare with (its root); may be repeated")
    ap.add_argument("--rounds", type=int, default=2, help="turns of each code")
    ap.add_argument("--repeats", type=int, default=5, help="runs of each move per turn")
    ap.add_argument("--spans", action="store_true", help="the loop's spans through simulate and its lean path")
    ap.add_argument("--campaign", type=int, default=0, help="moves of the 1- against 2-worker campaign (0: none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.repeats)
        return
    if args.rounds > 0:
        speed_table(args.base, args.rounds, args.repeats)
    if args.spans:
        spans(args.rounds, args.repeats)
    if args.campaign:
        campaign(args.campaign, args.seed, max(args.rounds, 1))


if __name__ == "__main__":
    main()
