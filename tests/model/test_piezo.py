"""The push-pull layer's axial effect: the plant obeys (7) with dz = ri sin(phi), that is the
corrected (8') of docs/model.md §3 (Correction 1), not the printed (8)."""

import dataclasses
import math

import numpy as np
import pytest

from stickskid_ctrl import Parameters
from stickskid_ctrl.model.plant import SKID, STICK, rhs


def _random_layer(rng):
    """A plant with layer dynamics from a wide box: resonances 100 kHz - 2 MHz, zeta 1e-3 - 0.1."""
    w1, w2 = 2 * math.pi * rng.uniform(1e5, 2e6, size=2)
    z1, z2 = rng.uniform(1e-3, 0.1, size=2)
    return dataclasses.replace(
        Parameters.paper(), a1=1 / w1**2, b1=2 * z1 / w1, a2=1 / w2**2, b2=2 * z2 / w2,
        q33=rng.uniform(0.8, 1.2), N=rng.uniform(0.01, 1.0),
    )


@pytest.mark.parametrize("mode", ["linear", "angular"])
@pytest.mark.parametrize("phase", [STICK, SKID])
def test_axial_effect_is_corrected_equation_8prime(mode, phase):
    rng = np.random.default_rng([8, phase, len(mode)])
    for _ in range(20):
        p = _random_layer(rng)
        # phi up to 0.5 rad and phi_dot up to 1e5 rad/s, so that the a2 sin(phi) phi_dot^2 and
        # cos(phi) terms of (8') are of the order of sin(phi) itself and a wrong form shows
        y = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1e5, 1e5), rng.uniform(-5e-8, 5e-8),
                      rng.uniform(-0.1, 0.1), rng.uniform(-2e-9, 2e-9)])
        U = rng.uniform(-150, 150)
        dy, T = rhs(y, U, p, mode, phase)
        phi, w, phidd = y[0], y[1], dy[1]
        # the couple on the layer, Gamma = -J phi'' - tau (docs/model.md §4, §6), and (3)-(4)
        J = p.stick_inertia(mode) if phase == STICK else p.J_C
        tau = 0.0 if phase == STICK else p.rs * T
        sigma = (-J * phidd - tau) / (2 * p.ri * p.S * math.cos(phi))
        # (7) with dz = ri sin(phi) (6), differentiated in time by hand
        dz = p.ri * math.sin(phi)
        dz_dot = p.ri * math.cos(phi) * w
        dz_ddot = p.ri * (math.cos(phi) * phidd - math.sin(phi) * w**2)
        left = p.a2 * dz_ddot + p.b2 * dz_dot + dz
        right = p.q33 * (p.d33 * U + p.e * p.s11 * sigma)
        scale = max(abs(p.a2 * dz_ddot), abs(p.b2 * dz_dot), abs(dz), abs(right))
        assert abs(left - right) <= 1e-10 * scale  # rounding of terms of size `scale`
        # the printed (8), ri ((1 - a2) sin(phi) + b2 cos(phi)), does not hold at that state
        printed = p.ri * ((1 - p.a2) * math.sin(phi) + p.b2 * math.cos(phi))
        assert abs(printed - right) > 1e-3 * scale
