"""The stick limits (stickskid_ctrl.analysis.limits) against the hybrid plant and analytic cases."""

import math

import numpy as np
import pytest

from stickskid_ctrl import Parameters, hybrid_skid_slope, simulate
from stickskid_ctrl.analysis.limits import stick_limit_amplitude, stick_limit_slope
from stickskid_ctrl.analysis.linear import linearize_stick
from stickskid_ctrl.model.plant import SwitchKind

SETS = {"paper": Parameters.paper(), "dynamic": Parameters.dynamic()}
MODES = ("linear", "angular")


@pytest.mark.parametrize("frequency", [0.0, -1.0, math.nan, [1e4, 0.0]])
def test_bad_frequency_is_named(frequency):
    with pytest.raises(ValueError, match=r"`frequency`"):
        stick_limit_amplitude(SETS["paper"], "linear", frequency)


@pytest.mark.parametrize("name", SETS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("U0", [0.0, 100.0])
def test_stick_limit_slope_is_where_the_hybrid_plant_first_skids(name, mode, U0):
    p = SETS[name]
    predicted = stick_limit_slope(p, mode, U0)
    # bisect on the plant from an independent start (the default sawtooth's ramp slope,
    # ~1.5e6 V/s, which sticks), to a 0.5 % bracket; at U0 = 100 V with the nonlinear
    # Runge-Kutta stick phase (cos(phi0) and all)
    observed = hybrid_skid_slope(p, mode, U0, rel_tol=0.005, guess=1.5e6,
                                 stick_solver="rk" if U0 else "auto")
    # margin 1 %: the 0.5 % bracket, plus the linear peak sampled at 256 points per period
    # (< 1e-4 low) and the O(phi0^2) ~ 1e-8 nonlinearity
    assert observed == pytest.approx(predicted, rel=0.01)


@pytest.mark.parametrize("mode", MODES)
def test_stick_limit_slope_of_the_undamped_paper_set_is_analytic(mode):
    # quasi-static layer: phi'' = -w^2 (phi - phi_qs(U)); a ramp r gives T = g (q33 d33 / ri) r w sin(w t)
    p = SETS["paper"]
    w = np.abs(linearize_stick(p, mode).poles()).max()
    peak = p.stick_force_gain(mode) * p.q33 * p.d33 / p.ri * w
    # 1e-4: the peak is sampled at 256 points per period (cos(pi/256) = 1 - 7.5e-5)
    assert stick_limit_slope(p, mode) == pytest.approx(p.mu_s * p.N / peak, rel=1e-4)


@pytest.mark.parametrize("frequency", [1e5, 3e5])
def test_stick_limit_amplitude_is_where_a_sine_drive_first_skids(frequency):
    p = SETS["dynamic"]
    A_lim = stick_limit_amplitude(p, "linear", frequency)
    n_env = 10  # periods of a raised-cosine envelope, so the start excites ~no resonance
    t_env = n_env / frequency
    t_end = t_env + 20 / frequency

    def run(A):
        def u(t):
            return A * 0.5 * (1 - math.cos(math.pi * min(t, t_env) / t_env)) * math.sin(2 * math.pi * frequency * t)

        return simulate(p, u, "linear", t_end, max_events=4, sample_time=1 / frequency / 64)

    # +-3 %: the envelope's transient adds ~0.3 % to the steady peak of |T|
    low, high = run(0.97 * A_lim), run(1.03 * A_lim)
    assert low.n_switches == 0
    assert np.max(np.abs(low.T)) > 0.95 * p.mu_s * p.N  # it did come close
    assert np.any(high.switch_kind == SwitchKind.STICK_TO_SKID)
