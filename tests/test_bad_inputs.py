"""Bad and edge inputs through the API: a refusal naming the argument, the value and the rule,
before any work; or a run that is correct.

One table of (what is called, the exception expected, a fragment of its message).
"""

import dataclasses
import json
import math
import signal
import subprocess
import sys
import tempfile
import time
import tracemalloc
import types
from pathlib import Path

import numpy as np
import pytest

from stickskid_ctrl import (Parameters, PiecewiseLinear, PlantState, PositioningController, PositionSensor, Sawtooth,
                            measure_steps, simulate)
from stickskid_ctrl.cli import main
from stickskid_ctrl.ident import identify_contact, identify_piezo
from stickskid_ctrl.ident.experiment import Excitation, Experiment, simulate_experiment, with_layer_frequencies
from stickskid_ctrl.ident.labels import check_labels
from stickskid_ctrl.positioning import run_closed_loop
from stickskid_ctrl.ident.dataio import RecordFormatError, ResponseRecord, read_record, write_record
from stickskid_ctrl.sim import _checks, _setup, _stick

P = Parameters.dynamic()
D = Sawtooth()
T3 = 3 * D.period


def _params(**changes):
    return lambda: dataclasses.replace(Parameters.paper(), **changes)


def _run(**kw):
    kw.setdefault("t_end", T3)
    params = kw.pop("params", P)
    drive = kw.pop("drive", D)
    return lambda: simulate(params, drive, "linear", **kw)


def _state(**changes):
    base = PlantState.rest("linear", params=P)
    return _run(initial=dataclasses.replace(base, **changes))


def _continued(params=P, drive=D):
    def call():
        r = simulate(P, D, "linear", 1.5 * D.period)
        return simulate(params, drive, "linear", T3, initial=r)
    return call


def _target(target):
    # the controller's check reads only the stated travel; no need to design a whole controller
    travel = types.SimpleNamespace(travel={"linear": 1e-3, "angular": 3.0})
    return lambda: PositioningController.check_target(travel, target)


FS = 5e6  # Hz, the records' sampling


def _record(t0=0.0, n=400, fs=FS, **kw):
    t = t0 + np.arange(n) / FS
    U = 50.0 * np.sin(2 * np.pi * 1e5 * (t - t0))
    return ResponseRecord(t=t, U=U, signals={"dz": 1e-9 * U}, sample_rate=fs, **kw)


def _identify(**kw):
    return lambda: identify_piezo(_record(), Parameters.paper(), **kw)


FREE = read_record(Path(__file__).resolve().parents[1] / "identification" / "free_multisine_dynamic.csv")


def _swapped(rec, a, b, scale=1.0):
    cols = {"U": rec.U * scale, **rec.signals}
    cols[a], cols[b] = cols[b], cols[a]
    return dataclasses.replace(rec, U=cols["U"], signals={k: cols[k] for k in rec.signals})


def _identify_swapped(a, b, scale=1.0):
    return lambda: identify_piezo(_swapped(FREE, a, b, scale), Parameters.dynamic())


STEPS = Path(__file__).resolve().parents[1] / "identification" / "step_maps" / "steps_dynamic.csv"


def _written(tmp, **meta_changes):
    path = tmp / "rec.csv"
    write_record(_record(), path, units={"t": "us", "dz": "nm"})
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta.update(meta_changes)
    side.write_text(json.dumps(meta))
    return path


def _read_with(**meta_changes):
    def call():
        with tempfile.TemporaryDirectory() as tmp:
            return read_record(_written(Path(tmp), **meta_changes))
    return call


def _read_swapped():
    def call():
        with tempfile.TemporaryDirectory() as tmp:
            path = _written(Path(tmp))
            lines = path.read_text().splitlines()
            path.write_text("\n".join(["U,t,dz"] + lines[1:]) + "\n")
            return read_record(path)
    return call


CASES = {
    # --- parameter domains, from the model
    "mu_c=0 (g(V) vanishes)": (_params(mu_c=0.0), ValueError, "`mu_c` = 0.0 breaks the rule: must be finite and positive"),
    "sigma0=1e16 (sub-pm bristles)": (_params(sigma0=1e16), ValueError, "presliding deflection"),
    "mu_s < mu_c": (_params(mu_s=0.1), ValueError, "`mu_s` = 0.1 breaks the rule: must be >= mu_c"),
    "b1=1e-30 with a1=0 (1e29 Hz layer)": (_params(b1=1e-30), ValueError, "`a1` = 0.0 s^2, `b1` = 1e-30 s break"),
    "a2 tiny, b2=1 (overdamped, fast root)": (_params(a2=1e-30, b2=1.0), ValueError, "`a2` = 1e-30 s^2"),
    "N negative": (_params(N=-1.0), ValueError, "`N` = -1.0 breaks the rule"),
    "N NaN": (_params(N=float("nan")), ValueError, "`N` = nan breaks the rule: must be finite"),
    "N a bool": (_params(N=True), TypeError, "`N` must be a real number, got True"),
    # --- from_dict / from_json
    "from_dict N='abc'": (lambda: Parameters.from_dict({"N": "abc"}), TypeError, "`N` must be a real number, got 'abc'"),
    "from_dict N=None": (lambda: Parameters.from_dict({"N": None}), TypeError, "`N` must be a real number, got None"),
    "from_dict N=True": (lambda: Parameters.from_dict({"N": True}), TypeError, "`N` must be a real number, got True"),
    "from_dict unknown": (lambda: Parameters.from_dict({"Nload": 1.0}), ValueError, "unknown Parameters field(s) ['Nload']"),
    "from_dict a list": (lambda: Parameters.from_dict([1, 2]), TypeError, "must be a dict of field values, got list"),
    "from_json '[1,2]'": (lambda: Parameters.from_json("[1,2]"), ValueError, "must hold a JSON object"),
    "from_json broken text": (lambda: Parameters.from_json('{"N": 1,'), ValueError, "not valid JSON"),
    "from_json missing file": (lambda: Parameters.from_json("no/such/params.json"), FileNotFoundError,
                               "no/such/params.json"),
    # --- simulate's arguments
    "t_end NaN": (_run(t_end=float("nan")), ValueError, "`t_end` = nan s breaks the rule"),
    "t_end None": (_run(t_end=None), TypeError, "`t_end` must be a real number"),
    "t_end before start": (_run(t_end=0.0), ValueError, "must be a finite time after the start 0.0 s"),
    "t_end a string": (_run(t_end="3e-4"), TypeError, "`t_end` must be a real number"),
    "t_end a numpy array": (_run(t_end=np.array([T3])), TypeError, "`t_end` must be a real number"),
    "rtol 0": (_run(rtol=0.0), ValueError, "`rtol` = 0.0 breaks the rule: must be in (0, 1e-2]"),
    "atol wrong shape": (_run(atol=[1e-9, 1e-9]), ValueError, "`atol` = [1e-09, 1e-09] breaks the rule: must be a "
                                                              "scalar or have shape (5,)"),
    "atol 2-D": (_run(atol=np.ones((5, 1))), ValueError, "must be a scalar or have shape (5,)"),
    "atol negative": (_run(atol=-1e-9), ValueError, "`atol` = -1e-09 breaks the rule: must be positive"),
    "max_step 0": (_run(max_step=0.0), ValueError, "`max_step` = 0.0 s breaks the rule: must be positive"),
    "max_step negative": (_run(max_step=-1e-9), ValueError, "`max_step` = -1e-09 s"),
    "max_events -1": (_run(max_events=-1), ValueError, "`max_events` = -1 breaks the rule: must be in [0,"),
    "max_events 1.5": (_run(max_events=1.5), TypeError, "`max_events` must be an integer, got 1.5"),
    "max_steps 0": (_run(max_steps=0), ValueError, "`max_steps` = 0 breaks the rule: must be positive"),
    "sample_time 0": (_run(sample_time=0.0), ValueError, "`sample_time` = 0.0 s breaks the rule"),
    "output unknown": (_run(output="every"), ValueError, "`output` = 'every' breaks the rule"),
    "stick_solver unknown": (_run(stick_solver="euler"), ValueError, "`stick_solver` must be"),
    "drive returns a string": (_run(drive=lambda t: "12 V", t_end=1e-5), TypeError,
                               "`drive` must return a voltage (a real number, V); at t = 0.0 s it returned '12 V'"),
    "drive not callable": (_run(drive=5.0), TypeError, "`drive` must be a Sawtooth, a PiecewiseLinear or a callable"),
    "drive beyond the layer's tilt": (_run(drive=Sawtooth(amplitude=1e300)), ValueError,
                                      "`drive` reaches |U| = 1e+300 V, where the layer has no tilt"),
    "callable drive of 3 MV": (_run(drive=lambda t: 3e6, t_end=1e-5), ValueError,
                               "its voltage must stay below ri / (q33 |d33|) = 2e+06 V"),
    "zero-amplitude sawtooth": (lambda: Sawtooth(amplitude=0.0), ValueError, "`amplitude` = 0.0 V breaks the rule"),
    "sawtooth frequency NaN": (lambda: Sawtooth(frequency=float("nan")), ValueError, "`frequency` = nan Hz"),
    "t_end inf": (_run(t_end=math.inf), ValueError, "`t_end` = inf s breaks the rule"),
    "rtol NaN": (_run(rtol=float("nan")), ValueError, "`rtol` = nan breaks the rule"),
    "mode in capitals": (lambda: simulate(P, D, "LINEAR", T3), ValueError, "`mode` must be one of"),
    "max_samples a bool": (_run(max_samples=True), TypeError, "`max_samples` must be an integer, got True"),
    "breakpoints with NaN": (lambda: PiecewiseLinear([0, 1e-4, 2e-4], [0, np.nan, 0]), ValueError, "must be finite"),
    "breakpoints going back": (lambda: PiecewiseLinear([0, 2e-4, 1e-4], [0, 1, 0]), ValueError, "strictly increasing"),
    "from_json NaN field": (lambda: Parameters.from_json('{"N": NaN}'), ValueError, "`N` = nan breaks the rule"),
    "from_json 1e400": (lambda: Parameters.from_json('{"N": 1e400}'), ValueError, "`N` = inf breaks the rule"),
    "from_json empty string": (lambda: Parameters.from_json(""), ValueError, "the empty string ''"),
    "record of NaN": (lambda: ResponseRecord(t=np.arange(9) / FS, U=np.ones(9), signals={"dz": np.full(9, np.nan)},
                                             sample_rate=FS), ValueError, "`dz` has non-finite values"),
    "measure_steps periods 0": (lambda: measure_steps(P, "linear", D, periods=0), ValueError,
                                "`periods` = 0.0 breaks the rule"),
    # --- output bounded before the run
    "t_end 1e300": (_run(t_end=1e300), ValueError, "more than `max_samples` = 5000000"),
    "sample_time 1e-13": (_run(sample_time=1e-13), ValueError, "pass output='periods'"),
    "fall_time 1e-12 (default samples)": (_run(drive=Sawtooth(fall_time=1e-12)), ValueError,
                                          "a `sample_time` of at least"),
    "1e6 periods at the default output": (_run(t_end=1e6 * D.period), ValueError, "more than `max_samples`"),
    # --- initial states
    "y of length 0": (_state(y=np.zeros(0)), ValueError, "`initial.y` must have shape (5,)"),
    "y of length 1": (_state(y=np.zeros(1)), ValueError, "got shape (1,)"),
    "y of length 3": (_state(y=np.zeros(3)), ValueError, "got shape (3,)"),
    "y with NaN": (_state(y=np.array([0, np.nan, 0, 0, 0.0])), ValueError, "every entry must be finite"),
    "phase 7": (_state(phase=7), ValueError, "`initial.phase` = 7 breaks the rule: must be 0 (stick) or 1"),
    "t NaN": (_state(t=float("nan")), ValueError, "`initial.t` = nan s"),
    "h negative": (_state(h=-1.0), ValueError, "`initial.h` = -1.0 s"),
    "skid without a sign": (_state(phase=1), ValueError, "in skid with `s_ref` = 0"),
    "mode mismatch": (lambda: simulate(P, D, "angular", T3, initial=PlantState.rest("linear")), ValueError,
                      "`initial` is a state of mode 'linear'"),
    # --- positioning
    "sensor latency 1 s": (lambda: PositioningController(P, sensor=PositionSensor(latency=1.0)), ValueError,
                           "more than the 50 the fine-loop design takes"),
    "sensor latency 50 ms": (lambda: PositioningController(P, sensor=PositionSensor(latency=0.05)), ValueError,
                             "use a sensor with a latency of at most 0.005 s"),
    "sensor latency 1 ms at 300 Hz": (lambda: PositioningController(P, sensor=PositionSensor(latency=1e-3)),
                                      ValueError, "lower `bandwidth` below 238 Hz"),
    "closed loop t_max NaN": (lambda: run_closed_loop(P, None, t_max=float("nan")), ValueError,
                              "`t_max` = nan s breaks the rule: must be positive"),
    "closed loop t_max 0": (lambda: run_closed_loop(P, None, t_max=0), ValueError, "`t_max` = 0.0 s"),
    "target as strings": (_target(("1e-6", "0")), TypeError, "`target x` must be a real number (m), got '1e-6'"),
    "target a string": (_target("1e-6,0"), TypeError, "`target` must be a pair"),
    "target NaN": (_target((float("nan"), 0.0)), ValueError, "`target x` = nan m breaks the rule"),
    # --- identification records
    "in-memory sample_rate half the t column's": (lambda: _record(fs=2.5e6), ValueError,
                                                 "`sample_rate` disagrees with `t`: sample_rate = 2500000.0 Hz, "
                                                 "but the t column is sampled at 5000000"),
    "sidecar sample_rate 5.04e6 for 5 MHz data": (_read_with(sample_rate=5.04e6), RecordFormatError,
                                                  "rec.json: column `sample_rate`"),
    "stick condition without a mode": (lambda: _record(condition={"kind": "stick"}), ValueError,
                                       "a stick condition names its 'mode'"),
    "sidecar stick without a mode": (_read_with(condition={"kind": "stick"}), RecordFormatError,
                                     "column `condition`"),
    "t and U labels swapped": (_read_swapped(), RecordFormatError, "time is strictly increasing"),
    "U and dz labels swapped": (_identify_swapped("U", "dz"), ValueError,
                                "columns `U` and `dz` look swapped: dz follows the record's stated excitation"),
    "U and dx_C labels swapped": (_identify_swapped("U", "dx_C"), ValueError, "columns `U` and `dx_C` look swapped"),
    "dx_C and dz labels swapped": (_identify_swapped("dx_C", "dz"), ValueError,
                                   "columns `dz` and `dx_C` look swapped: well below its mode dz has the sign of "
                                   "q31 d31 U"),
    "U in millivolts": (_identify_swapped("U", "U", scale=1e3), ValueError,
                        "column `U` peaks at 1e+04 V from the offset, 1000 times the record's stated excitation"),
    # --- identification options
    "identify max_nfev 0": (_identify(max_nfev=0), ValueError, "`max_nfev` = 0 breaks the rule: must be positive"),
    "identify max_nfev negative": (_identify(max_nfev=-5), ValueError, "`max_nfev` = -5 breaks the rule"),
    "identify max_nfev 2.5": (_identify(max_nfev=2.5), TypeError, "`max_nfev` must be an integer, got 2.5"),
    "identify max_nfev a bool": (_identify(max_nfev=True), TypeError, "`max_nfev` must be an integer, got True"),
    "identify lags 0": (_identify(lags=0), ValueError, "`lags` = 0 breaks the rule: must be positive"),
    "identify lags 'auto'": (_identify(lags="auto"), TypeError, "`lags` must be an integer, got 'auto'"),
    "identify_contact max_nfev 0": (lambda: identify_contact(STEPS, P, max_nfev=0), ValueError,
                                    "`max_nfev` = 0 breaks the rule: must be positive"),
    # --- continuation
    "other Parameters": (_continued(params=dataclasses.replace(P, N=0.03)), ValueError,
                         "`initial` is a state of other Parameters (N = 0.02, not 0.03); pass `initial=state.detach()`"),
    "a drive that jumps": (_continued(drive=Sawtooth(amplitude=120.0, t0=1.4 * D.period)), ValueError,
                           "the layer would see a voltage step"),
}


@pytest.mark.parametrize("call, exc, fragment", list(CASES.values()), ids=list(CASES))
def test_bad_input_is_refused_before_any_work(call, exc, fragment):
    start = time.process_time()
    with pytest.raises(exc) as info:
        call()
    assert fragment in str(info.value)
    # refused before the work: well under a second of CPU (the slowest case, a continuation,
    # runs 1.5 drive periods first, a few ms)
    assert time.process_time() - start < 1.0


@pytest.mark.parametrize("mode", ["linear", "angular"])
def test_a_layer_without_transversal_effect_runs(mode):
    # d31 = 0 is in the domain (a layer with no transversal effect): the paper set must run,
    # and the step is then rs times the swing of phi alone (docs/model.md §10), as with d31
    p = dataclasses.replace(Parameters.paper(), d31=0.0)
    r = simulate(p, D, mode, T3)
    ref = simulate(Parameters.paper(), D, mode, T3)
    assert r.success
    # dx_C is the only thing d31 changes and it is common to both ends of a period: steps
    # agree to the stress part of dx_C (e s13 sigma, < 1e-3 of the step)
    assert np.allclose(r.period_displacement, ref.period_displacement, rtol=1e-3)


def test_a_layer_without_transversal_effect_runs_on_the_command_line(tmp_path, capsys):
    # `stickskid simulate --set d31=0` ended in a ZeroDivisionError traceback
    assert main(["simulate", "--set", "d31=0", "--params", "paper", "--periods", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "2 of 2 periods, linear: mean step 37." in out  # the paper's step (docs/model.md §10)


def test_a_record_starting_at_100_s_reads_back_as_written(tmp_path):
    # 8 significant digits cannot tell 100.0000002 s from 100 s: t gets the digits its interval needs
    rec = _record(t0=100.0)
    write_record(rec, tmp_path / "late.csv")
    back = read_record(tmp_path / "late.csv")
    assert np.allclose(back.t - 100.0, rec.t - 100.0, rtol=0, atol=1e-4 / FS)  # 1e-4 of an interval
    assert back.sample_rate == FS


def test_a_byte_order_mark_is_not_part_of_the_header(tmp_path):
    path = _written(tmp_path)
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    side = path.with_suffix(".json")
    side.write_bytes(b"\xef\xbb\xbf" + side.read_bytes())
    assert read_record(path).signal_names == ("dz",)


def test_detach_continues_on_purpose():
    r = simulate(P, D, "linear", 1.5 * D.period)
    q = dataclasses.replace(P, N=0.03)
    assert simulate(q, D, "linear", T3, initial=r.final_state.detach()).success


def test_a_continuation_at_a_new_drive_of_the_same_voltage_is_accepted():
    # at a period boundary every Sawtooth is at 0 V: a new amplitude there is a legitimate change
    r = simulate(P, D, "linear", 2 * D.period)
    more = simulate(P, Sawtooth(amplitude=100.0), "linear", T3, initial=r)
    assert more.success and more.period_displacement.size == 1


# ------------------------------------------------------------------ the command line
def _cli_cases(tmp):
    broken = tmp / "broken.json"
    broken.write_text('{"N": 1,')
    listed = tmp / "list.json"
    listed.write_text("[1, 2]")
    afile = tmp / "afile"
    afile.write_text("")
    return {
        "mu_c=0": (["simulate", "--set", "mu_c=0"], "`mu_c` = 0.0 breaks the rule"),
        "sigma0=1e16": (["simulate", "--set", "sigma0=1e16"], "presliding deflection"),
        "--set NAME without =": (["simulate", "--set", "N"], "--set expects NAME=VALUE"),
        "--set N=abc": (["simulate", "--set", "N=abc"], "not a number"),
        "--set N=nan": (["simulate", "--set", "N=nan"], "`N` = nan breaks the rule"),
        "--params broken.json": (["simulate", "--params", str(broken)], f"{broken}"),
        "--params a JSON list": (["simulate", "--params", str(listed)], "must hold a JSON object"),
        "--params missing file": (["simulate", "--params", str(tmp / "nope.json")], "nope.json"),
        "--periods abc": (["simulate", "--periods", "abc"], "argument --periods: invalid int value"),
        "--periods 0": (["simulate", "--periods", "0"], "--periods must be a positive integer"),
        "--sample-time 1e-13": (["simulate", "--sample-time", "1e-13"], "--sample-time 1e-13 s gives"),
        "--sample-time nan": (["simulate", "--sample-time", "nan"], "--sample-time must be a positive number"),
        "--amplitude 1e300": (["simulate", "--amplitude", "1e300"], "where the layer has no tilt"),
        "--periods 1e11 (the disk)": (["simulate", "--periods", "100000000000"], "MB free under"),
        "--periods -5": (["simulate", "--periods", "-5"], "--periods must be a positive integer, got -5"),
        "--set =1": (["simulate", "--set", "=1"], "unknown parameter ''"),
        "--params ''": (["simulate", "--params", ""], "not 'paper', 'dynamic' or an existing Parameters JSON file"),
        "map of 1e8 amplitudes": (["map", "--amplitude", "1:2:100000000"], "at most 10000 points per axis"),
        "track beyond the travel": (["track", "--x", "1e10", "--theta", "0"], "beyond the stated travel"),
        "--output every": (["simulate", "--output", "every"], "--output must be 'samples' or 'periods'"),
        "--out is a file": (["simulate", "--out", str(afile)], "exists and is not a folder"),
        "--out unwritable": (["simulate", "--out", "/proc/stickskid-out"], "cannot write there"),
        "--fall-time beyond the period": (["simulate", "--fall-time", "1e-3"], "`fall_time` + `lull`"),
        "--amplitude nan": (["simulate", "--amplitude", "nan"], "`amplitude` = nan"),
        "--mode sideways": (["simulate", "--mode", "sideways"], "--mode must be"),
        "demo --out a file": (["demo", "--out", str(afile)], "exists and is not a folder"),
        "demo --sample-time 0": (["demo", "--sample-time", "0"], "--sample-time must be a positive number"),
        "identify a missing record": (["identify", str(tmp / "none.csv"), "--out", str(tmp / "f.json")], "none.json"),
        "identify --out a folder": (["identify", str(tmp / "none.csv"), "--out", str(tmp)], "is a folder"),
        "identify --out unwritable": (["identify", str(tmp / "none.csv"), "--out", "/proc/x/f.json"],
                                      "cannot write there"),
        "track without --theta": (["track", "--x", "1e-6"], "the following arguments are required: --theta"),
        "track --x abc": (["track", "--x", "abc", "--theta", "0"], "argument --x: invalid float value"),
        "track --model missing": (["track", "--x", "1e-6", "--theta", "0", "--model", str(tmp / "m.json")],
                                  "--model"),
        "map --amplitude a:b": (["map", "--amplitude", "a:b"], "--amplitude expects START:STOP:COUNT"),
        "linearise --mode sideways": (["linearise", "--mode", "sideways"], "--mode must be"),
        "no command": ([], "the following arguments are required: command"),
    }


@pytest.mark.parametrize("case", [
    "mu_c=0", "sigma0=1e16", "--set NAME without =", "--set N=abc", "--set N=nan", "--params broken.json",
    "--params a JSON list", "--params missing file", "--periods abc", "--periods 0", "--sample-time 1e-13",
    "--sample-time nan", "--amplitude 1e300", "--periods 1e11 (the disk)", "--periods -5", "--set =1",
    "--params ''", "map of 1e8 amplitudes", "track beyond the travel", "--output every", "--out is a file", "--out unwritable", "--fall-time beyond the period",
    "--amplitude nan", "--mode sideways", "demo --out a file", "demo --sample-time 0", "identify a missing record",
    "identify --out a folder", "identify --out unwritable", "track without --theta", "track --x abc",
    "track --model missing", "map --amplitude a:b", "linearise --mode sideways", "no command",
])
def test_cli_bad_input_is_one_line_and_exit_2(case, tmp_path, capsys):
    argv, fragment = _cli_cases(tmp_path)[case]
    if argv and argv[0] == "simulate" and "--out" not in argv:
        argv = argv + ["--out", str(tmp_path / "out")]
    start = time.process_time()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert fragment in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert time.process_time() - start < 1.0  # refused before the work


def test_cli_ctrl_c_ends_with_one_line_and_keeps_the_rows(tmp_path):
    # a long run streamed to CSV; Ctrl-C once rows are on disk: exit 130, one line, whole rows kept
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "stickskid_ctrl.cli", "simulate", "--periods", "1000000",
                             "--params", "dynamic", "--output", "periods", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv = out / "trajectory_linear.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if csv.exists() and csv.stat().st_size > 20_000:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    # a fresh process may first say, once, that it compiles the kernels (a stale or empty cache)
    err = "".join(line for line in err.splitlines(keepends=True) if "compiling the simulation kernels" not in line)
    assert err.count("\n") == 1 and "interrupted after" in err and "Traceback" not in err
    lines = csv.read_text().splitlines()
    assert len(lines) > 100 and all(line.count(",") == 10 for line in lines)
    t = np.array([float(line.split(",")[0]) for line in lines[1:]])
    assert np.allclose(np.diff(t), D.period, rtol=1e-9)  # period ends, none lost or repeated


# ------------------------------------------------------------------ the step budget bounds every loop
def test_the_exact_stick_path_stops_at_the_step_budget():
    # a layer so fast that its grid of dtmin (1/32 of the fastest modal period) would hold 1e20
    # points per ramp, and a bound of |T| that never clears mu_s N: the loop must stop at `limit`
    p, md = _setup.setup(P, "linear", D.u_max, "linear", False)
    md = md._replace(dtmin=1e-28)
    na = md.lam.shape[0]
    y = np.zeros(5)
    y[md.act] = 1e-4 * np.arange(1, md.act.size + 1)  # a state off rest: the modes' bound exceeds |T| itself
    w, p0, p1, zt = (np.zeros(na, dtype=np.complex128) for _ in range(4))
    cnt = np.zeros(1)
    _stick.stick_segment(0.0, 1e-8, y, 0.0, 0.0, 1e300, md, w, p0, p1, zt, cnt, 10.0)  # fills w, p0, p1
    bound0 = max(abs(md.Dout[0] * 0.0 + (md.Cout[0] @ p0).real), 0.0) + np.sum(np.abs(md.Cout[0] * w))
    T0 = abs((md.Cout[0] @ (w + p0)).real)
    assert bound0 > (1 + 1e-9) * T0  # so a mu_s N between them keeps the loop on the fine grid
    cnt[0] = 0.0
    tau, event, _ = _stick.stick_segment(0.0, 1e-4, y, 0.0, 0.0, 0.5 * (T0 + bound0), md, w, p0, p1, zt, cnt,
                                         1e5)
    assert not event and tau < 1e-4 and cnt[0] == 100_000


@pytest.mark.parametrize("stick_solver", ["linear", "rk"])
def test_a_run_at_its_step_budget_ends_and_says_which_budget(stick_solver):
    # every phase counts against max_steps: the exact stick path and the Runge-Kutta skid
    r = simulate(P, D, "linear", T3, max_steps=40, stick_solver=stick_solver)
    assert not r.success and r.t[-1] < T3
    assert "more than `max_steps` = 40 integrator steps" in r.message and "pass a larger `max_steps`" in r.message
    assert r.stats["naccept"] + r.stats["nreject"] + r.stats["n_linear_checks"] <= 40


def test_numpy_scalars_are_times():
    # a float32 end time is a time like any other (the "must be a finite time" refusal)
    r = simulate(P, D, "linear", np.float32(2 * D.period), sample_time=np.float64(D.period / 4))
    assert r.success and r.period_displacement.size == 1


# ------------------------------------------------------------------ swapped labels, on seeded random layers
@pytest.mark.parametrize("seed", range(4))
def test_swapped_labels_are_told_from_the_physics_of_random_layers(seed):
    # modes anywhere in 100 kHz .. 2 MHz with damping 0.3 % .. 50 %, each excitation kind: the record as
    # simulated passes (and its segments), with the right prior or a wrong one; each swap is refused naming its two columns
    rng = np.random.default_rng([seed, 10])
    f1, f2 = np.exp(rng.uniform(np.log(1e5), np.log(2e6), 2))
    z1, z2 = np.exp(rng.uniform(np.log(0.003), np.log(0.5), 2))
    truth = with_layer_frequencies(P, f1, z1, f2, z2)
    exp = Experiment(excitation=Excitation(("multisine", "prbs", "chirp", "multisine")[seed]), duration=0.2e-3,
                     log_start=(0.0, 0.0, 0.0, 0.05e-3)[seed])  # the last logged late: the drive starts at t = 0
    rec = simulate_experiment(truth, exp, seed=seed)
    for prior in (truth, Parameters.paper(), P):
        check_labels(rec, prior)
    check_labels(rec.segment(300, rec.t.size), P)
    for a, b in (("U", "dz"), ("U", "dx_C"), ("dx_C", "dz")):
        with pytest.raises(ValueError, match="look swapped") as info:
            check_labels(_swapped(rec, a, b), P)
        assert f"`{a}`" in str(info.value) and f"`{b}`" in str(info.value)


def test_the_output_budget_counts_what_a_sample_costs():
    # the refusal's estimate (BYTES_PER_SAMPLE) against the traced peak of a 200,000-sample run
    t_end = 10 * D.period
    simulate(P, D, "linear", t_end, sample_time=t_end / 1000)  # compiled and warmed outside the trace
    tracemalloc.start()
    r = simulate(P, D, "linear", t_end, sample_time=t_end / 200_000)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert r.success and r.t.size > 200_000
    # within 10 %: the sample arrays dominate; the events and the result's small arrays are the rest
    assert 0.9 < peak / r.t.size / _checks.BYTES_PER_SAMPLE < 1.1
