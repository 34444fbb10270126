"""Identification of the layer's a1, b1, a2, b2: the model, the estimator, its errors."""

import dataclasses
import json
import math
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.signal

from stickskid_ctrl import Parameters
from stickskid_ctrl.cli import main
from stickskid_ctrl.ident.dataio import read_record, write_record
from stickskid_ctrl.ident.experiment import Excitation, Experiment, simulate_experiment, with_layer_frequencies
from stickskid_ctrl.ident.identify import identify_piezo, linear_model, simulate_model
from stickskid_ctrl.ident.linear_estimate import steiglitz_mcbride

TRUTH = Parameters.dynamic()
OTHER = with_layer_frequencies(TRUTH, 750e3, 0.01, 320e3, 0.008)
LAYER = ("a1", "b1", "a2", "b2")
DATASETS = Path(__file__).resolve().parents[2] / "identification"


@pytest.fixture(scope="module")
def clean_free():
    # 0.5 ms at 5 MHz: 8 decay times of the 500 kHz mode (1/(zeta w) = 64 us)
    return simulate_experiment(TRUTH, Experiment(duration=0.5e-3, noise=0.0))


@pytest.fixture(scope="module")
def clean_stick():
    exp = Experiment(condition="stick", excitation=Excitation("chirp", amplitude=0.05), duration=0.5e-3,
                     signals=("dz", "x"), noise=0.0)
    return simulate_experiment(TRUTH, exp)


def _noisy(rec, level, seed):
    # the sensor rule of simulate_experiment: std = level * half peak-to-peak
    rng = np.random.default_rng(seed)
    sig = {n: y + level * 0.5 * np.ptp(y) * rng.standard_normal(y.size) for n, y in rec.signals.items()}
    return dataclasses.replace(rec, signals=sig)


def _z(res, truth, name):
    """Error of ln(value) in standard errors."""
    e = res.estimates[name]
    return math.log(e.value / getattr(truth, name)) / (e.stderr / e.value)


def _layer_errors(res, truth):
    (f1, z1), (f2, z2) = truth.layer_frequencies()
    (g1, y1), (g2, y2) = res.params.layer_frequencies()
    return abs(g1 / f1 - 1), abs(y1 / z1 - 1), abs(g2 / f2 - 1), abs(y2 / z2 - 1)


# ------------------------------------------------------------------ the model
def test_model_is_the_plant(clean_free, clean_stick):
    # the record comes from the hybrid plant's nonlinear equations by RK at
    # rtol 1e-9; the model is the exact linear propagation: they differ by the
    # solver error and O(phi^2) ~ 1e-8
    for rec in (clean_free, clean_stick):
        y = simulate_model(TRUTH, rec.condition, rec.signal_names, rec.U, rec.sample_rate)
        for i, name in enumerate(rec.signal_names):
            ref = rec.signals[name]
            assert np.max(np.abs(y[:, i] - ref)) < 1e-6 * np.max(np.abs(ref)), name


@pytest.mark.parametrize("hold", ["linear", "zero"])
def test_propagation_matches_python_control_and_scipy(hold, clean_free):
    rec = clean_free.segment(0, 1500)
    A, B, C = linear_model(TRUTH, rec.condition, rec.signal_names)
    x0 = -np.linalg.solve(A, B) * rec.U[0]  # rest at U[0]
    t = rec.t - rec.t[0]
    if hold == "linear":  # python-control interpolates the input linearly
        ref = control.forced_response(control.ss(A, B[:, None], C, 0), t, rec.U, X0=x0).outputs
    else:  # scipy's zero-order hold
        ref = scipy.signal.lsim((A, B[:, None], C, np.zeros((2, 1))), rec.U, t, X0=x0, interp=False)[1].T
    y = simulate_model(TRUTH, rec.condition, rec.signal_names, rec.U, rec.sample_rate, input_hold=hold)
    for i in range(2):
        assert np.max(np.abs(y[:, i] - ref[i])) < 1e-7 * np.max(np.abs(ref[i]))


@pytest.mark.parametrize("condition", [{"kind": "free"}, {"kind": "stick", "mode": "linear"},
                                       {"kind": "stick", "mode": "angular"}])
def test_apparent_axial_frequency_carries_the_hemisphere_inertia(condition):
    p = TRUTH
    # docs/model.md §6 with phi small: (ri a2 + k0 J) phi'' + ri b2 phi' + ri phi = q33 d33 U
    J = {"free": p.J_C, "linear": p.J_C + p.m * p.rs**2,
         "angular": (p.J_O * p.rs**2 + p.J_C * p.R * (p.R + p.rs)) / p.R**2}[condition.get("mode", "free")]
    k0 = p.q33 * p.e * p.s11 / (2 * p.ri * p.S)
    D = p.ri * p.a2 + k0 * J
    w_expected = math.sqrt(p.ri / D)
    zeta_expected = p.ri * p.b2 / (2 * D * w_expected)
    A, _, _ = linear_model(p, condition, ["dz"])
    lam = np.linalg.eigvals(A)
    axial = lam[np.argmin(np.abs(np.abs(lam) - w_expected))]
    assert abs(abs(axial) / w_expected - 1) < 1e-9
    assert abs(-axial.real / abs(axial) / zeta_expected - 1) < 1e-9
    # and the shift from the layer's own 500 kHz is real: 0.024 % free, more on the spindle
    assert abs(axial) / (2 * math.pi) < 5e5 * (1 - 1e-4)


def test_static_gains():
    # at rest at 10 V: dz = q33 d33 U (docs/model.md §10, sigma = 0) and dx_C = q31 d31 U
    y = simulate_model(TRUTH, {"kind": "free"}, ["dz", "dx_C", "phi"], np.full(3, 10.0), 5e6)
    assert y[-1, 0] == pytest.approx(TRUTH.q33 * TRUTH.d33 * 10.0, rel=1e-9)
    assert y[-1, 1] == pytest.approx(TRUTH.q31 * TRUTH.d31 * 10.0, rel=1e-9)
    assert y[-1, 2] == pytest.approx(TRUTH.q33 * TRUTH.d33 * 10.0 / TRUTH.ri, rel=1e-9)


def test_steiglitz_mcbride_removes_the_noise_bias_of_arx(clean_free):
    rec = _noisy(clean_free, 0.01, 0)
    A, _, _ = linear_model(TRUTH, rec.condition, ["dz"])
    lam = np.linalg.eigvals(A)
    axial = lam[np.argmin(np.abs(lam))]  # the slower, 500 kHz mode is the one dz sees
    zeta = -axial.real / abs(axial)
    ts = 1 / rec.sample_rate

    def damping(a):
        s = np.log(np.roots(a).astype(complex)) / ts
        s = s[s.imag > 0][0]
        return -s.real / abs(s)

    a_sm = steiglitz_mcbride(rec.U, rec.signals["dz"], 2).a
    a_arx = steiglitz_mcbride(rec.U, rec.signals["dz"], 2, iterations=0).a
    assert abs(damping(a_sm) / zeta - 1) < 0.05
    assert abs(damping(a_arx) / zeta - 1) > 0.3  # plain equation error: 1 % noise inflates the damping


# -------------------------------------------------------------- the estimator
@pytest.mark.parametrize("level", [0.01, 0.05])
def test_recovers_the_dynamic_set(level, clean_free):
    covered = np.zeros(4)
    seeds = range(6)
    for seed in seeds:
        res = identify_piezo(_noisy(clean_free, level, seed), Parameters.paper())
        assert res.success, res.message
        df1, dz1, df2, dz2 = _layer_errors(res, TRUTH)
        assert max(df1, df2) < 0.01 and max(dz1, dz2) < 0.10  # the accuracy asked: f to 1 %, zeta to 10 %
        covered += [res.covers(TRUTH)[k] for k in LAYER]
    # a calibrated 95 % interval misses 3 of 6 seeds with probability 0.2 %:
    # at least 4 of 6 per coefficient (the 50-seed coverage is the benchmark's)
    assert np.all(covered >= 4), covered


def test_other_set_with_a_prbs():
    rec = simulate_experiment(OTHER, Experiment(excitation=Excitation("prbs", f_max=2.5e6), duration=0.5e-3), seed=3)
    res = identify_piezo(rec, Parameters.dynamic())  # a prior 30 % off in frequency
    for k in LAYER:
        assert abs(_z(res, OTHER, k)) < 4, k  # |z| > 4 has probability 6e-5 for a right interval
    assert max(_layer_errors(res, OTHER)) < 0.01


def test_rolling_in_stick_accounts_for_the_hemisphere(clean_stick):
    res = identify_piezo(_noisy(clean_stick, 0.01, 0), Parameters.paper())
    for k in LAYER:
        assert abs(_z(res, TRUTH, k)) < 4, k
    # on the spindle the hemisphere adds k0 J / ri = 0.17 % to the apparent a2:
    # ignoring it would be off by hundreds of standard errors
    p = TRUTH
    offset = p.q33 * p.e * p.s11 / (2 * p.ri * p.S) * (p.J_C + p.m * p.rs**2) / p.ri
    assert offset / res.stderr["a2"] > 100


def test_skidding_stick_experiment_is_refused():
    exp = Experiment(condition="stick", excitation=Excitation("prbs", amplitude=5.0), duration=50e-6)
    with pytest.raises(ValueError, match=r"skidded .* lower the excitation `amplitude`"):
        simulate_experiment(TRUTH, exp)


def test_static_gains_are_fitted():
    truth = dataclasses.replace(TRUTH, q31=0.9, q33=1.15)
    rec = simulate_experiment(truth, Experiment(excitation=Excitation("step"), duration=0.5e-3), seed=2)
    res = identify_piezo(rec, TRUTH, gains=True)
    assert set(res.fitted) == {"a1", "b1", "a2", "b2", "q31", "q33"}
    for k in res.fitted:
        assert abs(_z(res, truth, k)) < 4, k


def test_fit_percent_is_what_the_noise_leaves(clean_free):
    data, other = _noisy(clean_free, 0.01, 11), _noisy(clean_free, 0.01, 12)
    res = identify_piezo(data, validation=other)
    for name in data.signal_names:
        # a right model leaves only the noise: fit = 100 (1 - sigma / std(y))
        y = clean_free.signals[name]
        expected = 100 * (1 - 0.01 * 0.5 * np.ptp(y) / np.std(y))
        assert res.fit_estimation[name] == pytest.approx(expected, abs=0.3)
        assert res.fit_validation[name] == pytest.approx(expected, abs=0.3)
        assert res.noise_std[name] == pytest.approx(0.01 * 0.5 * np.ptp(y), rel=0.05)
        assert res.diagnostics[name].white


def test_wrong_model_shows_in_the_residuals(clean_free):
    wrong = dataclasses.replace(TRUTH, a1=TRUTH.a1 * 1.05)  # transversal mode 2.5 % off, not fitted
    # (no nuisance terms: what a wrong layer leaves, no sensor or noise model is to take up)
    res = identify_piezo(_noisy(clean_free, 0.01, 0), wrong, fit=("a2", "b2"), initial="rest", trend="none",
                         delay="none", sensor="none", noise="white")
    assert not res.diagnostics["dx_C"].white
    assert res.diagnostics["dz"].white  # the axial channel does not see a1
    assert not res.success and "does not explain dx_C" in res.message


def test_result_table_and_params(clean_free):
    res = identify_piezo(_noisy(clean_free, 0.01, 1))
    text = res.table()
    for k in ("a1", "b1", "a2", "b2", "f1", "zeta2", "dx_C", "dz", "Ljung-Box"):
        assert k in text
    assert res.params.a2 == res.a2 and res.params.N == TRUTH.N  # prior kept where not fitted
    assert res.fit_time > 0 and res.n_estimation == round(0.7 * clean_free.t.size)


# ------------------------------------------------------------------- errors
def test_constant_input_is_refused(clean_free):
    rec = dataclasses.replace(clean_free, U=np.full(clean_free.t.size, 3.0))
    with pytest.raises(ValueError, match="constant input U = 3.0 V .* nothing to identify"):
        identify_piezo(rec)


def test_constant_signal_is_refused(clean_free):
    rec = dataclasses.replace(clean_free, signals={**clean_free.signals, "dz": np.zeros(clean_free.t.size)})
    with pytest.raises(ValueError, match="signal 'dz' is constant"):
        identify_piezo(rec)


@pytest.mark.parametrize("prior, what", [(TRUTH, "of `params`"), (Parameters.paper(), "estimated from the data")])
def test_short_record_is_refused(prior, what):
    rec = simulate_experiment(TRUTH, Experiment(duration=12e-6), seed=0)  # 4 periods of 500 kHz in estimation
    with pytest.raises(ValueError, match=rf"periods of the slowest resonance {what}.*at least 10 periods"):
        identify_piezo(rec, prior)


@pytest.mark.parametrize("prior, match", [
    (TRUTH, r"sample rate 1.5e\+06 Hz is below twice the resonance of `params`, 1e\+06 Hz"),
    # a quasi-static prior knows no resonance: the data show the 1 MHz mode above Nyquist
    (Parameters.paper(), r"resonance at 1e\+06 Hz, above the Nyquist frequency 7.5e\+05 Hz"),
])
def test_slow_sampling_is_refused(prior, match):
    exp = Experiment(sample_rate=1.5e6, excitation=Excitation(f_max=0.7e6), duration=0.5e-3)
    with pytest.raises(ValueError, match=match):
        identify_piezo(simulate_experiment(TRUTH, exp, seed=0), prior)


def test_bad_arguments(clean_free):
    with pytest.raises(TypeError, match="`data` must be a ResponseRecord"):
        identify_piezo({"t": 1})
    with pytest.raises(ValueError, match=r"`fit` = \['a3'\] breaks the rule"):
        identify_piezo(clean_free, fit=["a3"])
    with pytest.raises(ValueError, match=r"`holdout` = 1.5 breaks the rule"):
        identify_piezo(clean_free, holdout=1.5)


# --------------------------------------------------------- datasets and CLI
def test_datasets_are_there():
    names = {p.stem for p in DATASETS.glob("*.csv")}
    assert {"free_multisine_dynamic", "stick_chirp_dynamic", "free_prbs_other"} <= names
    assert all(p.with_suffix(".json").exists() for p in DATASETS.glob("*.csv"))


# (the lab log, with every nuisance, is fitted and checked by notebooks/identification.ipynb)
@pytest.mark.parametrize("csv", sorted(p for p in DATASETS.glob("*.csv") if not p.stem.startswith("lab_")),
                         ids=lambda p: p.stem)
def test_committed_datasets_give_back_their_truth(csv):
    rec = read_record(csv)
    assert rec.truth is not None
    res = identify_piezo(rec, Parameters.paper())
    for k in res.fitted:
        assert abs(_z(res, rec.truth, k)) < 4, k


def test_cli_identify(tmp_path, capsys, clean_free):
    path = tmp_path / "log.csv"
    write_record(_noisy(clean_free, 0.01, 4), path, units={"t": "us", "dx_C": "nm", "dz": "nm"})
    out = tmp_path / "fitted.json"
    assert main(["identify", str(path), "--params", "paper", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "zeta2" in printed and str(out) in printed
    fitted = Parameters.from_json(out)
    _, (f2, z2) = fitted.layer_frequencies()
    assert abs(f2 / 5e5 - 1) < 0.01 and abs(z2 / 0.005 - 1) < 0.1
    assert fitted.N == Parameters.paper().N  # the prior's contact is kept


def test_cli_bad_file_is_one_line_exit_2(tmp_path, capsys, clean_free):
    path = tmp_path / "bad.csv"
    write_record(clean_free.segment(0, 20), path)
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta["columns"]["dz"] = "parsec"
    side.write_text(json.dumps(meta))
    assert main(["identify", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown unit 'parsec'" in err and "bad.json" in err
