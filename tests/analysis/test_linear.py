"""The stick phase as a python-control system (stickskid_ctrl.analysis.linear)."""

import dataclasses
import math

import control
import numpy as np
import pytest
import scipy.signal

from stickskid_ctrl import Parameters, PiecewiseLinear, equilibrium_state, simulate
from stickskid_ctrl.analysis.linear import (
    discrete_stick_model,
    linearize_stick,
    operating_point,
    stick_state_names,
    stick_system,
)
from stickskid_ctrl.cli import main
from stickskid_ctrl.model.plant import STICK, rhs

SETS = {"paper": Parameters.paper(), "dynamic": Parameters.dynamic()}
MODES = ("linear", "angular")


def _relerr(ref, val):
    """Entrywise relative error; absolute where the reference entry is exactly 0."""
    ref, val = np.asarray(ref, float), np.asarray(val, float)
    err = np.abs(val - ref) / np.where(ref == 0, 1.0, np.abs(ref))
    return float(err.max()) if err.size else 0.0


def _fd_linearize(sys, x0, u0, step):
    """control.linearize with a finite-difference step matched to each state's scale.

    control.linearize perturbs every state by the same absolute eps; the stick
    states span rad, rad/s and metres (dx_C ~ 1e-8 m), so no single eps is both
    above rounding and below the nonlinearity for all of them. Linearising the
    same update/output functions in the scaled state z = x / step with eps = 1
    gives each state its own step; the Jacobian is scaled back exactly. U keeps
    a step of 1 V (the equations are affine in U).
    """
    s = np.asarray(step, dtype=float)
    scaled = control.NonlinearIOSystem(
        lambda t, z, u, pr: sys.updfcn(t, s * z, u, pr) / s,
        lambda t, z, u, pr: sys.outfcn(t, s * z, u, pr),
        inputs=sys.ninputs,
        outputs=sys.noutputs,
        states=sys.nstates,
    )
    L = control.linearize(scaled, np.asarray(x0) / s, u0, eps=1.0)
    return L.A * s[:, None] / s[None, :], L.B * s[:, None], L.C / s[None, :], L.D


# ------------------------------------------------------------- the system
@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
def test_system_signals_follow_plant_state_order(name, mode):
    p = SETS[name]
    sys = stick_system(p, mode)
    expected = ("phi", "phi_dot") if p.quasi_static else ("phi", "phi_dot", "dx_C", "dx_C_dot")
    assert tuple(sys.state_labels) == expected == stick_state_names(p)
    assert sys.input_labels == ["U"]
    assert sys.output_labels == (["x", "T"] if mode == "linear" else ["theta", "T"])
    G = linearize_stick(p, mode, 20.0)
    assert (G.state_labels, G.input_labels, G.output_labels) == (
        sys.state_labels, sys.input_labels, sys.output_labels)


def test_first_order_transversal_effect_keeps_dx_C_only():
    p = dataclasses.replace(Parameters.dynamic(), a1=0.0)
    assert stick_state_names(p) == ("phi", "phi_dot", "dx_C")
    assert linearize_stick(p, "linear").nstates == 3


@pytest.mark.parametrize("mode", MODES)
def test_update_function_is_the_plants_stick_rhs(mode):
    # an arbitrary non-equilibrium state: the system must return the plant's own derivative
    p = SETS["dynamic"]
    x = np.array([3e-5, 40.0, -1e-8, 2e-3])
    dy, T = rhs(np.append(x, 0.0), 80.0, p, mode, STICK)
    sys = stick_system(p, mode)
    np.testing.assert_array_equal(sys.updfcn(0.0, x, [80.0], {}), dy[:4])
    assert sys.outfcn(0.0, x, [80.0], {})[1] == T


# ------------------------------------------------------ operating point
@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("U0", [-120.0, 0.0, 75.0, 150.0])
def test_operating_point_is_what_find_operating_point_finds(name, mode, U0):
    p = SETS[name]
    op = operating_point(p, mode, U0)
    sys = stick_system(p, mode)
    # start the root finder 20 % off in phi and dx_C, with a nonzero rate
    guess = op.x0 * 1.2
    guess[1] = 1.0
    res = control.find_operating_point(sys, guess, U0, return_result=True)
    assert res.result.success
    scale = np.array([7.5e-5, 1.0, 3e-8, 1.0])[: op.x0.size]  # rad, rad/s, m, m/s
    np.testing.assert_allclose(res.states / scale, op.x0 / scale, rtol=0, atol=1e-9)
    # docs/model.md §11: at rest T = 0 and the outputs are (46)/(25) at the equilibrium
    y = sys.outfcn(0.0, op.x0, [U0], {})
    np.testing.assert_allclose(y[0], op.y0[0], rtol=1e-12, atol=1e-22)
    assert abs(y[1]) < 1e-12 * p.mu_s * p.N
    np.testing.assert_allclose(sys.updfcn(0.0, op.x0, [U0], {}) / (scale * 1e7), 0.0, atol=1e-9)


def test_operating_point_values_are_the_quasi_static_limits():
    p = SETS["dynamic"]
    op = operating_point(p, "angular", 150.0)
    assert op.phi0 == pytest.approx(math.asin(p.q33 * p.d33 * 150.0 / p.ri), rel=1e-15)
    assert op.dx_C0 == pytest.approx(p.q31 * p.d31 * 150.0, rel=1e-15)
    assert op.states["phi_dot"] == op.states["dx_C_dot"] == 0.0
    assert op.output_names == ("theta", "T")


# ------------------------------------------------------------ jacobian
@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("U0", [-100.0, 0.0, 50.0, 150.0])
def test_analytic_jacobian_equals_control_linearize(name, mode, U0):
    p = SETS[name]
    op = operating_point(p, mode, U0)
    G = linearize_stick(p, mode, U0)
    # steps: 1e-6 rad on phi (nonlinearity ~ step * tan(phi0) ~ 1e-10 relative),
    # 10 rad/s on phi_dot (the a2 sin(phi) phi_dot^2 term is ~ 1e-8 of b2 there),
    # 1e-6 m on dx_C (arctan curvature ~ (step / L)^2 ~ 1e-8), 10 m/s on dx_C_dot (linear)
    A, B, C, D = _fd_linearize(stick_system(p, mode), op.x0, U0, [1e-6, 10.0, 1e-6, 10.0][: op.x0.size])
    for ref, num in ((G.A, A), (G.B, B), (G.C, C), (G.D, D)):
        assert _relerr(ref, num) < 1e-6
    # and plain control.linearize (one eps for all states) on the phi block, where it is adequate
    Gn = control.linearize(stick_system(p, mode), op.x0, U0)
    assert _relerr(G.A[:2, :2], Gn.A[:2, :2]) < 1e-6
    assert _relerr(G.B[:2], Gn.B[:2]) < 1e-6


def test_operating_voltage_enters_through_cos_phi0():
    # (8') at phi0: phi'' coefficient of phi is -ri cos(phi0) / (ri a2 cos(phi0) + k0 J / cos(phi0));
    # make phi0 large (1 rad) so the cosines are visible, and check one entry by hand
    p = dataclasses.replace(SETS["dynamic"], d33=1e-6)  # sin(phi0) = 1e-3 U0
    U0 = 841.4709848078965  # sin(1 rad) * 1000
    op = operating_point(p, "linear", U0)
    assert op.phi0 == pytest.approx(1.0, rel=1e-12)
    G = linearize_stick(p, "linear", U0)
    c = math.cos(1.0)
    k0 = p.q33 * p.e * p.s11 / (2 * p.ri * p.S)
    J = p.stick_inertia("linear")
    assert G.A[1, 0] == pytest.approx(-p.ri * c / (p.ri * p.a2 * c + k0 * J / c), rel=1e-12)
    # phi_dot step 0.03 rad/s: at sin(phi0) = 0.84 the a2 sin(phi) phi_dot^2 term is ~5e-5 of
    # b2 cos(phi) per rad/s of step, and rounding in dx_C'' ~ 1e-7 relative at that step
    A, _, C, _ = _fd_linearize(stick_system(p, "linear"), op.x0, U0, [1e-7, 0.03, 1e-6, 10.0])
    assert _relerr(G.A, A) < 1e-5 and _relerr(G.C, C) < 1e-5


# ---------------------------------------------------------------- errors
U_MAX = SETS["paper"].ri / (SETS["paper"].q33 * SETS["paper"].d33)  # V: sin(phi0) = 1


@pytest.mark.parametrize("call, exc, match", [
    (lambda p: operating_point(p, "linear", U_MAX), ValueError, r"`U0`.*< 1"),
    (lambda p: linearize_stick(p, "angular", -1.5 * U_MAX), ValueError, r"`U0`"),
    (lambda p: stick_system(p, "radial"), ValueError, r"`mode`"),
    (lambda p: linearize_stick(p, "radial"), ValueError, r"`mode`"),
    (lambda p: operating_point(p, "radial", 1.0), ValueError, r"`mode`"),
    *[(lambda p, dt=dt: discrete_stick_model(p, "linear", dt), ValueError, r"`dt`")
      for dt in (0.0, -1e-6, math.inf, math.nan)],
    (lambda p: stick_system({"a1": 0.0}, "linear"), TypeError, r"`params`"),
], ids=["U0 at sin 1", "U0 beyond", "mode system", "mode linearize", "mode operating point",
        "dt 0", "dt negative", "dt inf", "dt nan", "params dict"])
def test_bad_arguments_are_named(call, exc, match):
    with pytest.raises(exc, match=match):
        call(SETS["paper"])


# ------------------------------------------------------- discrete model
@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
def test_discrete_step_response_matches_continuous_at_samples(name, mode):
    p = SETS[name]
    G = linearize_stick(p, mode, 40.0)
    dt = 0.37e-6 if name == "dynamic" else 0.013e-6  # not commensurate with any period
    Gd = discrete_stick_model(p, mode, dt, U0=40.0)
    assert Gd.dt == dt and Gd.state_labels == G.state_labels and Gd.output_labels == G.output_labels
    k = np.arange(200)
    yd = control.step_response(Gd, T=k * dt).outputs[:, 0, :]
    # the continuous response from scipy's own solver (independent of the exponential used above)
    for i in range(2):
        lti = scipy.signal.StateSpace(G.A, G.B, G.C[i : i + 1], G.D[i : i + 1])
        _, yc = scipy.signal.step(lti, T=k * dt)
        # T jumps by D at t = 0; x moves continuously: compare on each output's own scale
        scale = np.max(np.abs(yc))
        np.testing.assert_allclose(yd[i] / scale, yc / scale, rtol=0, atol=1e-9)


# ----------------------------------------------- against the hybrid plant
@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
def test_dc_gain_is_the_slope_of_a_slow_ramp_on_the_hybrid_plant(name, mode):
    p = SETS[name]
    # 150 V in 1.5 ms (1e5 V/s): far below the stick limit (~1e7 V/s), so the plant stays in
    # stick; the ringing the ramp's start leaves (undamped in the paper set, docs/model.md §6) is
    # ~1e-4 of x and averages out over the ~1e3-1e4 periods the fit spans
    t_ramp = 1.5e-3
    r = simulate(p, PiecewiseLinear([0.0, t_ramp], [0.0, 150.0]), mode, t_ramp, stick_solver="rk")
    assert r.success and r.n_switches == 0
    slope = np.polyfit(r.U, r.position, 1)[0]
    for U0 in (0.0, 75.0):
        dc = control.dcgain(linearize_stick(p, mode, U0))[0, 0]
        # 1 % is asked of the linear model; the fit is good to ~1e-6 here (the bound above is 1e-4)
        assert abs(slope / dc - 1) < 1e-3
    # and the quasi-static push-pull gain of docs/model.md §10: rs q33 d33 / ri + q31 d31 (or its angle)
    if mode == "linear":
        expected = p.rs * p.q33 * p.d33 / p.ri + p.q31 * p.d31
    else:
        expected = p.rs / p.R * p.q33 * p.d33 / p.ri + p.q31 * p.d31 / (p.R + p.rs + p.e)
    assert control.dcgain(linearize_stick(p, mode))[0, 0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("mode", MODES)
def test_poles_are_the_layer_resonances_when_the_hemisphere_is_weightless(seed, mode):
    rng = np.random.default_rng(seed)
    f1, f2 = rng.uniform(2e5, 3e6, 2)  # Hz
    z1, z2 = rng.uniform(1e-3, 0.5, 2)
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    p0 = SETS["dynamic"]
    # inertia 1e-9 of the sapphire hemisphere's: k0 J becomes ~1e-12 of ri a2 in (8')
    p = dataclasses.replace(p0, a1=1 / w1**2, b1=2 * z1 / w1, a2=1 / w2**2, b2=2 * z2 / w2,
                            m=p0.m * 1e-9, J_C=p0.J_C * 1e-9, J_O=p0.J_O * 1e-9)
    for U0 in (0.0, 150.0):
        wn, zeta, _ = control.damp(linearize_stick(p, mode, U0), doprint=False)
        # expected from a, b alone: w = 1/sqrt(a), zeta = b / (2 sqrt(a)), each a conjugate pair
        want = sorted([(1 / math.sqrt(p.a1), p.b1 / (2 * math.sqrt(p.a1))),
                       (1 / math.sqrt(p.a2), p.b2 / (2 * math.sqrt(p.a2)))] * 2)
        got = sorted(zip(wn, zeta))
        np.testing.assert_allclose(np.array(got), np.array(want), rtol=1e-8)
    # a first-order transversal effect (a1 = 0): one real pole at -1/b1
    q = dataclasses.replace(p, a1=0.0)
    poles = np.sort_complex(linearize_stick(q, mode).poles())
    assert poles[np.isreal(poles)].real == pytest.approx([-1 / q.b1], rel=1e-8)


# --------------------------------------------------------------------- CLI
def test_cli_linearise_prints_gain_and_limits(capsys):
    assert main(["linearise", "--params", "dynamic", "--mode", "linear", "--frequency", "1e5"]) == 0
    out = capsys.readouterr().out
    # rs q33 d33 / ri + q31 d31 = (2.5 - 2.1) e-10 m/V
    assert "DC gain U -> x: 0.04 nm/V" in out
    assert "stick limit on a sine at 100000 Hz" in out
    p = SETS["paper"]
    assert main(["linearise", "--U0", str(2 * p.ri / (p.q33 * p.d33))]) == 2
    assert "`U0`" in capsys.readouterr().err


# ------------------------------------------------- starting the hybrid plant
@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
def test_equilibrium_state_is_a_rest_point_of_the_hybrid_plant(name, mode):
    p = SETS[name]
    op = operating_point(p, mode, 120.0)
    start = equilibrium_state(p, mode, 120.0)
    t_end = 5e-6
    r = simulate(p, PiecewiseLinear([0.0, t_end], [120.0, 120.0]), mode, t_end, initial=start, stick_solver="rk")
    assert r.success and r.n_switches == 0
    # held at U0 it stays there: drift bounded by rounding of the equilibrium (1e-12 of x0)
    assert np.max(np.abs(r.position - op.y0[0])) < 1e-9 * abs(op.y0[0])
    assert np.max(np.abs(r.T)) < 1e-9 * p.mu_s * p.N


def test_operating_point_feeds_control_linearize():
    p = SETS["paper"]
    op = operating_point(p, "linear", 60.0)
    Gn = control.linearize(stick_system(p, "linear"), op.to_control())
    assert _relerr(linearize_stick(p, "linear", 60.0).A, Gn.A) < 1e-6
    with pytest.raises(ValueError):
        op.x0[0] = 0.0  # read-only: the dataclass is frozen, so are its arrays
