"""The sawtooth of docs/model.md §9 (Fig. 13): its shape, and the lull of Correction 4."""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import Sawtooth


def test_default_lull_is_1_96_percent_of_the_period():
    d = Sawtooth()
    assert d.amplitude == 150.0 and d.frequency == 9800.0
    # the paper: t2 = 1.96 % of the period; 1.96 % of 1/9800 s is 2.0 us (printed: "20 ns")
    assert d.lull == pytest.approx(0.0196 / 9800.0, rel=1e-3)


@pytest.mark.parametrize("direction", [1, -1])
def test_sawtooth_shape(direction):
    d = dataclasses.replace(Sawtooth(), direction=direction)
    P, t1, t2, A = d.period, d.fall_time, d.lull, d.amplitude
    k = 3  # any period: the drive repeats
    t = k * P + np.linspace(0.0, P, 2001)
    U = d(t)
    if direction == 1:
        # slow ramp 0 -> A, abrupt slope A -> 0 lasting t1, lull at 0 V lasting t2
        ramp = t - k * P <= P - t1 - t2
        lull = t - k * P >= P - t2
        assert np.allclose(U[ramp], A * (t[ramp] - k * P) / (P - t1 - t2))
        assert np.all(U[lull] == 0.0)
        assert d(k * P + P - t2 - t1 / 2) == pytest.approx(A / 2)
    else:
        # mirrored: abrupt rise lasting t1, lull held at A lasting t2, slow fall to 0
        lull = (t - k * P >= t1) & (t - k * P <= t1 + t2)
        fall = t - k * P >= t1 + t2
        assert np.all(U[lull] == A)
        assert np.allclose(U[fall], A * (1 - (t[fall] - k * P - t1 - t2) / (P - t1 - t2)), atol=1e-9)
        assert d(k * P + t1 / 2) == pytest.approx(A / 2)
    assert np.all((U >= 0.0) & (U <= A))
