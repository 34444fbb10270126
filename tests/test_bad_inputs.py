"""Bad and edge inputs through the API: a refusal naming the argument, the value and the rule,
before any work; or a run that is correct.

One table of (what is called, the exception expected, a fragment of its message).
"""

import dataclasses
import time

import numpy as np
import pytest

from stickskid_ctrl import Parameters, PlantState, Sawtooth, simulate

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


def test_detach_continues_on_purpose():
    r = simulate(P, D, "linear", 1.5 * D.period)
    q = dataclasses.replace(P, N=0.03)
    assert simulate(q, D, "linear", T3, initial=r.final_state.detach()).success


def test_a_continuation_at_a_new_drive_of_the_same_voltage_is_accepted():
    # at a period boundary every Sawtooth is at 0 V: a new amplitude there is a legitimate change
    r = simulate(P, D, "linear", 2 * D.period)
    more = simulate(P, Sawtooth(amplitude=100.0), "linear", T3, initial=r)
    assert more.success and more.period_displacement.size == 1
