"""What a lab log adds to the layer's response, in the model and in the fit.

The model's nuisance terms against independent references (python-control,
analytic filters), then records of an untuned layer with one nuisance each,
fitted as a user with that log would: each gives back the layer within the
benchmark's tolerances, names the nuisance in the result and estimates it
with an interval that holds the truth.
"""

import dataclasses
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg

from stickskid_ctrl import Parameters
from stickskid_ctrl.ident.dataio import read_record, write_record
from stickskid_ctrl.ident.diagnosis import Diagnosis, alias_refusal
from stickskid_ctrl.ident.experiment import Experiment, simulate_experiment, with_layer_frequencies
from stickskid_ctrl.ident.identify import identify_piezo, linear_model, simulate_model
from stickskid_ctrl.ident.model import SampledResponse, measurement_model
from stickskid_ctrl.ident.nuisance import Sensor, ar_polynomial, fit_ar, reflection_coefficients, sensor_filter

# a layer tuned to nothing: neither of the dynamic set's frequencies, six times its damping
LAYER = with_layer_frequencies(Parameters.dynamic(), 640e3, 0.03, 410e3, 0.03)
FREE = {"kind": "free"}
FS = 5e6


def _layer_errors(res, truth):
    (f1, z1), (f2, z2) = truth.layer_frequencies()
    (g1, y1), (g2, y2) = res.params.layer_frequencies()
    return max(abs(g1 / f1 - 1), abs(g2 / f2 - 1)), max(abs(y1 / z1 - 1), abs(y2 / z2 - 1))


def _check_layer(res, truth):
    df, dz = _layer_errors(res, truth)
    assert df < 0.005 and dz < 0.10, (df, dz)  # the benchmark's tolerances
    cov = res.covers(truth)
    # one seed: a right 95 % interval misses with 5 %, so only |z| < 4 is asked of each
    for k in ("f1", "zeta1", "f2", "zeta2"):
        e = res.estimates[k]
        true = dict(zip(("f1", "zeta1", "f2", "zeta2"), np.ravel(truth.layer_frequencies())))[k]
        assert cov[k] or abs(math.log(e.value / true)) < 4 * e.stderr / e.value, k


def _drive(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.standard_normal(n)) * 0.5  # a smooth-ish random voltage


# ---------------------------------------------------------------- the model
@pytest.mark.parametrize("order", [1, 2])
def test_sensor_filter_is_minus_3_db_at_its_bandwidth(order):
    fc = 2e6
    A, B, C = sensor_filter(1 / (2 * math.pi * fc), order)
    H = lambda f: C @ np.linalg.solve(2j * math.pi * f * np.eye(order) - A, B)  # noqa: E731
    assert abs(H(0.0)) == pytest.approx(1.0, rel=1e-12)
    assert abs(H(fc)) == pytest.approx(1 / math.sqrt(2), rel=1e-12)
    # far above: -20 dB per decade and order
    assert abs(H(100 * fc)) == pytest.approx(100.0**-order, rel=1e-3)


def test_ar_polynomial_and_reflections_invert_each_other():
    k = np.array([0.9, -0.5, 0.3])
    a = ar_polynomial(k)
    assert np.all(np.abs(np.roots(a)) < 1)  # |k| < 1: stable (Levinson)
    assert np.allclose(reflection_coefficients(a), k, atol=1e-12)
    # BIC picks AR(1) of an AR(1) process and recovers its pole
    rng = np.random.default_rng(0)
    v = np.zeros(20000)
    w = rng.standard_normal(v.size)
    for i in range(1, v.size):
        v[i] = 0.95 * v[i - 1] + w[i]
    order, a = fit_ar(v)
    assert order == 1 and a[1] == pytest.approx(-0.95, abs=0.01)  # se of the pole ~ sqrt((1 - 0.95^2)/n) = 0.002


@pytest.mark.parametrize("delay_samples", [2.0, 0.37, 3.6])
def test_delayed_sensed_response_matches_python_control(delay_samples):
    # layer and first-order sensors as one python-control system on a grid of
    # ts / 100, which holds every sample time (so that its linear interpolation
    # of U is the record's, kinks at the samples) and every t_k - d
    n, ts = 400, 1 / FS
    U = _drive(n)
    A, B, C = linear_model(LAYER, FREE, ["dx_C", "dz"])
    As, Bs, Cs = sensor_filter(1 / (2 * math.pi * 2e6), 1)
    sensor = control.ss(As, Bs[:, None], Cs[None, :], 0)
    sys = control.append(sensor, sensor) * control.ss(A, B[:, None], C, 0)
    t = np.arange(n) * ts
    d = delay_samples * ts
    grid = np.arange(100 * (n - 1) + 1) * (ts / 100)
    x0 = -np.linalg.solve(sys.A, sys.B[:, 0]) * U[0]  # rest at U[0], as before the record
    ref = control.forced_response(sys, grid, np.interp(grid, t, U), X0=x0, return_x=False).outputs
    ok = t >= d
    want = ref[:, np.round((t[ok] - d) / (ts / 100)).astype(int)]
    y = simulate_model(LAYER, FREE, ["dx_C", "dz"], U, FS, delay={"dx_C": d, "dz": d},
                       sensor={"dx_C": (2e6, 1), "dz": (2e6, 1)})
    scale = np.max(np.abs(ref), axis=1)
    assert np.all(np.max(np.abs(y[ok].T - want), axis=1) < 1e-7 * scale)  # python-control's own step error
    assert np.allclose(y[~ok], y[0])  # before the delay has passed: rest


def test_free_response_matches_python_control():
    n = 300
    A, B, C = measurement_model(LAYER, FREE, ["dx_C", "dz"])
    model = SampledResponse(A, B, C, 1 / FS)
    rng = np.random.default_rng(1)
    x0 = rng.standard_normal(A.shape[0]) * np.array([1e-6, 1e0, 1e-9, 1e-3])  # phi, phi', dx_C, dx_C'
    ref = control.initial_response(control.ss(A, B[:, None], C, 0), np.arange(n) / FS, X0=x0).outputs
    y = np.einsum("kis,s->ik", model.free_response(n), x0)
    assert np.allclose(y, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))


def test_delayed_free_response_is_the_matrix_exponential():
    # signal i answers the state x0 at the first sample from t = d_i on: C_i expm(A (t - d_i)) x0,
    # here by scipy's Pade exponential of the balanced matrix, not the modal form
    n, ts, delays = 300, 1 / FS, (2.37, 0.6)
    A, B, C = measurement_model(LAYER, FREE, ["dx_C", "dz"], {"dz": (1 / (2 * math.pi * 2e6), 1)})
    model = SampledResponse(A, B, C, ts)
    rng = np.random.default_rng(2)
    x0 = rng.standard_normal(4) * np.array([1e-6, 1e0, 1e-9, 1e-3])  # the layer's states only
    y = np.einsum("kis,s->ik", model.free_response(n, delays, 4), x0)
    Ab, T = scipy.linalg.matrix_balance(A * ts, permute=False)
    x = np.concatenate((x0, [0.0]))
    for i, d in enumerate(delays):
        k = np.arange(n)
        ok = k >= d
        ref = np.array([C[i] @ T @ scipy.linalg.expm(Ab * (kk - d)) @ np.linalg.solve(T, x) for kk in k[ok]])
        assert np.allclose(y[i, ok], ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))  # both exact to ~1e-12
        assert np.all(y[i, ~ok] == 0)  # before the delayed first sample: nothing yet


# ------------------------------------------------------------ the records
def _record(seed=3, **kw):
    log_start = kw.pop("log_start", 0.0)
    exp = Experiment(duration=0.6e-3, log_start=log_start, sensor=Sensor(**kw))
    return simulate_experiment(LAYER, exp, seed=seed)


def test_record_that_does_not_start_at_rest():
    # logged 0.15 ms into the drive: the first samples ring
    rec = _record(log_start=0.15e-3)
    res = identify_piezo(rec, Parameters.paper())
    assert not res.diagnosis.at_rest
    assert res.success, res.message
    assert res.model["initial"] == "estimated" and res.initial_state is not None
    _check_layer(res, LAYER)
    # and a lab that says it started at rest gets the refusal-free fit of a wrong model, told so
    told = identify_piezo(dataclasses.replace(rec, starts_at_rest=True), Parameters.paper(), trend="none",
                          delay="none", sensor="none", noise="white")
    assert not told.success and "does not explain" in told.message


OTHER_LAYER = with_layer_frequencies(Parameters.dynamic(), 870e3, 0.012, 280e3, 0.02)


@pytest.mark.parametrize("layer, delay, duration, seed", [(LAYER, 0.4e-6, 0.6e-3, 3),
                                                         (OTHER_LAYER, 2.074525568882674e-07, 1e-3, 1635070161)],
                         ids=["2 samples", "1.04 samples"])
def test_delayed_record_is_fitted_not_called_an_alias(layer, delay, duration, seed):
    # 2 samples: seen before the fit. 1.04 samples on a faster layer (a record of the lab
    # benchmark once refused as an alias at 5.87 MHz): a spare numerator tap takes the delay
    # up, so the whole-sample look sees none and, without a delay, the alias one sample rate
    # up fits best; given a delay too, the alias refines onto the resonance below Nyquist
    rec = simulate_experiment(layer, Experiment(duration=duration, sensor=Sensor(delay=delay)), seed=seed)
    res = identify_piezo(rec, Parameters.paper())
    assert res.success, res.message
    _check_layer(res, layer)
    for n in rec.signal_names:
        e = res.nuisances[f"delay[{n}]"]
        assert abs(e.value - delay) < 4 * e.stderr, n


def test_alias_refusal_names_a_diagnosed_delay():
    diag = Diagnosis(delay={"dz": 2}, delay_evidence={"dz": 1e3}, transient_evidence={"dz": 0.0},
                     noise_order={"dz": 0}, noise_pole={"dz": 0.0})
    msg = alias_refusal(5.6e6, FS, diag, 1 / FS)
    assert "above the Nyquist" in msg and "dz lags the drive by about 2 samples" in msg and "`delay=`" in msg


def test_coloured_noise_gets_a_noise_model_and_honest_intervals():
    rec = _record(noise_pole=0.95)
    res = identify_piezo(rec, Parameters.paper())
    assert res.success, res.message
    assert all(d.white for d in res.diagnostics.values())  # the innovations are white
    _check_layer(res, LAYER)
    for n in rec.signal_names:
        e = res.nuisances[f"ar1[{n}]"]
        assert abs(e.value + 0.95) < 4 * e.stderr, n  # v_k = 0.95 v_(k-1) + w_k: a1 = -0.95


def test_offset_and_drift_are_estimated():
    rec = _record(offset=0.05, drift=0.02)
    res = identify_piezo(rec, Parameters.paper())
    assert res.success, res.message
    _check_layer(res, LAYER)
    n_est = res.n_estimation
    span = (rec.t[n_est - 1] - rec.t[0]) / (rec.t[-1] - rec.t[0])  # the drift is over the estimation part
    for n in rec.signal_names:
        ptp = 2 * rec.sensor["noise_std"][n] / rec.sensor["noise_level"]  # noise std = level * ptp / 2
        mid = 0.5 * (rec.t[0] + rec.t[n_est - 1])
        true_offset = ptp * (0.05 + 0.02 * (mid - rec.t.mean()) / np.ptp(rec.t))
        for what, truth in (("offset", true_offset), ("drift", ptp * 0.02 * span)):
            e = res.nuisances[f"{what}[{n}]"]
            assert abs(e.value - truth) < 4 * e.stderr, (n, what)


@pytest.fixture(scope="module")
def sensor_records():
    """Records of LAYER through a 2 MHz sensor of each order (0.4 ms: 26 decay times of 410 kHz)."""
    return {order: simulate_experiment(LAYER, Experiment(duration=0.4e-3, sensor=Sensor(bandwidth=2e6, order=order)),
                                       seed=3) for order in (1, 2)}


def test_sensor_bandwidth_on_request(sensor_records):
    rec = sensor_records[1]
    res = identify_piezo(rec, Parameters.paper(), sensor=1, initial="rest", trend="none", delay="none",
                         noise="white")
    assert res.success, res.message
    _check_layer(res, LAYER)
    for n in rec.signal_names:
        e = res.nuisances[f"bandwidth[{n}]"]
        assert e.ci95[0] < 2e6 < e.ci95[1] or abs(math.log(e.value / 2e6)) < 4 * e.stderr / e.value, n


def test_sensor_behind_a_delay_is_found_though_the_delay_alone_passes():
    # a 3.1 MHz first-order sensor behind a 0.45 us delay, 3 % white noise: a delay alone takes up
    # the sensor's phase lag (about tau at low frequency) and leaves residuals that pass the
    # whiteness test, but not its gain droop, 2 % at 640 kHz ((f / fc)^2 / 2), which the damping
    # then takes (zeta1 8 standard errors high); fitted with the sensor, the layer is right
    rec = simulate_experiment(LAYER, Experiment(duration=0.6e-3, noise=0.03,
                                                sensor=Sensor(bandwidth=3.1e6, delay=0.45e-6)), seed=3)
    res = identify_piezo(rec, Parameters.paper(), initial="rest", trend="none", noise="white")
    assert res.success, res.message
    assert res.model["delay"] == {"dx_C": "estimated", "dz": "estimated"}
    assert res.model["sensor"]["dx_C"] == "estimated, order 1"  # (dx_C sees 640 kHz, a fifth of fc)
    _check_layer(res, LAYER)
    e = res.nuisances["bandwidth[dx_C]"]
    assert abs(math.log(e.value / 3.1e6)) < 4 * e.stderr / e.value


@pytest.mark.parametrize("order", [1, 2])
def test_sensor_order_is_decided_by_the_data(order, sensor_records):
    # nothing said about the sensor (the other nuisances ruled out, to keep the fit short):
    # found, and its order the one the data fit better. On dx_C (640 kHz, a third of the 2 MHz
    # bandwidth) the orders differ by far more than the noise: the first-order gain loses
    # x^2 / 2 = 5 % at x = f / fc, the Butterworth x^4 / 2 = 0.5 %.
    rec = sensor_records[order]
    res = identify_piezo(rec, Parameters.paper(), initial="rest", trend="none", delay="none", noise="white")
    assert res.success, res.message
    assert res.model["sensor"]["dx_C"] == f"estimated, order {order}"
    _check_layer(res, LAYER)
    e = res.nuisances["bandwidth[dx_C]"]
    assert abs(math.log(e.value / 2e6)) < 4 * e.stderr / e.value


def test_sensor_order_the_data_cannot_tell_stays_first():
    # dz alone sees a 280 kHz mode through a first-order sensor of 4 MHz: the orders' gains
    # differ by (f / fc)^2 / 2 = 0.25 % there, and their evidence n ln(RSS1 / RSS2) is a few
    # units either way (+1.6 on seed 5, where the smaller residual sum was the Butterworth's);
    # below ORDER_EVIDENCE the first order, the default, is kept, and the damping is right
    layer = with_layer_frequencies(Parameters.dynamic(), 870e3, 0.012, 280e3, 0.02)
    (_, _), (f2, z2) = layer.layer_frequencies()
    for seed in range(6):
        rec = simulate_experiment(layer, Experiment(duration=0.6e-3, signals=("dz",), sensor=Sensor(bandwidth=4e6)),
                                  seed=seed)
        res = identify_piezo(rec, Parameters.paper(), initial="rest", trend="none", delay="none", noise="white")
        assert res.success, res.message
        assert res.model["sensor"] == {"dz": "estimated, order 1"}, seed
        for k, true in (("f2", f2), ("zeta2", z2)):
            e = res.estimates[k]
            assert abs(math.log(e.value / true)) < 4 * e.stderr / e.value, (seed, k)  # one seed: |z| < 4


def test_sidecar_lab_fields_round_trip_and_are_used(tmp_path):
    sensors = {"dx_C": Sensor(delay=0.4e-6), "dz": Sensor(delay=0.4e-6, bandwidth=2e6, order=2)}
    rec = simulate_experiment(LAYER, Experiment(duration=0.6e-3, sensor=sensors), seed=3)
    rec = dataclasses.replace(rec, starts_at_rest=True, delay={"dx_C": 0.4e-6, "dz": 0.4e-6},
                              sensor_bandwidth={"dz": 2e6}, sensor_order={"dz": 2})
    path = tmp_path / "lab.csv"
    write_record(rec, path, digits=12)
    back = read_record(path)
    assert back.starts_at_rest is True and back.delay == rec.delay
    assert back.sensor_bandwidth == {"dz": 2e6} and back.sensor_order == {"dz": 2}
    res = identify_piezo(back, Parameters.paper())
    assert res.model["delay"] == {"dx_C": "known", "dz": "known"} and "delay[dz]" not in res.nuisances
    assert res.model["initial"] == "rest" and res.model["sensor"] == {"dz": "known, order 2"}
    assert res.success, res.message
    _check_layer(res, LAYER)


def test_lab_dataset_is_regenerated_by_its_script(tmp_path, identification_script):
    # the committed lab log is what identification/make_datasets.py writes: the CSV byte for
    # byte, the sidecar to the last digits of its noise figures (the solver's rounding)
    here = Path(__file__).resolve().parents[2] / "identification"
    identification_script("make_datasets").main(tmp_path, names=["lab_multisine"])
    assert (tmp_path / "lab_multisine.csv").read_bytes() == (here / "lab_multisine.csv").read_bytes()
    new, old = (json.loads((d / "lab_multisine.json").read_text()) for d in (tmp_path, here))
    std_new, std_old = new["sensor"].pop("noise_std"), old["sensor"].pop("noise_std")
    assert std_new.keys() == std_old.keys()
    assert all(math.isclose(std_new[k], std_old[k], rel_tol=1e-9) for k in std_new)
    assert new == old and new["starts_at_rest"] is False
