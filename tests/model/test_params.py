"""Parameters: the hemisphere's mass and inertias follow its radius unless given; layer resonances."""

import dataclasses
import math

import numpy as np
import pytest

from stickskid_ctrl import Parameters
from stickskid_ctrl.model.params import DERIVED, layer_coefficients, layer_resonance

RHO = 3980.0  # kg/m^3, sapphire (docs/model.md §2)


def _solid_hemisphere(rs, R):
    # independent of the package: mass, (2/5) m rs^2 about C, parallel axes at R + rs from O
    m = 0.5 * (4.0 / 3.0) * math.pi * rs**3 * RHO
    J_C = 2.0 / 5.0 * m * rs**2
    return m, J_C, J_C + m * (R + rs) ** 2


@pytest.mark.parametrize("change", [dict(rs=1e-3), dict(rs=0.2e-3), dict(R=4e-3), dict(rs=0.8e-3, R=25e-3)])
@pytest.mark.parametrize("base", [Parameters.paper(), Parameters.dynamic()], ids=["paper", "dynamic"])
def test_replace_rederives_mass_and_inertias_from_the_new_geometry(base, change):
    p = dataclasses.replace(base, **change)
    m, J_C, J_O = _solid_hemisphere(p.rs, p.R)
    assert p.derived == DERIVED
    # the formulas are the same up to the order of the products: a few ulp
    assert (p.m, p.J_C, p.J_O) == pytest.approx((m, J_C, J_O), rel=1e-14)
    if "rs" in change:  # scaling laws: m ~ rs^3, J_C ~ rs^5
        k = change["rs"] / base.rs
        assert p.m / base.m == pytest.approx(k**3, rel=1e-14)
        assert p.J_C / base.J_C == pytest.approx(k**5, rel=1e-14)


def test_given_values_stay_and_the_rest_follow_them():
    p = dataclasses.replace(Parameters.paper(), m=2e-6)  # a hollow or other-material hemisphere
    assert p.m == 2e-6 and p.derived == ("J_C", "J_O")
    assert p.J_C == pytest.approx(0.4 * 2e-6 * p.rs**2, rel=1e-15)
    q = dataclasses.replace(p, rs=1e-3)
    assert q.m == 2e-6  # given: kept
    assert q.J_C == pytest.approx(0.4 * 2e-6 * 1e-3**2, rel=1e-15)  # derived: follows rs and the given m
    r = dataclasses.replace(q, J_O=1e-9)
    assert r.J_O == 1e-9 and r.derived == ("J_C",)


def test_defaults_are_the_geometry_of_the_paper_set():
    p = Parameters.paper()
    assert (p.m, p.J_C, p.J_O) == pytest.approx(_solid_hemisphere(p.rs, p.R), rel=1e-14)


@pytest.mark.parametrize("given", [{}, {"m": 3e-6}, {"J_C": 1e-13, "J_O": 4e-10}])
def test_json_round_trip_keeps_values_and_what_is_derived(given, tmp_path):
    p = dataclasses.replace(Parameters.dynamic(), rs=0.7e-3, **given)
    q = Parameters.from_json(p.to_json())
    assert q == p and q.derived == p.derived
    assert all(float(getattr(q, k)).hex() == float(getattr(p, k)).hex() for k in DERIVED)
    # and the loaded set still follows its radius where it did
    assert dataclasses.replace(q, rs=1e-3) == dataclasses.replace(p, rs=1e-3)
    # a plain dict gives every value explicitly
    assert Parameters.from_dict(p.to_dict()).derived == ()


@pytest.mark.parametrize("seed", range(4))
def test_layer_coefficients_and_resonance_are_inverse(seed):
    rng = np.random.default_rng(seed)
    f, zeta = 10 ** rng.uniform(4, 8), 10 ** rng.uniform(-4, 0)
    a, b = layer_coefficients(f, zeta)
    # a s^2 + b s + 1 has roots of modulus 2 pi f and damping zeta
    s = np.roots([a, b, 1.0])
    assert np.abs(s) == pytest.approx(2 * math.pi * f, rel=1e-12)
    assert -s[0].real / abs(s[0]) == pytest.approx(zeta, rel=1e-9)
    assert layer_resonance(a, b) == pytest.approx((f, zeta), rel=1e-14)


def test_layer_resonance_of_first_order_and_static_effects():
    assert layer_resonance(0.0, 1e-6) == (math.inf, math.inf)
    assert layer_resonance(0.0, 0.0) == (math.inf, 0.0)
