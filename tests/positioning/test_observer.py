"""The Kalman observer (stickskid_ctrl.positioning.observer): its models, its steady state, what it learns."""

import dataclasses
import math

import control
import numpy as np
import pytest
import scipy.integrate
from filterpy.kalman import KalmanFilter

from stickskid_ctrl import Parameters, PiecewiseLinear, Sawtooth, simulate
from stickskid_ctrl.analysis.linear import discrete_stick_model, linearize_stick
from stickskid_ctrl.analysis.reach import reachability
from stickskid_ctrl.analysis.steps import analytic_step_gain, analytic_threshold
from stickskid_ctrl.positioning.observer import AxisObserver, fine_model
from stickskid_ctrl.positioning.sensor import PositionSensor

P = Parameters.dynamic()
MODES = ("linear", "angular")


@pytest.mark.parametrize("mode", MODES)
def test_fine_model_is_the_zoh_model_plus_an_exact_ramp_term(mode):
    dt = 2e-6
    m = fine_model(P, mode, dt)
    zoh = discrete_stick_model(P, mode, dt)
    np.testing.assert_allclose(m.Phi, zoh.A, rtol=1e-8, atol=1e-12 * np.abs(zoh.A).max())
    np.testing.assert_allclose(m.Gamma0, zoh.B[:, 0], rtol=1e-8, atol=1e-12 * np.abs(zoh.B).max())
    # the ramp term: x(dt) from rest under U = t (1 V/s), integrated independently
    G = linearize_stick(P, mode)
    A, B = G.A, G.B[:, 0]
    scale = np.abs(m.Gamma1) + 1e-300
    sol = scipy.integrate.solve_ivp(lambda t, x: (A @ (x * scale) + B * t) / scale, (0, dt), np.zeros(A.shape[0]),
                                    method="DOP853", rtol=1e-11, atol=1e-14)
    np.testing.assert_allclose(sol.y[:, -1] * scale, m.Gamma1, rtol=1e-6)


@pytest.mark.parametrize("mode", MODES)
def test_fine_model_static_gain_is_the_push_pull_residual(mode):
    # docs/model.md §7 and §11: x = (rs q33 d33 / ri + q31 d31) U, theta = (rs/R) q33 d33 U / ri + q31 d31 U / (R + rs + e)
    p = P
    if mode == "linear":
        g = p.rs * p.q33 * p.d33 / p.ri + p.q31 * p.d31
    else:
        g = p.rs / p.R * p.q33 * p.d33 / p.ri + p.q31 * p.d31 / (p.R + p.rs + p.e)
    m = fine_model(p, mode, 20e-6)
    assert m.dc_gain == pytest.approx(g, rel=1e-9)
    # and the sampled model holds it: (I - Phi)^-1 Gamma0 mapped to the position
    xs = np.linalg.solve(np.eye(m.Phi.shape[0]) - m.Phi, m.Gamma0)
    assert m.c @ xs + m.d == pytest.approx(g, rel=1e-6)


@pytest.mark.parametrize("mode", MODES)
def test_fine_filter_steady_state_gain_equals_dlqe(mode):
    # a larger drift than the default so that the filter converges in a few hundred samples
    obs = AxisObserver(P, mode, PositionSensor(), drift=(1e-6 if mode == "linear" else 1e-4))
    F, G, H, Qw, R = obs.fine_matrices()
    kf = KalmanFilter(dim_x=F.shape[0], dim_z=1)
    kf.F, kf.H, kf.Q, kf.R = F, H, G @ Qw @ G.T, R
    kf.P = np.diag(np.r_[1e-12, np.zeros(F.shape[0] - 1)])
    for _ in range(3000):
        kf.predict()
        kf.update(np.zeros((1, 1)))
    # the states span 1e-10 rad to 1e-9 m: solve the Riccati equation in states scaled by
    # their standard deviations (a diagonal similarity x = T x~, exact in exact arithmetic)
    T = np.diag(np.sqrt(np.diag(kf.P_prior)))
    Ti = np.linalg.inv(T)
    Ls, Ps, _ = control.dlqe(Ti @ F @ T, Ti @ G, H @ T, Qw, R)
    Pd = T @ Ps @ T
    # python-control's predictor gain is A K for filterpy's filter gain K; P is the prior covariance.
    # In units of each state's standard deviation per standard deviation of the innovation:
    sS = math.sqrt((H @ kf.P_prior @ H.T + R).item())
    k_fp = (Ti @ F @ kf.K).ravel() * sS
    k_lqe = Ls.ravel() * sS
    assert k_fp[0] == pytest.approx(k_lqe[0], rel=1e-7)  # the bias b: what the position estimate rests on
    # the stick states are barely observable (gains < 1e-4 std per std): the Riccati equation is
    # ill-conditioned there and dlqe's solution is good to about 1e-3 std, filterpy's to rounding
    np.testing.assert_allclose(k_fp, k_lqe, rtol=0, atol=2e-3)
    np.testing.assert_allclose(kf.P_prior[0, 0], Pd[0, 0], rtol=1e-7)

    def riccati_residual(Pp):
        S = H @ Pp @ H.T + R
        nxt = F @ Pp @ F.T + kf.Q - F @ Pp @ H.T @ np.linalg.inv(S) @ H @ Pp @ F.T
        return np.abs(Ti @ (nxt - Pp) @ Ti).max()

    assert riccati_residual(kf.P_prior) < 1e-10
    # the closed-form steady-state std of the held estimate agrees with the Riccati solution
    post = kf.P_post
    assert obs.steady_state_std() == pytest.approx(math.sqrt((H @ post @ H.T).item()), rel=1e-3)


def _readings(params, mode, drive, t_end, sensor, initial=None):
    r = simulate(params, drive, mode, t_end, initial=initial, sample_time=sensor.period)
    k = np.rint(r.t / sensor.period).astype(np.int64)
    sel = (r.t == k * sensor.period) & (k >= 1)
    if initial is not None:
        sel &= r.t > initial.final_state.t
    return r, r.t[sel], sensor.open().read(mode, k[sel], r.position[sel])


@pytest.mark.parametrize("mode", MODES)
def test_coarse_filter_learns_step_and_fine_gain_of_a_plant_unlike_its_model(mode):
    # the plant's q33 is 6 % above the model's: steps and push-pull residual differ
    plant = dataclasses.replace(P, q33=1.06)
    sensor = PositionSensor(seed=4)
    obs = AxisObserver(P, mode, sensor)
    d = Sawtooth(t0=0.0)
    n = 40
    r, t, z = _readings(plant, mode, d, n * d.period, sensor)
    obs.add_drive(0.0, n * d.period, d)
    obs.process(t, z)
    sk, sg = math.sqrt(obs.coarse_kf.P[1, 1]), obs.fine_gain_std
    kappa_true = r.period_displacement[1:].mean() / d.amplitude
    g_true = fine_model(plant, mode, sensor.period).dc_gain
    # truth recovered within 4 standard deviations the filter claims, and better than the model knew
    assert abs(obs.kappa - kappa_true) < 4 * sk
    assert abs(obs.kappa - kappa_true) < 0.2 * abs(analytic_step_gain(P, mode) - kappa_true)
    assert abs(obs.fine_gain - g_true) < 4 * sg
    assert abs(obs.fine_gain - g_true) < 0.5 * abs(fine_model(P, mode, sensor.period).dc_gain - g_true)
    x, s = obs.estimate(n * d.period)
    assert abs(x - r.position[-1]) < 4 * s
    # the step model's estimate is far better than one reading
    assert s < 0.2 * sensor.noise(mode)


@pytest.mark.parametrize("mode", MODES)
def test_held_estimate_averages_the_noise_and_skips_lost_samples(mode):
    sensor = PositionSensor(seed=8, dropout=0.3)
    obs = AxisObserver(P, mode, sensor, drift=1e-15)
    U = 40.0
    t_end = 2000 * sensor.period
    drive = PiecewiseLinear([0.0, t_end], [U, U])
    # start the plant at its equilibrium at U (hold the voltage for a while first)
    warm = simulate(P, PiecewiseLinear([0.0, 1e-3], [0.0, U]), mode, 1e-3)
    r = simulate(P, PiecewiseLinear([1e-3, 1e-3 + t_end], [U, U]), mode, 1e-3 + t_end, initial=warm,
                 sample_time=sensor.period)
    k = np.rint(r.t / sensor.period).astype(np.int64)
    sel = (r.t == k * sensor.period) & (r.t > 1e-3)
    z = sensor.open().read(mode, k[sel] - k[sel][0] + 1, r.position[sel])
    tt = r.t[sel] - 1e-3
    obs.add_drive(0.0, t_end, drive)
    obs.process(tt, z)
    n_valid = int(np.isfinite(z).sum())
    assert obs.n_lost == z.size - n_valid
    x, s = obs.estimate(t_end, U=U)
    # the average of n_valid readings: std sqrt(R / n), the true position within 4 of it
    assert s == pytest.approx(math.sqrt(sensor.variance(mode) / n_valid), rel=0.02)
    assert abs(x - r.position[-1]) < 4 * s


@pytest.mark.parametrize("mode", MODES)
def test_fine_filter_learns_the_plants_fine_gain_from_the_voltages_it_sees(mode):
    # the plant's q33 is 8 % above the model's: its push-pull residual (a difference of two terms) is
    # tens of percent above; a voltage ramp in stick and a hold, no step: the gain error is learnt
    # from the readings, and the held estimate is the true position within what the filter claims
    plant = dataclasses.replace(P, q33=1.08)
    sensor = PositionSensor(seed=5)
    obs = AxisObserver(P, mode, sensor)
    drive = PiecewiseLinear([0.0, 20e-3, 30e-3], [0.0, 100.0, 100.0])
    r, t, z = _readings(plant, mode, drive, 30e-3, sensor)
    obs.add_drive(0.0, 30e-3, drive)
    obs.process(t, z)
    g_true, g_model = fine_model(plant, mode, sensor.period).dc_gain, obs.g_model
    assert abs(g_true / g_model - 1) > 0.2
    assert abs(obs.fine_gain - g_true) < 4 * obs.fine_gain_std
    assert abs(obs.fine_gain - g_true) < 0.2 * abs(g_model - g_true)
    x, s = obs.estimate(30e-3, U=100.0)
    assert abs(x - r.position[-1]) < 4 * s
    # a gain taken as the model's would leave the estimate (g_true - g_model) 100 V off: beyond 4 s
    assert abs(g_true - g_model) * 100.0 > 4 * s


def test_estimate_predicts_the_steps_whose_readings_are_still_on_their_way():
    sensor = PositionSensor(seed=2)
    obs = AxisObserver(P, "linear", sensor)
    d = Sawtooth(amplitude=100.0, direction=-1, t0=0.0)
    n = 6
    r, t, z = _readings(P, "linear", d, n * d.period, sensor)
    obs.add_drive(0.0, n * d.period, d)
    first = t <= d.period
    obs.process(t[first], z[first])
    x1, s1 = obs.estimate(d.period)
    x6, s6 = obs.estimate(n * d.period)
    assert x6 - x1 == pytest.approx(-(n - 1) * obs.kappa * 100.0, rel=1e-12)
    assert s6 > s1
    assert abs(x6 - r.position[-1]) < 4 * s6


@pytest.mark.parametrize("mode", MODES)
def test_analytic_threshold_predicts_the_hybrid_plants(mode):
    # stick_limit_slope over the slope jump at the ramp's top (linear model) against the
    # bisection on the hybrid plant: the jump's transient is what breaks static friction
    est = analytic_threshold(P, mode)
    measured = reachability(P, mode).threshold
    assert est == pytest.approx(measured, rel=0.1)
