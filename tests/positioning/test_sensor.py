"""The position sensor (stickskid_ctrl.positioning.sensor): noise, quantisation, dropouts, seeding, sample grid."""

import math

import numpy as np
import pytest

from stickskid_ctrl.positioning.sensor import PositionSensor

N = 40_000


@pytest.mark.parametrize("mode, sigma", [("linear", 2e-9), ("angular", 0.5e-6)])
def test_noise_statistics_match_the_stated_standard_deviation(mode, sigma):
    s = PositionSensor(lsb_x=0.0, lsb_theta=0.0, dropout=0.0, seed=3)
    z = s.open().read(mode, np.arange(1, N + 1), np.full(N, 7 * sigma))
    # mean within 4 standard errors; sample std within 4 of its own standard error sigma / sqrt(2N)
    assert abs(z.mean() - 7 * sigma) < 4 * sigma / math.sqrt(N)
    assert abs(z.std() - sigma) < 4 * sigma / math.sqrt(2 * N)
    # white: the lag-1 autocorrelation of white noise is N(0, 1/N)
    r1 = np.corrcoef(z[1:], z[:-1])[0, 1]
    assert abs(r1) < 4 / math.sqrt(N)


def test_quantisation_rounds_to_the_lsb():
    s = PositionSensor(noise_x=0.0, lsb_x=0.25e-9, dropout=0.0)
    x = np.array([0.1e-9, 0.13e-9, -0.4e-9, 1.0e-9])
    z = s.open().read("linear", np.arange(1, 5), x)
    np.testing.assert_allclose(z, [0.0, 0.25e-9, -0.5e-9, 1.0e-9], rtol=0, atol=1e-24)


def test_noise_dithers_the_quantiser_so_averages_beat_the_lsb():
    # with 2 nm of noise over a 0.25 nm LSB the mean of many readings is unbiased
    s = PositionSensor(dropout=0.0, seed=5)
    z = s.open().read("linear", np.arange(1, N + 1), np.full(N, 0.1e-9))
    assert abs(z.mean() - 0.1e-9) < 4 * s.noise_x / math.sqrt(N)
    assert s.variance("linear") == pytest.approx(s.noise_x**2 + s.lsb_x**2 / 12)


def test_dropout_rate_and_nan():
    p = 0.05
    s = PositionSensor(dropout=p, seed=9)
    z = s.open().read("angular", np.arange(1, N + 1), np.zeros(N))
    lost = np.isnan(z).mean()
    assert abs(lost - p) < 4 * math.sqrt(p * (1 - p) / N)  # binomial, 4 standard errors


def test_readings_do_not_depend_on_chunking_or_skipped_indices():
    s = PositionSensor(seed=11, dropout=0.01)
    k = np.arange(1, 101)
    x = np.linspace(0, 1e-6, 100)
    whole = s.open().read("linear", k, x)
    st = s.open()
    parts = np.concatenate([st.read("linear", k[:37], x[:37]), st.read("linear", k[37:], x[37:])])
    np.testing.assert_array_equal(whole, parts)
    # asking for every other sample gives the same readings at those samples
    sparse = s.open().read("linear", k[::2], x[::2])
    np.testing.assert_array_equal(sparse, whole[::2])
    # the two channels draw from their own streams
    st2 = s.open()
    st2.read("angular", k, x)
    np.testing.assert_array_equal(st2.read("linear", k, x), whole)


def test_sample_grid_is_the_simulators():
    s = PositionSensor()
    assert s.period == 2e-5
    k = s.sample_indices(1e-4, 2e-4)  # (t0, t1]
    np.testing.assert_array_equal(k, [6, 7, 8, 9, 10])


def test_reads_must_move_forward():
    st = PositionSensor().open()
    st.read("linear", np.arange(1, 5), np.zeros(4))
    with pytest.raises(ValueError, match="must increase"):
        st.read("linear", np.arange(3, 6), np.zeros(3))


@pytest.mark.parametrize("kw, match", [
    (dict(rate=0.0), "`rate`"),
    (dict(noise_x=-1e-9), "`noise_x`"),
    (dict(dropout=1.0), "`dropout`"),
    (dict(latency=math.nan), "`latency`"),
])
def test_validation_names_the_argument(kw, match):
    with pytest.raises(ValueError, match=match):
        PositionSensor(**kw)
