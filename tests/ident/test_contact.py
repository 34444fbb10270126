"""The contact from measured steps: recovery of known mu_s and q33, and the refusal of what steps cannot see."""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import (IdentifiabilityError, Parameters, Sawtooth, SkidRecord, StepData, contact_identifiability,
                            identify_contact, step_map, with_layer_frequencies)

P = Parameters.dynamic()
AMPS = np.linspace(0.0, 60.0, 13)   # 5 V apart, the threshold (12.3 V) inside


def _measured(truth, seed, freqs=(9800.0,)):
    return StepData.from_map(step_map(truth, "linear", AMPS, freqs, workers=1, progress=False), noise=0.02,
                             seed=seed)


@pytest.fixture(scope="module")
def measured():
    return _measured(P, 0)


def test_identifiability_steps_see_mu_s_and_q33_not_the_sliding_contact(measured):
    rep = contact_identifiability(measured, P, workers=1)
    assert set(rep.fixed) == {"mu_s", "q33"}
    assert set(rep.free) == {"mu_c", "sigma0", "sigma1", "sigma2", "v_s"}
    # far above the threshold the step is gain q33 d33 A / ri: d ln step / d ln q33 = 1 (to 10 %)
    assert abs(rep.sensitivity[rep.names.index("q33")] - 1.0) < 0.1
    # the sliding friction only adds rs mu_c N to the layer's couple: it turns phi by k rs mu_c N / ri,
    # k = q33 e s11 / (2 ri S), against the step's swing q33 d33 A / ri; ten times that bound at the
    # smallest stepping amplitude (15 V) leaves mu_c's effect on a step around a thousandth
    k = P.q33 * P.e * P.s11 / (2 * P.ri * P.S)
    bound = k * P.rs * P.mu_c * P.N / (P.q33 * P.d33 * 15.0)
    assert rep.sensitivity[rep.names.index("mu_c")] < 10 * bound < 2e-3
    assert "mu_s^+1.00" in " ".join(rep.combinations())


def test_mu_c_is_refused_naming_it_and_the_measurement_that_fixes_it(measured):
    with pytest.raises(IdentifiabilityError) as info:
        identify_contact(measured, P, fit=("mu_s", "mu_c"), workers=1)
    msg = str(info.value)
    assert info.value.free == ("mu_c",)
    assert "leave `mu_c` free" in msg and "sliding friction force" in msg and "mu_s^+1.00" in msg
    assert "give a skid record at >= " in msg and "MHz" in msg


def test_mu_c_from_a_skid_record_on_a_layer_tuned_to_nothing():
    # a layer whose ringing decides the re-stick (640 / 410 kHz, zeta 0.03), mu_c 0.8 mu_s; its skid
    # record (two skids of 60 V at 9800 Hz, 50 MHz, 0.3 pm of noise) with a map of 9 amplitudes; the
    # prior 30 % off in mu_s, mu_c and q33. The record sees mu_c through the bending of the layer by the
    # sliding torque (about 0.4 pm per unit ln mu_c); the map through the threshold (mu_s N / q33)
    truth = dataclasses.replace(with_layer_frequencies(P, 640e3, 0.03, 410e3, 0.03), mu_c=0.8 * P.mu_s)
    m = step_map(truth, "linear", np.linspace(0.0, 60.0, 9), workers=1, progress=False)
    rec = SkidRecord.simulate(truth, "linear", Sawtooth(amplitude=60.0), periods=2, sample_rate=5e7,
                              noise_std=3e-13, seed=4)
    data = dataclasses.replace(StepData.from_map(m, noise=0.02, seed=4), skid_record=rec)
    prior = dataclasses.replace(truth, mu_s=1.3 * truth.mu_s, mu_c=0.7 * truth.mu_c, q33=0.7 * truth.q33)
    res = identify_contact(data, prior, fit=("mu_s", "mu_c", "q33"), workers=1)
    assert res.success and "mu_c" in res.identifiability.fixed
    for name in ("mu_s", "mu_c", "q33"):
        e = res.estimates[name]
        z = np.log(e.value / getattr(truth, name)) / (e.stderr / e.value)
        assert abs(z) < 3.5 and abs(e.value / getattr(truth, name) - 1) < 0.05, (name, e)


@pytest.mark.parametrize("fit, match", [(("N",), "the load is an input"), (("d33",), "can inform"),
                                        ((), "at least one"), (("mu_s", "mu_s"), "no name twice")])
def test_bad_fit_lists_are_refused(measured, fit, match):
    with pytest.raises(ValueError, match=match):
        identify_contact(measured, P, fit=fit, workers=1)


def test_recovers_mu_s_from_a_prior_30_percent_off(measured):
    prior = dataclasses.replace(P, mu_s=1.3 * P.mu_s, mu_c=0.7 * P.mu_c)
    res = identify_contact(measured, prior, fit=("mu_s",), workers=1)
    e = res.estimates["mu_s"]
    assert res.success and abs(e.value / P.mu_s - 1) < 0.03 and e.covers(P.mu_s)
    # the threshold alone (bisected to 0.25 V on 12.3 V) fixes mu_s to about 1 %
    assert e.stderr / e.value < 0.02
    assert res.params.mu_c == prior.mu_c and res.params.N == prior.N
    assert 0.3 < res.chi2 < 3.0                      # the residuals are the noise
    assert all(f > 90 for f in res.fit_per_curve.values())


def test_recovers_a_seeded_random_plant():
    # a plant drawn from the box of the closed-loop campaign; the prior is the nominal set
    rng = np.random.default_rng(7)
    mu_s = P.mu_s * rng.uniform(0.8, 1.2)
    truth = dataclasses.replace(P, N=P.N * rng.uniform(0.7, 1.3), mu_s=mu_s, mu_c=0.8 * mu_s,
                                q33=P.q33 * rng.uniform(0.9, 1.1))
    data = _measured(truth, 1)
    res = identify_contact(data, dataclasses.replace(P, N=truth.N), fit=("mu_s", "q33"), workers=1)
    for name in ("mu_s", "q33"):
        e = res.estimates[name]
        z = np.log(e.value / getattr(truth, name)) / (e.stderr / e.value)
        assert abs(z) < 3.5, (name, e, getattr(truth, name))
    assert abs(res.params.mu_s / truth.mu_s - 1) < 0.05


def test_reads_the_file_and_plots(tmp_path, measured):
    import matplotlib

    matplotlib.use("Agg")
    measured.write(tmp_path / "m.csv")
    res = identify_contact(tmp_path / "m.csv", P, fit=("mu_s",), workers=1)
    assert res.data.source.endswith("m.csv")
    assert "mu_s" in res.table()
    assert len(res.plot().axes) == 2
