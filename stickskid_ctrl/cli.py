"""Command line: ``stickskid demo | simulate | ...``.

Each sub-command is a pair ``_add_NAME(subparsers)`` / ``_run_NAME(args)``
registered in ``COMMANDS``. Bad input ends in one line on stderr and exit
status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

__all__ = ["main"]


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def _params_from(args):
    from .model.params import Parameters

    base = getattr(args, "params", "paper")
    if base == "paper":
        p = Parameters.paper()
    elif base == "dynamic":
        p = Parameters.dynamic()
    else:
        p = Parameters.from_json(base)
    changes = {}
    names = {f.name for f in dataclasses.fields(Parameters)}
    for item in getattr(args, "set", None) or []:
        if "=" not in item:
            raise CLIError(f"--set expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        name = name.strip()
        if name not in names:
            raise CLIError(f"--set: unknown parameter {name!r}; known: {', '.join(sorted(names))}")
        try:
            changes[name] = float(value)
        except ValueError:
            raise CLIError(f"--set {name}: {value!r} is not a number") from None
    return dataclasses.replace(p, **changes) if changes else p


# ------------------------------------------------------------------ demo
def _add_demo(sub):
    s = sub.add_parser("demo", help="reproduce the paper's Fig. 14 (both modes), print the steps, write PNGs")
    s.add_argument("--out", default=".", help="folder for fig14_linear.png and fig14_angular.png (default: .)")
    s.add_argument("--params", default="paper", help="'paper' (default), 'dynamic' or a Parameters JSON file")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="change one parameter (SI units)")


def _run_demo(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .sim.drive import Sawtooth
    from .sim.simulate import simulate

    p = _params_from(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    d = Sawtooth()
    print(f"Fig. 14: {d.amplitude:g} V sawtooth at {d.frequency:g} Hz, 3 periods, parameters '{args.params}'")
    for mode, unit, scale in (("linear", "nm", 1e9), ("angular", "urad", 1e6)):
        # 5 ns samples: the quasi-static layer rings at ~12 MHz in stick; coarser samples alias it
        r = simulate(p, d, mode, 3 * d.period, sample_time=5e-9)
        if not r.success:
            raise CLIError(f"{mode} run failed: {r.message}")
        steps = ", ".join(f"{s * scale:.3f}" for s in r.period_displacement)
        print(
            f"  {mode:>7}: steps [{steps}] {unit}; phi peak {r.phi.max():.3e} rad; "
            f"{r.n_switches} phase switches; max |T| in stick {abs(r.T[r.phase == 0]).max() * 1e3:.3f} mN "
            f"(mu_s N = {p.mu_s * p.N * 1e3:.3f} mN)"
        )
        fig = r.plot()
        path = out / f"fig14_{mode}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        print(f"           figure: {path}")
    return 0


# -------------------------------------------------------------- simulate
def _add_simulate(sub):
    s = sub.add_parser("simulate", help="simulate N drive periods; write the trajectory as CSV and a PNG")
    s.add_argument("--mode", default="linear", help="linear (default) or angular")
    s.add_argument("--periods", type=int, default=10, help="number of drive periods (default 10)")
    s.add_argument("--amplitude", type=float, default=150.0, help="sawtooth amplitude in V (default 150)")
    s.add_argument("--frequency", type=float, default=9800.0, help="sawtooth frequency in Hz (default 9800)")
    s.add_argument("--fall-time", type=float, default=2.0e-6, help="abrupt slope duration in s (default 2e-6)")
    s.add_argument("--lull", type=float, default=2.0e-6, help="lull duration in s (default 2e-6)")
    s.add_argument("--direction", type=int, default=1, help="+1 (default) or -1")
    s.add_argument("--params", default="paper", help="'paper' (default), 'dynamic' or a Parameters JSON file")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="change one parameter (SI units)")
    s.add_argument("--rtol", type=float, default=1e-6, help="solver relative tolerance (default 1e-6)")
    s.add_argument("--out", default="stickskid-out", help="output folder (default stickskid-out)")


def _run_simulate(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .sim.drive import Sawtooth
    from .sim.simulate import simulate

    if args.mode not in ("linear", "angular"):
        raise CLIError(f"--mode must be 'linear' or 'angular', got {args.mode!r}")
    if args.periods < 1:
        raise CLIError(f"--periods must be a positive integer, got {args.periods}")
    if args.direction not in (1, -1):
        raise CLIError(f"--direction must be +1 or -1, got {args.direction}")
    p = _params_from(args)
    d = Sawtooth(args.amplitude, args.frequency, args.fall_time, args.lull, args.direction)
    r = simulate(p, d, args.mode, args.periods * d.period, rtol=args.rtol, progress=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cols = ["t", "U", "phi", "phi_dot", "dx_C", "dx_C_dot", "a", "x", "theta", "T", "phase"]
    units = ["s", "V", "rad", "rad/s", "m", "m/s", "m", "m", "rad", "N", "0=stick 1=skid"]
    data = np.column_stack([getattr(r, c) for c in cols])
    csv = out / f"trajectory_{args.mode}.csv"
    np.savetxt(csv, data, delimiter=",", header=",".join(f"{c} [{u}]" for c, u in zip(cols, units)),
               comments="", fmt="%.10g")
    fig = r.plot()
    png = out / f"trajectory_{args.mode}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    unit, scale = ("nm", 1e9) if args.mode == "linear" else ("urad", 1e6)
    steps = r.period_displacement * scale
    print(f"{args.periods} periods, {args.mode}: mean step {steps.mean():.4f} {unit} "
          f"(min {steps.min():.4f}, max {steps.max():.4f}); total {r.position[-1] * scale:.3f} {unit}; "
          f"{r.n_switches} phase switches; {r.stats['wall_time']:.2f} s wall "
          f"({args.periods / r.stats['wall_time']:.0f} periods/s)")
    if not r.success:
        print(f"warning: {r.message}", file=sys.stderr)
    print(f"wrote {csv} and {png}")
    return 0 if r.success else 1


# ------------------------------------------------------------- linearise
def _add_linearise(sub):
    s = sub.add_parser("linearise", help="stick phase linearised at U0: DC gain, poles, stick limits")
    s.add_argument("--mode", default="both", help="linear, angular or both (default)")
    s.add_argument("--U0", type=float, default=0.0, help="operating voltage in V (default 0)")
    s.add_argument("--frequency", type=float, action="append", metavar="HZ",
                   help="also print the sine amplitude limit at this frequency (repeatable)")
    s.add_argument("--params", default="paper", help="'paper' (default), 'dynamic' or a Parameters JSON file")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="change one parameter (SI units)")


def _run_linearise(args):
    import control
    import numpy as np

    from .analysis.linear import linearize_stick, operating_point, stick_limit_amplitude, stick_limit_slope

    if args.mode not in ("linear", "angular", "both"):
        raise CLIError(f"--mode must be 'linear', 'angular' or 'both', got {args.mode!r}")
    p = _params_from(args)
    modes = ("linear", "angular") if args.mode == "both" else (args.mode,)
    print(f"stick phase linearised at U0 = {args.U0:g} V, parameters '{args.params}', mu_s N = {p.mu_s * p.N:.4g} N")
    for mode in modes:
        op = operating_point(p, mode, args.U0)
        G = linearize_stick(p, mode, args.U0)
        unit, scale = ("nm/V", 1e9) if mode == "linear" else ("urad/V", 1e6)
        wn, zeta, _ = control.damp(G, doprint=False)
        poles = sorted({(round(float(w) / (2 * np.pi), 1), round(abs(float(z)), 6)) for w, z in zip(wn, zeta)})
        print(f"  {mode}: states {', '.join(G.state_labels)}; phi0 = {op.phi0:.6e} rad, dx_C0 = {op.dx_C0:.6e} m")
        print(f"    DC gain U -> {G.output_labels[0]}: {control.dcgain(G)[0, 0] * scale:.6g} {unit}")
        print("    poles: " + ", ".join(f"{f:.6g} Hz (zeta {z:g})" for f, z in poles))
        print(f"    stick limit on the slope: {stick_limit_slope(p, mode, args.U0):.4g} V/s")
        for f in args.frequency or []:
            print(f"    stick limit on a sine at {f:g} Hz: {stick_limit_amplitude(p, mode, f, args.U0):.4g} V")
    return 0


# -------------------------------------------------------------- identify
def _add_identify(sub):
    s = sub.add_parser("identify", help="fit a1, b1, a2, b2 to a logged response (CSV + JSON sidecar)")
    s.add_argument("data", metavar="DATA.csv", help="the record; its sidecar DATA.json sits beside it")
    s.add_argument("--params", default="dynamic",
                   help="prior: 'paper', 'dynamic' (default) or a Parameters JSON file (geometry, material, contact)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="change one prior parameter (SI units)")
    s.add_argument("--gains", action="store_true", help="also fit the static gains q31, q33")
    s.add_argument("--holdout", type=float, default=0.3, help="fraction kept at the end for validation (0.3)")
    s.add_argument("--out", default="fitted.json", help="where to write the fitted Parameters (fitted.json)")


def _run_identify(args):
    from .ident.dataio import read_record
    from .ident.identify import identify_piezo

    prior = _params_from(args)
    rec = read_record(args.data)
    res = identify_piezo(rec, prior, gains=args.gains, holdout=args.holdout)
    cond = rec.condition["kind"] + (f" ({rec.condition['mode']})" if "mode" in rec.condition else "")
    print(f"{args.data}: {rec.t.size} samples at {rec.sample_rate:.6g} Hz, {cond}, "
          f"signals {', '.join(rec.signal_names)}; prior '{args.params}'")
    print(res.table())
    res.params.to_json(args.out)
    print(f"wrote the fitted parameters to {args.out}")
    if not res.success:
        print(f"warning: {res.message}", file=sys.stderr)
    return 0 if res.success else 1


# ----------------------------------------------------------------- track
def _add_track(sub):
    s = sub.add_parser("track", help="bring the hybrid plant to (x, theta) in closed loop; print errors, steps, "
                                     "settling; write a plot")
    s.add_argument("--x", type=float, required=True, metavar="METRES",
                   help="target along the spindle (m); a negative one as --x=-2e-6")
    s.add_argument("--theta", type=float, required=True, metavar="RADIANS",
                   help="target angle (rad); a negative one as --theta=-2e-4")
    s.add_argument("--params", default="dynamic",
                   help="the plant: 'dynamic' (default), 'paper' or a Parameters JSON file")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="change one plant parameter (SI units)")
    s.add_argument("--model", default="dynamic",
                   help="the controller's model: 'dynamic' (default), 'paper' or a Parameters JSON file")
    s.add_argument("--tol-x", type=float, default=1e-9, help="tolerance on x in m (default 1e-9)")
    s.add_argument("--tol-theta", type=float, default=0.1e-6, help="tolerance on theta in rad (default 1e-7)")
    s.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    s.add_argument("--out", default="stickskid-out", help="folder for closed_loop.png (default stickskid-out)")


def _run_track(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .model.params import Parameters
    from .positioning.closed_loop import run_closed_loop
    from .positioning.controller import PositioningController
    from .positioning.sensor import PositionSensor

    plant = _params_from(args)
    model = {"dynamic": Parameters.dynamic, "paper": Parameters.paper}.get(args.model)
    model = model() if model else Parameters.from_json(args.model)
    ctl = PositioningController(model, sensor=PositionSensor(seed=args.seed), tol_x=args.tol_x,
                                tol_theta=args.tol_theta)
    r = run_closed_loop(plant, ctl, target=(args.x, args.theta))
    print(r.summary())
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    fig = r.plot()
    png = out / "closed_loop.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    print(f"wrote {png}")
    return 0 if (r.success and r.reached) else 1


# ------------------------------------------------------------------- map
def _grid(text, flag):
    """'0:150:31' (start:stop:count, ends included) or '1000,5000,9800' -> list of floats."""
    import numpy as np

    try:
        if ":" in text:
            start, stop, count = text.split(":")
            if int(count) < 1:
                raise ValueError
            return np.linspace(float(start), float(stop), int(count)).tolist()
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise CLIError(f"{flag} expects START:STOP:COUNT or V1,V2,..., got {text!r}") from None


def _add_map(sub):
    s = sub.add_parser("map", help="step map over amplitude, frequency, load and direction; write CSV, JSON, PNG")
    s.add_argument("--mode", default="linear", help="linear (default) or angular")
    s.add_argument("--amplitude", default="0:150:31", help="amplitudes in V: START:STOP:COUNT or a list "
                                                           "(default 0:150:31)")
    s.add_argument("--frequency", default="9800", help="frequencies in Hz, comma separated (default 9800)")
    s.add_argument("--load", default=None, help="radial loads N in newtons, comma separated (default: the set's)")
    s.add_argument("--direction", default="both", help="forward, backward or both (default)")
    s.add_argument("--periods", type=int, default=6, help="periods from rest per point (default 6, first skipped)")
    s.add_argument("--params", default="dynamic", help="'dynamic' (default), 'paper' or a Parameters JSON file")
    s.add_argument("--set", action="append", metavar="NAME=VALUE", help="change one parameter (SI units)")
    s.add_argument("--workers", type=int, default=None, help="worker processes (default: every core)")
    s.add_argument("--scheduler", default=None, help="a Dask scheduler address, to run on a cluster")
    s.add_argument("--out", default="stickskid-out", help="output folder (default stickskid-out)")


def _run_map(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .analysis.step_map import step_map

    dirs = {"forward": (1,), "backward": (-1,), "both": (1, -1)}.get(args.direction)
    if dirs is None:
        raise CLIError(f"--direction must be forward, backward or both, got {args.direction!r}")
    p = _params_from(args)
    loads = None if args.load is None else _grid(args.load, "--load")
    m = step_map(p, args.mode, _grid(args.amplitude, "--amplitude"), _grid(args.frequency, "--frequency"), loads,
                 dirs, periods=args.periods, workers=args.workers, scheduler=args.scheduler)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv = out / f"step_map_{args.mode}.csv"
    m.to_csv(csv)
    fig = m.plot()
    png = out / f"step_map_{args.mode}.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    unit, scale = ("nm", 1e9) if args.mode == "linear" else ("urad", 1e6)
    print(f"{args.mode} step map, parameters '{args.params}': {m.amplitude.size} amplitudes x "
          f"{m.frequency.size} frequencies x {m.load.size} loads x {m.direction.size} directions")
    for i, j, k in m.curves():
        top = m.mean[i, j, k, -1] * scale
        th = m.threshold[i, j, k]
        print(f"  {m.frequency[i]:g} Hz, N = {m.load[j]:g} N, direction {m.direction[k]:+d}: threshold "
              + (f"{th:.2f} V" if th == th else "none (no reliable step)")
              + f"; step at {m.amplitude[-1]:g} V {top:.3f} {unit}")
    print(f"wrote {csv}, {csv.with_suffix('.json').name} and {png}")
    return 0


COMMANDS = {
    "demo": (_add_demo, _run_demo),
    "simulate": (_add_simulate, _run_simulate),
    "linearise": (_add_linearise, _run_linearise),
    "identify": (_add_identify, _run_identify),
    "track": (_add_track, _run_track),
    "map": (_add_map, _run_map),
}


def main(argv=None):
    parser = argparse.ArgumentParser(prog="stickskid", description="stick-skid micropositioner toolkit")
    sub = parser.add_subparsers(dest="command", required=True)
    for add, _ in COMMANDS.values():
        add(sub)
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command][1](args)
    except (CLIError, ValueError, TypeError, OSError) as exc:
        print(f"stickskid {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
