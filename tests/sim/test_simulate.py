"""Physics of the hybrid plant: analytic limits, the paper's printed
equations, the switching rules, LuGre, continuation and solver convergence."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stickskid_ctrl import Parameters, PiecewiseLinear, Sawtooth, concatenate, simulate
from stickskid_ctrl.model.friction import bristle_rate, lugre_force, steady_state_force, stribeck
from stickskid_ctrl.model.plant import SKID, STICK, SwitchKind, rhs, stick_outputs

SETS = {"paper": Parameters.paper(), "dynamic": Parameters.dynamic()}
D = Sawtooth()


# ---------------------------------------------------------------- slow ramp
@pytest.mark.parametrize("name", ["paper", "dynamic"])
def test_slow_ramp_matches_quasi_static_formulas(name):
    """docs/model.md §10: on a slow ramp in stick, sin(phi) = q33 d33 U / ri and dx_C = q31 d31 U."""
    p = SETS[name]
    ramp = PiecewiseLinear([0.0, 1e-3], [0.0, 150.0])  # 0.15 V/us, ten times slower than the sawtooth
    r = simulate(p, ramp, "linear", 1e-3, sample_time=1e-6)
    assert r.success and r.n_switches == 0 and np.all(r.phase == STICK)
    late = r.t > 0.2e-3
    U = r.U[late]
    # Bound: the kink at t = 0 leaves a ringing of amplitude (dphi/dt)/omega in phi, under
    # 2.5e-8 rad for the slowest resonance here (500 kHz), i.e. < 1e-3 of phi at 30 V and up.
    sin_phi = p.q33 * p.d33 * U / p.ri
    assert np.allclose(np.sin(r.phi[late]), sin_phi, rtol=1e-3, atol=0)
    assert np.allclose(r.dx_C[late], p.q31 * p.d31 * U, rtol=2e-3, atol=0)


# --------------------------------------------------- the paper's printed laws
def _random_states(rng, n=20):
    return [
        np.array([rng.uniform(-1e-3, 1e-3), rng.uniform(-50, 50), rng.uniform(-5e-8, 5e-8),
                  rng.uniform(-0.1, 0.1), rng.uniform(-2e-9, 2e-9)])
        for _ in range(n)
    ]


def _printed_phidd(p, J, y, U, T_term):
    """(21)/(42) in stick and (30) in skid with a2 = b2 = 0, as printed."""
    phi = y[0]
    return (2 * p.ri * p.S * math.cos(phi) / (J * p.e * p.s11)) * (p.d33 * U - p.ri * math.sin(phi) / p.q33) - T_term


@pytest.mark.parametrize("mode", ["linear", "angular"])
def test_phi_ddot_equals_printed_stick_equations(mode):
    p = dataclasses.replace(Parameters.paper(), a1=1e-13, b1=1e-9)  # a2 = b2 = 0
    J = p.stick_inertia(mode)
    if mode == "angular":  # (19)
        assert J == pytest.approx((p.J_O * p.rs**2 + p.J_C * p.R * (p.R + p.rs)) / p.R**2, rel=1e-15)
    else:  # (40)
        assert J == pytest.approx(p.J_C + p.m * p.rs**2, rel=1e-15)
    rng = np.random.default_rng(1)
    for y in _random_states(rng):
        U = rng.uniform(-150, 150)
        dy, T = rhs(y, U, p, mode, STICK)
        assert dy[1] == pytest.approx(_printed_phidd(p, J, y, U, 0.0), rel=1e-12)
        # (45) linear, (24) with Correction 2 (R^2) angular
        gain = p.m * p.rs if mode == "linear" else p.J_O * p.rs / p.R**2
        assert T == pytest.approx(gain * dy[1], rel=1e-12)


def test_phi_ddot_equals_printed_skid_equation_30():
    p = Parameters.paper()
    rng = np.random.default_rng(2)
    for y in _random_states(rng):
        U = rng.uniform(-150, 150)
        dy, T = rhs(y, U, p, "linear", SKID)
        V = p.rs * y[1]
        g = p.mu_c + (p.mu_s - p.mu_c) * math.exp(-((V / p.v_s) ** 2))
        # (34): T = N (sigma0 a + (sigma1 + sigma2) rs phi' - sigma0 sigma1 a |rs phi'| / g)
        T34 = p.N * (p.sigma0 * y[4] + (p.sigma1 + p.sigma2) * V - p.sigma0 * p.sigma1 * y[4] * abs(V) / g)
        assert T == pytest.approx(T34, rel=1e-12, abs=1e-18)
        # (30): J_C phi'' = (2 ri S cos/(e s11)) (d33 U - ri sin/q33) - rs T
        phidd30 = (
            (2 * p.ri * p.S * math.cos(y[0]) / (p.e * p.s11)) * (p.d33 * U - p.ri * math.sin(y[0]) / p.q33)
            - p.rs * T34
        ) / p.J_C
        assert dy[1] == pytest.approx(phidd30, rel=1e-9, abs=1e-9 * abs(phidd30) + 1e-6)
        # (29): a' = rs phi' - sigma0 |rs phi'| a / g
        assert dy[4] == pytest.approx(V - p.sigma0 * abs(V) * y[4] / g, rel=1e-12, abs=1e-20)


@pytest.mark.parametrize("phase", [STICK, SKID])
def test_transversal_law_equals_printed_23(phase):
    """(23) with a2 = b2 = 0; and its static limit a1 = b1 = 0 (dx_C algebraic)."""
    rng = np.random.default_rng(3)
    p = dataclasses.replace(Parameters.paper(), a1=2.5e-14, b1=3e-10)
    p0 = Parameters.paper()
    for y in _random_states(rng):
        U = rng.uniform(-150, 150)
        phi = y[0]
        forcing = p.q31 * ((p.d31 - p.s13 * p.d33 / p.s11) * U + p.s13 * p.ri * math.sin(phi) / (p.s11 * p.q33))
        dy, _ = rhs(y, U, p, "linear", phase)
        assert dy[2] == y[3]
        expected = forcing / p.a1 - y[2] / p.a1 - p.b1 * y[3] / p.a1
        assert dy[3] == pytest.approx(expected, rel=1e-7, abs=1e-9 * abs(forcing / p.a1))
        if phase == STICK:
            _, dx_alg, _ = stick_outputs(y, U, p0, "linear")
            assert dx_alg == pytest.approx(forcing, rel=1e-7, abs=1e-20)


# ------------------------------------------------------------------- LuGre
def test_lugre_settles_to_steady_state_at_constant_velocity():
    p = Parameters.paper()
    for V in (-3e-3, -1e-4, 2e-4, 5e-3):
        sol = solve_ivp(lambda t, a, V=V: [bristle_rate(V, a[0], p.sigma0, stribeck(V, p.mu_c, p.mu_s, p.v_s))],
                        (0, 1e-2), [0.0], method="LSODA", rtol=1e-10, atol=1e-18)
        T, _ = lugre_force(V, sol.y[0, -1], p.N, p.sigma0, p.sigma1, p.sigma2, p.mu_c, p.mu_s, p.v_s)
        g = p.mu_c + (p.mu_s - p.mu_c) * math.exp(-((V / p.v_s) ** 2))
        assert T == pytest.approx(p.N * (g * math.copysign(1, V) + p.sigma2 * V), rel=1e-8)
        assert steady_state_force(V, p.N, p.mu_c, p.mu_s, p.v_s, p.sigma2) == pytest.approx(T, rel=1e-8)


def test_lugre_presliding_deflection_under_small_force():
    """A mass on a LuGre contact pushed by F < mu_s N comes to rest with a = F / (sigma0 N)."""
    p = Parameters.paper()
    m = 1e-6  # kg
    sigma1 = 2 * math.sqrt(p.sigma0 * m / p.N)  # critical bristle damping (docs/model.md §10)
    for F in (0.1 * p.mu_s * p.N, -0.5 * p.mu_s * p.N):
        def f(t, s, F=F):
            v, a = s
            T, adot = lugre_force(v, a, p.N, p.sigma0, sigma1, p.sigma2, p.mu_c, p.mu_s, p.v_s)
            return [(F - T) / m, adot]
        sol = solve_ivp(f, (0, 2e-3), [0.0, 0.0], method="LSODA", rtol=1e-10, atol=[1e-14, 1e-20])
        v, a = sol.y[:, -1]
        assert a == pytest.approx(F / (p.sigma0 * p.N), rel=1e-4)
        assert abs(v) < 1e-9


# ------------------------------------------------ Fig. 14 and the switching
def _period_windows(r, drive):
    P = drive.period
    return [(k * P + drive.ramp_time, k * P + drive.ramp_time + drive.fall_time, (k + 1) * P)
            for k in range(len(r.period_t))]


@pytest.mark.parametrize("name", ["paper", "dynamic"])
@pytest.mark.parametrize("mode", ["linear", "angular"])
def test_fig14_behaviour(name, mode):
    p = SETS[name]
    r = simulate(p, D, mode, 3 * D.period)
    assert r.success, r.message
    assert 5e-5 <= r.phi.max() <= 1.2e-4
    if mode == "linear":
        assert np.all((10e-9 <= r.period_displacement) & (r.period_displacement <= 60e-9))
    else:
        # the matching angle: the same roll rs * dphi seen from the spindle axis, (rs / R) dphi
        lin = simulate(p, D, "linear", 3 * D.period)
        assert np.allclose(r.period_displacement, lin.period_displacement / p.R, rtol=0.02)
    kinds, ts = r.switch_kind, r.switch_t
    for fall_start, fall_end, period_end in _period_windows(r, D):
        onsets = ts[(kinds == SwitchKind.STICK_TO_SKID) & (ts >= fall_start) & (ts <= fall_end)]
        assert onsets.size >= 1, "no skid at the abrupt slope"
        in_period = (ts > fall_start - D.ramp_time) & (ts <= period_end)
        last = kinds[in_period & np.isin(kinds, (SwitchKind.STICK_TO_SKID, SwitchKind.SKID_TO_STICK))][-1]
        assert last == SwitchKind.SKID_TO_STICK, "the hemisphere must stick again before the lull ends"
    assert np.all(r.switches_per_period() <= 4)
    stick = r.phase == STICK
    assert np.all(np.abs(r.T[stick]) <= p.mu_s * p.N * (1 + 1e-9))


@pytest.mark.parametrize("name", ["paper", "dynamic"])
def test_friction_is_continuous_at_stick_to_skid(name):
    p = SETS[name]
    r = simulate(p, D, "linear", 2 * D.period)
    onset = r.switch_kind == SwitchKind.STICK_TO_SKID
    assert onset.any()
    assert np.allclose(np.abs(r.switch_T_before[onset]), p.mu_s * p.N, rtol=1e-9)
    assert np.allclose(r.switch_T_after[onset], r.switch_T_before[onset], rtol=1e-9, atol=0)


def test_reverse_direction_steps_back():
    p = Parameters.dynamic()
    fwd = simulate(p, D, "linear", 3 * D.period)
    rev = simulate(p, dataclasses.replace(D, direction=-1), "linear", 3 * D.period)
    assert np.all(rev.period_displacement < 0)
    # same roll, opposite way: within 5 % (the skids start at different points of the layer swing)
    assert np.allclose(-rev.period_displacement, fwd.period_displacement, rtol=0.05)


# ------------------------------------------------------- continuation, solver
@pytest.mark.parametrize("name", ["paper", "dynamic"])
def test_continued_run_equals_one_long_run(name):
    p = SETS[name]
    one = simulate(p, D, "linear", 4 * D.period)
    a = simulate(p, D, "linear", 2 * D.period)
    b = simulate(p, D, "linear", 4 * D.period, initial=a)
    joined = concatenate([a, b])
    assert np.array_equal(joined.t, one.t)
    # cut on a period boundary: the same steps, so the same numbers to rounding
    assert np.allclose(joined.x, one.x, rtol=0, atol=1e-15)
    assert np.allclose(joined.period_displacement, one.period_displacement, rtol=1e-12)
    # cut anywhere: the same within the solver's tolerance (1e-6 of a step)
    c = simulate(p, D, "linear", 2.37 * D.period)
    d = simulate(p, D, "linear", 4 * D.period, initial=c)
    assert np.allclose(d.period_displacement, one.period_displacement[2:], rtol=1e-5)


@pytest.mark.parametrize("name", ["paper", "dynamic"])
@pytest.mark.parametrize("stick_solver", ["linear", "rk"])
def test_steps_converge_when_tolerance_tightens(name, stick_solver):
    p = SETS[name]
    coarse = simulate(p, D, "linear", 3 * D.period, rtol=1e-6, stick_solver=stick_solver)
    fine = simulate(p, D, "linear", 3 * D.period, rtol=1e-7, stick_solver=stick_solver)
    assert coarse.stats["stick_solver"] == stick_solver
    change = np.abs(coarse.period_displacement / fine.period_displacement - 1)
    assert change.max() < 1e-3


@pytest.mark.parametrize("name", ["paper", "dynamic"])
def test_linear_stick_solver_agrees_with_nonlinear_rk(name):
    """The exact linear stick propagation neglects O(phi^2) ~ 1e-8: it must agree with RK
    on the nonlinear equations at tight tolerance to well within 0.1 % of a step."""
    p = SETS[name]
    lin = simulate(p, D, "linear", 3 * D.period, rtol=1e-8, stick_solver="linear")
    rk = simulate(p, D, "linear", 3 * D.period, rtol=1e-8, stick_solver="rk")
    assert np.allclose(lin.period_displacement, rk.period_displacement, rtol=1e-4)
    assert lin.n_switches == rk.n_switches


def _reference_solve_ivp(p, drive, mode, t_end):
    """An independent hybrid integration: scipy's DOP853 on plant.rhs with terminal events,
    the switching rules of docs/model.md §8 applied in Python. Returns (x or theta at t_end,
    event times, event kinds)."""
    from stickskid_ctrl.model.plant import skid_onset_bristle

    muN = p.mu_s * p.N
    gain = p.position_gain(mode)
    t, y, phase, offset, reversal = 0.0, np.zeros(5), STICK, 0.0, False
    times, kinds = [], []
    while t < t_end:
        if phase == STICK:
            def ev(tt, yy):
                return muN - abs(rhs(yy, drive(tt), p, mode, STICK)[1])
        else:
            # the slide's direction: that of phi'' right after a reversal, else that of phi_dot
            s0 = np.sign(rhs(y, drive(t), p, mode, SKID)[0][1]) if reversal else np.sign(y[1])

            def ev(tt, yy, s0=s0, t0=t):
                return s0 * yy[1] if tt > t0 + 1e-13 else 1.0
        ev.terminal = True
        ev.direction = -1
        ph = phase
        sol = solve_ivp(lambda tt, yy, ph=ph: rhs(yy, drive(tt), p, mode, ph)[0], (t, t_end), y,
                        method="DOP853", rtol=1e-9, atol=[1e-16, 1e-10, 1e-19, 1e-13, 1e-19], events=ev,
                        first_step=1e-9)  # scipy's own first guess overshoots to phi ~ 1 and NaN
        assert sol.status >= 0, sol.message
        t, y = sol.t[-1], sol.y[:, -1].copy()
        reversal = False
        if sol.status == 1:
            times.append(t)
            if phase == STICK:
                y[4] = skid_onset_bristle(rhs(y, drive(t), p, mode, STICK)[1], y[1], p, mode)
                offset += gain * y[0]
                phase, kind = SKID, 1
            elif abs(rhs(y, drive(t), p, mode, STICK)[1]) < muN:
                offset -= gain * y[0]
                phase, kind = STICK, 2
            else:
                reversal, kind = True, 3
            kinds.append(kind)
    contact = offset + (gain * y[0] if phase == STICK else 0.0)
    _, dx, _ = stick_outputs(y, drive(t), p, mode)
    pos = contact + (dx if mode == "linear" else math.atan(dx / (p.R + p.rs + p.e)))
    return pos, np.array(times), np.array(kinds)


@pytest.mark.parametrize("mode, direction", [("linear", 1), ("angular", 1), ("linear", -1)])
def test_agrees_with_independent_solve_ivp_hybrid_reference(mode, direction):
    p = Parameters.dynamic()
    d = dataclasses.replace(D, direction=direction)
    pos_ref, t_ref, k_ref = _reference_solve_ivp(p, d, mode, d.period)
    r = simulate(p, d, mode, d.period, rtol=1e-8)
    # the same events in the same order, at the same instants (both locate them to ~1e-15 s;
    # the states they are found from differ by the solvers' tolerances)
    assert np.array_equal(r.switch_kind, k_ref)
    assert np.allclose(r.switch_t, t_ref, rtol=0, atol=1e-5 * d.fall_time)
    # one step of 37.6 nm (3.76 urad): measured agreement 4e-9 of it; 1e-6 allows for the tolerances
    assert r.position[-1] == pytest.approx(pos_ref, rel=1e-6)


def test_first_skid_agrees_with_independent_solve_ivp():
    """scipy's DOP853 on the nonlinear stick equations (plant.rhs), with a terminal event
    at |T| = mu_s N, must find the same skid onset as the compiled hybrid integrator."""
    p = Parameters.dynamic()
    muN = p.mu_s * p.N

    def event(t, y):
        return muN - abs(rhs(y, D(t), p, "linear", STICK)[1])

    event.terminal = True
    sol = solve_ivp(lambda t, y: rhs(y, D(t), p, "linear", STICK)[0], (D.ramp_time, D.ramp_time + D.fall_time),
                    _state_at_ramp_end(p), method="DOP853", rtol=1e-10,
                    atol=[1e-16, 1e-10, 1e-19, 1e-13, 1e-19], events=event)
    assert sol.status == 1
    r = simulate(p, D, "linear", D.period, rtol=1e-8)
    t_onset = r.switch_t[r.switch_kind == SwitchKind.STICK_TO_SKID][0]
    # both locate the crossing to ~1e-15 s; the states differ by the tolerances: 1e-4 of the fall
    assert t_onset == pytest.approx(sol.t_events[0][0], abs=1e-4 * D.fall_time)


def _state_at_ramp_end(p):
    r = simulate(p, D, "linear", D.ramp_time, rtol=1e-10)
    return r.final_state.y


def test_callable_drive_runs_the_same_algorithm():
    p = Parameters.dynamic()
    T_end = 0.3 * D.period
    r_fn = simulate(p, lambda t: float(D(t)), "linear", T_end)
    r_obj = simulate(p, D, "linear", T_end)
    assert r_fn.success and r_fn.stats["stick_solver"] == "rk"
    assert r_fn.x[-1] == pytest.approx(r_obj.x[-1], rel=1e-5)


# ------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    "field, value, rule",
    [
        ("N", 0.0, "positive"),
        ("rs", -1e-3, "positive"),
        ("m", 0.0, "positive"),
        ("J_O", -1.0, "positive"),
        ("sigma0", 0.0, "positive"),
        ("v_s", 0.0, "positive"),
        ("b2", -1e-9, "non-negative"),
        ("sigma1", -1.0, "non-negative"),
        ("d31", math.nan, "finite"),
        ("a1", math.inf, "finite"),
        ("mu_s", 0.1, ">= mu_c"),
    ],
)
def test_bad_parameters_raise_naming_field_value_rule(field, value, rule):
    with pytest.raises(ValueError, match=rf"`{field}` = .*{rule}"):
        dataclasses.replace(Parameters.paper(), **{field: value})


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"amplitude": -1.0}, "`amplitude`"),
        ({"frequency": 0.0}, "`frequency`"),
        ({"fall_time": 0.0}, "`fall_time`"),
        ({"lull": -1e-6}, "`lull`"),
        ({"direction": 0}, "`direction`"),
        ({"frequency": 3e5}, "shorter than the period"),
    ],
)
def test_bad_drives_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Sawtooth(**kwargs)


def test_bad_simulate_arguments_raise():
    p = Parameters.paper()
    with pytest.raises(ValueError, match="`mode`"):
        simulate(p, D, "sideways", 1e-5)
    with pytest.raises(ValueError, match="`t_end`"):
        simulate(p, D, "linear", -1.0)
    with pytest.raises(ValueError, match="`rtol`"):
        simulate(p, D, "linear", 1e-5, rtol=0.5)
    with pytest.raises(TypeError, match="`drive`"):
        simulate(p, 42, "linear", 1e-5)
    with pytest.raises(TypeError, match="`params`"):
        simulate({"N": 1}, D, "linear", 1e-5)
    with pytest.raises(ValueError, match="strictly increasing"):
        PiecewiseLinear([0, 1, 1], [0, 1, 2])
    r = simulate(p, D, "linear", 1e-5)
    with pytest.raises(ValueError, match="`initial`"):
        simulate(p, D, "angular", 2e-5, initial=r)


def test_progress_mode_splits_at_period_boundaries_without_changing_the_result():
    p = Parameters.dynamic()
    plain = simulate(p, D, "linear", 60 * D.period, sample_time=1e-6)
    chunked = simulate(p, D, "linear", 60 * D.period, sample_time=1e-6, progress=True)
    assert np.array_equal(plain.t, chunked.t)
    assert np.allclose(chunked.x, plain.x, rtol=0, atol=1e-15)
    assert chunked.n_switches == plain.n_switches == 120


def test_progress_keeps_the_stick_solver_asked_for_within_its_work_budget():
    # a long run with progress=True goes in pieces of whole periods; each piece must run the
    # stick solver asked for (the pieces once dropped the option and ran the linear one); every skid
    # integrated (none reused), so that the counts below are the solvers' own work
    p, t_end, kw = Parameters.dynamic(), 51 * D.period, dict(sample_time=D.period / 4, reuse_skids=False)
    rk = simulate(p, D, "linear", t_end, stick_solver="rk", **kw)
    chunked = simulate(p, D, "linear", t_end, stick_solver="rk", progress=True, **kw)
    lin = simulate(p, D, "linear", t_end, progress=True, **kw)
    assert chunked.stats["stick_solver"] == rk.stats["stick_solver"] == "rk"
    assert lin.stats["stick_solver"] == "linear"
    # the pieces continue on the carried step size: the same steps, a few evaluations more per join
    assert rk.stats["nfev"] <= chunked.stats["nfev"] <= rk.stats["nfev"] + 10 * 51
    assert chunked.stats["naccept"] == rk.stats["naccept"]
    # and the budget tells the solvers apart: the linear stick phase needs under a tenth of the work
    assert lin.stats["nfev"] < 0.1 * chunked.stats["nfev"]


def test_a_run_that_gives_up_says_why_and_keeps_what_it_computed():
    p = Parameters.dynamic()
    r = simulate(p, D, "linear", 3 * D.period, max_events=2)
    assert not r.success and "phase events" in r.message
    assert r.switch_kind.size == 2 and r.t[-1] < 3 * D.period
    assert r.period_displacement.size == 0  # the first period never ended
    r = simulate(p, D, "linear", 3 * D.period, max_steps=5)
    assert not r.success and "integrator steps" in r.message
