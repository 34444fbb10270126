"""Command line: ``stickskid demo | simulate | ...``.

Each sub-command is a pair ``_add_NAME(subparsers)`` / ``_run_NAME(args)``
registered in ``COMMANDS``. Bad input ends in one line on stderr and exit
status 2, never a traceback; every output path is checked before the work.
Ctrl-C ends a command with one line and exit status 130; ``simulate``
keeps the rows it has written (it streams its CSV).

Figures are drawn on :class:`matplotlib.figure.Figure` objects and saved
directly, without pyplot or a display.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
from pathlib import Path

import control
import numpy as np
from matplotlib.figure import Figure

from ._terminal import CtrlC, ProgressBar
from .analysis.limits import stick_limit_amplitude, stick_limit_slope
from .analysis.linear import linearize_stick, operating_point
from .analysis.step_map import step_map
from .ident.dataio import read_record
from .ident.identify import identify_piezo
from .model.params import MODES, Parameters
from .positioning.closed_loop import run_closed_loop
from .positioning.controller import PositioningController
from .positioning.sensor import PositionSensor
from .sim.drive import Sawtooth
from .sim.simulate import simulate, simulate_pieces

__all__ = ["main"]

#: Exit status of a command stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


def _named_params(name, flag="--params"):
    """'paper', 'dynamic' or a Parameters JSON file (its errors name the file)."""
    if name == "paper":
        return Parameters.paper()
    if name == "dynamic":
        return Parameters.dynamic()
    if not Path(name).is_file():
        raise CLIError(f"{flag} {name!r}: not 'paper', 'dynamic' or an existing Parameters JSON file")
    return Parameters.from_json(Path(name))


def _out_dir(path, flag="--out"):
    """Create the folder `path` if needed and check that files can be written in it, before any work."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise CLIError(f"{flag} {str(out)!r}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise CLIError(f"{flag} {str(out)!r}: cannot write there ({exc.strerror or exc})") from None
    return out


def _out_file(path, flag="--out"):
    """Check that the file `path` can be written (its folder exists and is writable), before any work."""
    f = Path(path)
    if f.is_dir():
        raise CLIError(f"{flag} {str(f)!r}: is a folder, not a file")
    parent = f.parent if str(f.parent) else Path(".")
    if not parent.is_dir() or not os.access(parent, os.W_OK) or (f.exists() and not os.access(f, os.W_OK)):
        raise CLIError(f"{flag} {str(f)!r}: cannot write there (the folder {str(parent)!r} must exist and be "
                       "writable)")
    return f


def _save(draw, path, figsize):
    """Draw into a new Figure with `draw(fig)` and save it as a PNG."""
    fig = Figure(figsize=figsize)
    draw(fig)
    fig.savefig(path, dpi=110)


def _params_from(args):
    p = _named_params(getattr(args, "params", "paper"))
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
    s.add_argument("--sample-time", type=float, default=5e-9, metavar="S",
                   help="output sample interval (s, default 5e-9: the quasi-static layer rings at ~12 MHz in "
                        "stick, coarser samples alias it in the figure; the steps do not depend on it)")


def _run_demo(args):
    if not (args.sample_time > 0 and np.isfinite(args.sample_time)):
        raise CLIError(f"--sample-time must be a positive number of seconds, got {args.sample_time!r}")
    p = _params_from(args)
    out = _out_dir(args.out)
    d = Sawtooth()
    print(f"Fig. 14: {d.amplitude:g} V sawtooth at {d.frequency:g} Hz, 3 periods, parameters '{args.params}'")
    for mode, unit, scale in (("linear", "nm", 1e9), ("angular", "urad", 1e6)):
        r = simulate(p, d, mode, 3 * d.period, sample_time=args.sample_time)
        if not r.success:
            raise CLIError(f"{mode} run failed: {r.message}")
        steps = ", ".join(f"{s * scale:.3f}" for s in r.period_displacement)
        print(
            f"  {mode:>7}: steps [{steps}] {unit}; phi peak {r.phi.max():.3e} rad; "
            f"{r.n_switches} phase switches; max |T| in stick {abs(r.T[r.phase == 0]).max() * 1e3:.3f} mN "
            f"(mu_s N = {p.mu_s * p.N * 1e3:.3f} mN)"
        )
        path = out / f"fig14_{mode}.png"
        _save(r.plot, path, (8, 8))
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
    s.add_argument("--sample-time", type=float, default=None, metavar="S",
                   help="CSV sample interval in s (default: an eighth of the fall time)")
    s.add_argument("--output", default="samples",
                   help="'samples' (default: every sample) or 'periods' (the period ends only)")
    s.add_argument("--out", default="stickskid-out", help="output folder (default stickskid-out)")


#: Columns of the trajectory CSV and their units.
_CSV = (("t", "s"), ("U", "V"), ("phi", "rad"), ("phi_dot", "rad/s"), ("dx_C", "m"), ("dx_C_dot", "m/s"),
        ("a", "m"), ("x", "m"), ("theta", "rad"), ("T", "N"), ("phase", "0=stick 1=skid"))
#: Samples held in memory at once while the CSV streams (about 30 MB), and the periods the figure shows.
_PIECE_SAMPLES = 200_000
_PLOT_PERIODS = 20
_ROW_BYTES = 190  # about: 11 columns at %.10g and their commas


def _run_simulate(args):
    if args.mode not in MODES:
        raise CLIError(f"--mode must be 'linear' or 'angular', got {args.mode!r}")
    if args.periods < 1:
        raise CLIError(f"--periods must be a positive integer, got {args.periods}")
    if args.direction not in (1, -1):
        raise CLIError(f"--direction must be +1 or -1, got {args.direction}")
    if args.output not in ("samples", "periods"):
        raise CLIError(f"--output must be 'samples' or 'periods', got {args.output!r}")
    if args.sample_time is not None and not (args.sample_time > 0 and np.isfinite(args.sample_time)):
        raise CLIError(f"--sample-time must be a positive number of seconds, got {args.sample_time!r}")
    p = _params_from(args)
    d = Sawtooth(args.amplitude, args.frequency, args.fall_time, args.lull, args.direction)
    out = _out_dir(args.out)
    st = d.fall_time / 8 if args.sample_time is None else args.sample_time
    per_period = d.period / st + 1 if args.output == "samples" else 1.0
    if per_period > _PIECE_SAMPLES:
        raise CLIError(f"--sample-time {st:g} s gives {per_period:.3g} samples per drive period, more than "
                       f"{_PIECE_SAMPLES}: use --sample-time {d.period / _PIECE_SAMPLES:.3g} or more, or "
                       f"--output periods")
    rows = args.periods * per_period
    size = rows * _ROW_BYTES
    free = shutil.disk_usage(out).free
    if size > free:
        raise CLIError(f"the CSV would take about {size / 1e6:.3g} MB ({rows:.3g} rows), more than the "
                       f"{free / 1e6:.3g} MB free under {out}: fewer --periods, a larger --sample-time or "
                       "--output periods")
    if size > 100e6:
        print(f"writing about {rows:.3g} rows ({size / 1e6:.0f} MB) of CSV; --sample-time or --output "
              "periods thin it")
    csv = out / f"trajectory_{args.mode}.csv"
    png = out / f"trajectory_{args.mode}.png"
    opts = dict(rtol=args.rtol, sample_time=st, output=args.output)
    with open(csv, "w") as fh, CtrlC() as ctrl_c:
        fh.write(",".join(f"{c} [{u}]" for c, u in _CSV) + "\n")
        run = _stream(p, d, args, opts, fh, ctrl_c)
    if ctrl_c.pressed:
        print(f"stickskid simulate: interrupted after {run['periods']} of {args.periods} periods; "
              f"{csv} keeps the {run['rows']} rows written", file=sys.stderr)
        return EXIT_INTERRUPTED
    first = run["first"]
    _save(first.plot, png, (8, 8))
    unit, scale = ("nm", 1e9) if args.mode == "linear" else ("urad", 1e6)
    steps = np.concatenate(run["steps"]) * scale
    # a run that failed in its first period has no step to summarise
    summary = (f"mean step {steps.mean():.4f} {unit} (min {steps.min():.4f}, max {steps.max():.4f})" if steps.size
               else "no drive period completed")
    print(f"{run['periods']} of {args.periods} periods, {args.mode}: {summary}; total "
          f"{run['position'] * scale:.3f} {unit}; {run['switches']} phase switches; {run['wall']:.2f} s wall "
          f"({run['periods'] / max(run['wall'], 1e-9):.0f} periods/s)")
    if run["message"]:
        print(f"warning: {run['message']}", file=sys.stderr)
    shown = "" if args.periods <= _PLOT_PERIODS else f" (the figure: the first {_PLOT_PERIODS} periods)"
    print(f"wrote {csv} and {png}{shown}")
    return 0 if not run["message"] else 1


def _stream(p, d, args, opts, fh, ctrl_c):
    """Run the simulation in pieces, appending each to the CSV; return what the summary needs."""
    t_end = args.periods * d.period
    n_plot = min(args.periods, _PLOT_PERIODS)
    per_piece = max(1, int(_PIECE_SAMPLES // (d.period / opts["sample_time"] + 1)))
    if opts["output"] == "periods":
        per_piece = 2000
    run = dict(first=None, steps=[], switches=0, rows=0, periods=0, position=0.0, wall=0.0, message="")
    bar = ProgressBar(args.periods, "periods")

    def pieces():
        # the first _PLOT_PERIODS periods in one piece (the figure), then the rest
        head = simulate(p, d, args.mode, n_plot * d.period, **opts)
        yield head
        if head.success and args.periods > n_plot:
            yield from simulate_pieces(p, d, args.mode, t_end, initial=head, periods_per_piece=per_piece, **opts)

    for r in pieces():
        data = np.column_stack([getattr(r, c) for c, _ in _CSV])
        np.savetxt(fh, data if run["first"] is None else data[1:], delimiter=",", fmt="%.10g")
        fh.flush()
        run["first"] = run["first"] or r
        run["rows"] += data.shape[0] - (run["rows"] > 0)
        run["steps"].append(r.period_displacement)
        run["switches"] += r.n_switches
        run["periods"] += r.period_displacement.size
        run["position"] = float(r.position[-1])
        run["wall"] += r.stats["wall_time"]
        bar.show(run["periods"])
        if not r.success:
            run["message"] = r.message
            break
        if ctrl_c.pressed:
            break
    bar.close()
    return run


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
    out = _out_file(args.out)
    prior = _params_from(args)
    rec = read_record(args.data)
    res = identify_piezo(rec, prior, gains=args.gains, holdout=args.holdout)
    cond = rec.condition["kind"] + (f" ({rec.condition['mode']})" if "mode" in rec.condition else "")
    print(f"{args.data}: {rec.t.size} samples at {rec.sample_rate:.6g} Hz, {cond}, "
          f"signals {', '.join(rec.signal_names)}; prior '{args.params}'")
    print(res.table())
    res.params.to_json(out)
    print(f"wrote the fitted parameters to {out}")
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
    out = _out_dir(args.out)
    plant = _params_from(args)
    model = _named_params(args.model, "--model")
    ctl = PositioningController(model, sensor=PositionSensor(seed=args.seed), tol_x=args.tol_x,
                                tol_theta=args.tol_theta)
    r = run_closed_loop(plant, ctl, target=(args.x, args.theta))
    print(r.summary())
    png = out / "closed_loop.png"
    _save(r.plot, png, (9, 9))
    print(f"wrote {png}")
    return 0 if (r.success and r.reached) else 1


# ------------------------------------------------------------------- map
_MAX_GRID = 10_000  # points per axis of a step map: each a run of several drive periods


def _grid(text, flag):
    """'0:150:31' (start:stop:count, ends included) or '1000,5000,9800' -> list of floats."""
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            if int(count) < 1:
                raise ValueError
            if int(count) > _MAX_GRID:
                raise CLIError(f"{flag} COUNT = {int(count)} breaks the rule: at most {_MAX_GRID} points per axis "
                               "(each point is a run of the plant)")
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
    out = _out_dir(args.out)
    dirs = {"forward": (1,), "backward": (-1,), "both": (1, -1)}.get(args.direction)
    if dirs is None:
        raise CLIError(f"--direction must be forward, backward or both, got {args.direction!r}")
    p = _params_from(args)
    loads = None if args.load is None else _grid(args.load, "--load")
    m = step_map(p, args.mode, _grid(args.amplitude, "--amplitude"), _grid(args.frequency, "--frequency"), loads,
                 dirs, periods=args.periods, workers=args.workers, scheduler=args.scheduler)
    csv = out / f"step_map_{args.mode}.csv"
    m.to_csv(csv)
    png = out / f"step_map_{args.mode}.png"
    _save(lambda fig: m.plot(ax=fig.subplots()), png, (7, 4.5))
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


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors as one line on stderr (`main` returns 2)."""

    def error(self, message):
        raise CLIError(f"{self.prog}: error: {message} (see {self.prog} --help)")


def main(argv=None):
    """Run the command line with `argv` (default ``sys.argv[1:]``); return the exit status."""
    parser = _Parser(prog="stickskid", description="stick-skid micropositioner toolkit")
    sub = parser.add_subparsers(dest="command", required=True)
    for add, _ in COMMANDS.values():
        add(sub)
    try:
        args = parser.parse_args(argv)
    except CLIError as exc:
        print(exc, file=sys.stderr)
        return 2
    try:
        return COMMANDS[args.command][1](args)
    except (CLIError, ValueError, TypeError, OSError) as exc:
        print(f"stickskid {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stickskid {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except SystemError as exc:
        # Ctrl-C inside a compiled function surfaces as a SystemError whose context is the interrupt
        if isinstance(exc.__context__, KeyboardInterrupt):
            print(f"stickskid {args.command}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        raise


def _one_line(exc):
    return " ".join(str(exc).split()) or type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
