"""The skid's exponential steps in the Coulomb regime (sim._stiff) against independent references:
scipy's LSODA at rtol 1e-10 on the plant's own right-hand side, the Dormand-Prince path, the
phi-functions of an augmented matrix exponential."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from stickskid_ctrl import Parameters, Sawtooth, simulate
from stickskid_ctrl.model.friction import stribeck
from stickskid_ctrl.model.plant import SKID, SwitchKind, pack, rhs
from stickskid_ctrl.sim import _stiff

D = Sawtooth()


def _quasi_static_plants():
    """The paper set and two seeded plants from a wide box around it (a1 = b1 = 0: dx_C static)."""
    plants = [Parameters.paper()]
    for seed in (1, 2):
        rng = np.random.default_rng(seed)
        mu_c = rng.uniform(0.15, 0.22)
        plants.append(dataclasses.replace(Parameters.paper(), N=rng.uniform(0.6, 2.0), sigma0=10 ** rng.uniform(7.5, 8.5),
                                          sigma2=rng.uniform(0.2, 0.8), mu_c=mu_c, mu_s=mu_c + rng.uniform(0.03, 0.08),
                                          v_s=10 ** rng.uniform(-3.3, -2.9)))
    return plants


@pytest.mark.parametrize("p", _quasi_static_plants(), ids=["paper", "box1", "box2"])
def test_the_slide_agrees_with_lsoda_at_least_as_well_as_dormand_prince(p):
    """The second period's slide (its last skid onset to the slope's end, no event between)
    from the same state by both skid solvers and by LSODA at rtol 1e-10 (LSODA and Radau
    agree there to 1e-12 of the scales below)."""
    t1 = D.period + D.ramp_time + D.fall_time
    r = simulate(p, D, "linear", t1, sample_time=D.period)
    t_on = float(r.switch_t[r.switch_kind == SwitchKind.STICK_TO_SKID][-1])
    assert t_on > D.period + D.ramp_time and np.all(r.switch_t <= t_on)
    start = simulate(p, D, "linear", t_on * (1 + 1e-12), sample_time=D.period).final_state
    assert start.phase == SKID
    ref = solve_ivp(lambda t, y: rhs(y, D(t), p, "linear", SKID)[0], (start.t, t1), np.array(start.y),
                    method="LSODA", rtol=1e-10, atol=[1e-17, 1e-11, 1.0, 1.0, 1e-20]).y[:, -1]
    # scales: the peak stick angle, the slide's rate (the slope's), the sliding bristle deflection
    scale = np.array([p.q33 * p.d33 * D.u_max / p.ri, p.q33 * p.d33 * D.u_max / (p.ri * D.fall_time),
                      p.mu_c / p.sigma0])
    err, trials = {}, {}
    for solver in ("rk", "exponential"):
        e = simulate(p, D, "linear", t1, initial=start, skid_solver=solver, sample_time=D.period)
        assert e.success and e.switch_t.size == 0 and e.stats["skid_solver"] == solver
        err[solver] = np.abs(np.array(e.final_state.y)[[0, 1, 4]] - ref[[0, 1, 4]]) / scale
        trials[solver] = e.stats["naccept"] + e.stats["nreject"]
    # the exponential steps were taken (a fraction of the trials) ...
    assert trials["exponential"] < 0.95 * trials["rk"]
    # ... and are at least as accurate: the ringing's phase is exact in them, so their error
    # is 0.3-0.9 x Dormand-Prince's here; 1.2 x allows for the Dormand-Prince stretches they share
    assert np.all(err["exponential"] <= 1.2 * err["rk"] + 1e-12)
    # the error RK45 leaves after ~46 ringing cycles at rtol 1e-6 (measured 5e-4 to 1e-3 in phi_dot)
    assert np.all(err["exponential"] < 2e-3)


def test_whole_periods_agree_with_dormand_prince_to_the_tolerance():
    """Three paper-set periods (1 onset, 41 reversals, 1 re-stick each) by both skid solvers
    at rtol 1e-8: the same events, each at the same instant, the same steps."""
    p = Parameters.paper()
    rk = simulate(p, D, "linear", 3 * D.period, rtol=1e-8, skid_solver="rk")
    ex = simulate(p, D, "linear", 3 * D.period, rtol=1e-8)
    assert ex.stats["skid_solver"] == "exponential" and ex.stats["naccept"] < 0.8 * rk.stats["naccept"]
    assert np.array_equal(ex.switch_kind, rk.switch_kind)
    # events located to ~1e-15 s on states that differ by the tolerance: measured 3e-13 s
    assert np.allclose(ex.switch_t, rk.switch_t, rtol=0, atol=1e-5 * D.fall_time)
    # measured 6e-9 of a step; 1e-6 is the tolerance's hundredfold
    assert np.allclose(ex.period_displacement, rk.period_displacement, rtol=1e-6)
    stick = ex.phase == 0
    assert np.all(np.abs(ex.T[stick]) <= p.mu_s * p.N * (1 + 1e-9))


def _phi_ref(z, k):
    # phi_k(z) from the exponential of the (k+1) x (k+1) augmented matrix [[z, e1^T], [0, N]]
    M = np.zeros((k + 1, k + 1), dtype=complex)
    M[0, 0] = z
    M[np.arange(k), np.arange(1, k + 1)] = 1.0
    return scipy.linalg.expm(M)[0, k]


@pytest.mark.parametrize("z", [1e-9 + 2e-9j, 0.3 - 0.7j, 0.999j, 1.001, -1.2 + 0.5j, 14.0j - 0.01, -30.0])
def test_phi_functions_match_an_augmented_matrix_exponential(z):
    got = _stiff._phis(complex(z))
    for k in range(4):
        ref = _phi_ref(complex(z), k) if k else np.exp(z)
        assert abs(got[k] - ref) <= 1e-13 * abs(ref)


def test_coulomb_speed_is_where_the_stribeck_curve_is_mu_c_exactly():
    p = Parameters.paper()
    vc = _stiff.coulomb_speed(pack(p, "linear"))
    # above V_c the exponential term is under mu_c e^-39 (< an ulp of mu_c): the curve is mu_c to the bit,
    # so the bristle law the exponential steps solve in closed form is the model's own
    for v in np.geomspace(vc * (1 + 1e-12), 1e3 * vc, 50):
        assert stribeck(v, p.mu_c, p.mu_s, p.v_s) == p.mu_c == stribeck(-v, p.mu_c, p.mu_s, p.v_s)
    assert (p.mu_s - p.mu_c) * math.exp(-((vc / p.v_s) ** 2)) < math.ulp(p.mu_c) / 2


def test_skid_solver_is_checked_and_reported():
    with pytest.raises(ValueError, match="`skid_solver` must be 'auto', 'exponential' or 'rk', got 'implicit'"):
        simulate(Parameters.paper(), D, "linear", D.period, skid_solver="implicit")
    with pytest.raises(ValueError, match=r"`skid_solver` = 'exponential' needs a static transversal effect"):
        simulate(Parameters.dynamic(), D, "linear", D.period, skid_solver="exponential")
    assert simulate(Parameters.dynamic(), D, "linear", D.period).stats["skid_solver"] == "rk"
    assert simulate(Parameters.paper(), D, "linear", D.period, skid_solver="rk").stats["skid_solver"] == "rk"


def test_exponential_steps_keep_to_max_step():
    p = Parameters.paper()
    r = simulate(p, D, "linear", 2 * D.period, max_step=2e-9)
    assert r.success and r.stats["skid_solver"] == "exponential"
    on = r.switch_t[r.switch_kind == SwitchKind.STICK_TO_SKID]
    off = r.switch_t[r.switch_kind == SwitchKind.SKID_TO_STICK]
    skid_time = np.sum(off - on)
    assert r.stats["naccept"] >= skid_time / 2e-9


@pytest.mark.parametrize("D_, z, sig", [(2.0, 1.5 * np.exp(0.3j), -4e5), (0.2, 1.0 * np.exp(-1.0j), 3e5),
                                        (3.0, 1.0 * np.exp(2.5j), 0.0)])
def test_regime_time_is_where_the_bounded_oscillation_first_reaches_the_floor(D_, z, sig):
    """D + 2 Re(z e^(lambda tau)) >= 0 all over [0, tau] and tau is where it first fails (to the
    amplitude bound's slack), or tau = h when it never does; checked on a fine grid."""
    om = 1.43e8
    lam = complex(sig, om)
    h = 3 * 2 * math.pi / om
    tau = _stiff._regime_time(h, D_, z, np.conj(z), lam, np.conj(lam))
    grid = np.linspace(0.0, h, 200001)
    g = D_ + 2 * (z * np.exp(lam * grid)).real
    first = grid[np.argmax(g < 0)] if np.any(g < 0) else h
    assert 0.0 <= tau <= first + 1e-15
    assert np.all(g[grid <= tau] >= -1e-12)
    # the bound uses the amplitude's worst over [0, h]: it gives up at most that slack's worth of phase
    slack = math.acos(max(-1.0, min(1.0, -D_ / (2 * abs(z) * math.exp(max(sig, 0) * h))))) - math.acos(
        max(-1.0, min(1.0, -D_ / (2 * abs(z) * math.exp(min(sig, 0) * h)))))
    assert first - tau <= abs(slack) / om + 1e-3 * h or tau == 0.0
