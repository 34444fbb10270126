"""The compiled observer against its filterpy reference: the same Kalman filters, to rounding."""

import math

import numpy as np
import pytest

from stickskid_ctrl import Parameters, PiecewiseLinear, Sawtooth
from stickskid_ctrl.positioning.closed_loop import perturbed
from stickskid_ctrl.positioning.drive_log import DriveLog, steps_before
from stickskid_ctrl.positioning.observer import AxisObserver
from stickskid_ctrl.positioning.sensor import PositionSensor

P = Parameters.dynamic()
# rounding: the two engines sum the same products in other orders (BLAS against loops),
# some 1e-16 relative per operation over a few thousand filter steps. A state is compared in
# units of its standard deviation plus its largest magnitude so far in the run: the fast stick
# states are small differences of large terms of F x, whose rounding is relative to those terms
# (measured: 5e-13 at worst over the six cases in these units; 1.1e-12 relative to the
# present value alone; the covariances agree to 2e-15)
TOL = 1e-12


def _schedule(mode, rng, dt):
    """A move of every kind: fine ramps and holds, coarse chunks both ways back to back, fine again."""
    unit = 1e-9 if mode == "linear" else 1e-7  # about one step per 100 V (m or rad)
    drives, t = [], 0.0

    def fine(n, u0, u1):
        nonlocal t
        t1 = t + n * dt
        drives.append((t, t1, PiecewiseLinear([t, t1], [u0, u1])))
        t = t1

    def coarse(n, amplitude, direction):
        nonlocal t
        d = Sawtooth(amplitude, direction=direction, t0=t)
        drives.append((t, t + n * d.period, d))
        t += n * d.period

    fine(30, 0.0, 0.0)
    fine(10, 0.0, rng.uniform(5, 40))
    fine(20, drives[-1][2](t), drives[-1][2](t))
    fine(10, drives[-1][2](t), 0.0)
    coarse(int(rng.integers(3, 9)), rng.uniform(60, 150), 1)
    coarse(2, rng.uniform(40, 150), -1)
    coarse(1, rng.uniform(40, 150), 1)
    for _ in range(12):  # PI-like ticks of a few samples each
        u = drives[-1][2](t) if isinstance(drives[-1][2], PiecewiseLinear) else 0.0
        fine(5, u, float(np.clip(u + rng.normal(0, 5), -20, 60)))
    fine(40, drives[-1][2](t), drives[-1][2](t))
    return drives, t, unit


def _truth(drives, ts, unit):
    """A plausible true position at the reading times: steps of the coarse chunks plus g U in stick."""
    x = np.zeros(ts.size)
    rest = 0.0
    for t0, t1, d in drives:
        sel = (ts > t0) & (ts <= t1)
        if isinstance(d, Sawtooth):
            n, _ = steps_before(d, t0, ts[sel])
            x[sel] = rest + n * d.direction * d.amplitude * 0.01 * unit + 0.004 * unit * d(ts[sel])
            rest += round((t1 - t0) / d.period) * d.direction * d.amplitude * 0.01 * unit
        else:
            x[sel] = rest + 0.004 * unit * d(ts[sel])
    return x


def _same(a, b, scale):
    """|a - b| <= TOL in units of `scale` plus |b|."""
    return np.all(np.abs(a - b) <= TOL * (scale + np.abs(b)))


@pytest.mark.parametrize("mode", ["linear", "angular"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_filters_equal_filterpy_on_the_same_readings(mode, seed):
    rng = np.random.default_rng([seed, mode == "linear"])
    model = perturbed(P, rng, N=0.5, mu=0.4, q33=0.3)  # the observer's model, from a wide box
    sensor = PositionSensor(seed=seed, dropout=0.1)
    drives, t_end, unit = _schedule(mode, rng, sensor.period)
    k = np.arange(1, int(t_end / sensor.period) + 1)
    ts = k * sensor.period
    z = sensor.open().read(mode, k, _truth(drives, ts, unit))
    skid_time = 5e-6 if seed == 2 else 0.0  # a skid past the lull blanks the first readings of a ramp
    obs = {e: AxisObserver(model, mode, sensor, engine=e, skid_time=skid_time) for e in ("compiled", "filterpy")}
    for o in obs.values():
        for rec in drives:
            o.add_drive(*rec)
    a, b = obs["compiled"], obs["filterpy"]
    i = 0
    kinds = set()
    peak = {"coarse": 0.0, "fine": 0.0}
    while i < ts.size:
        j = min(i + int(rng.integers(1, 40)), ts.size)  # deliveries of any size, across records
        for o in obs.values():
            o.process(ts[i:j], z[i:j])
        i = j
        kinds.add(a.kind)
        for name, fa, fb in (("coarse", a.coarse_kf, b.coarse_kf), ("fine", a.fine_kf, b.fine_kf)):
            s = np.sqrt(np.abs(np.diag(fb.P)))
            peak[name] = np.maximum(peak[name], np.abs(fb.x.ravel()))
            assert _same(fa.x.ravel(), fb.x.ravel(), s + peak[name])
            assert _same(fa.P, fb.P, np.outer(s, s))
        xa, sa = a.estimate(ts[j - 1] + 3 * sensor.period)
        xb, sb = b.estimate(ts[j - 1] + 3 * sensor.period)
        assert _same(xa, xb, sb) and _same(sa, sb, sb)
    assert kinds == {"fine", "coarse"}  # both filters and both handovers were exercised
    for name in ("n_steps", "n_updates", "n_skipped", "n_lost", "k", "kind"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.n_lost > 0 and a.n_steps > 0
    assert a.log_t == b.log_t
    assert _same(np.array(a.log_x), np.array(b.log_x), np.array(b.log_s))
    assert _same(np.array(a.log_s), np.array(b.log_s), np.array(b.log_s))


@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("skid_time", [0.0, 5e-6])
def test_steps_before_counts_the_abrupt_slopes_before_each_time(direction, skid_time):
    # independent of the period arithmetic: the abrupt slopes listed, then counted and their blanked
    # times tested for each time (random times: none on a boundary, where the rounding rules decide)
    d = Sawtooth(100.0, direction=direction, t0=3e-5)
    t = d.t0 + np.random.default_rng(direction + 2).uniform(0.0, 20 * d.period, 3000)
    slopes = d.t0 + np.arange(21) * d.period + (d.ramp_time if direction == 1 else 0.0)  # where each starts
    n, blank = steps_before(d, d.t0, t, skid_time)
    assert np.array_equal(n, np.sum(slopes[None, :] < t[:, None], axis=1))
    after = d.fall_time + max(d.lull, skid_time)  # the slope, then the lull or the skid if it runs longer
    # forward, the first period's start is blanked as every period's is (a coarse record just before
    # may have ended in a skid): as after a slope one period earlier
    slopes = np.r_[slopes[0] - d.period, slopes] if direction == 1 else slopes
    inside = (slopes[None, :] < t[:, None]) & (t[:, None] < slopes[None, :] + after)
    assert np.array_equal(blank, np.any(inside, axis=1))
    assert [steps_before(d, d.t0, v, skid_time) for v in t[:50]] == list(zip(n[:50].tolist(), blank[:50].tolist()))


def test_unknown_engine_is_named():
    with pytest.raises(ValueError, match="`engine` = 'fast' breaks the rule"):
        AxisObserver(P, "linear", PositionSensor(), engine="fast")


def test_step_std_is_the_step_model_noise():
    obs = AxisObserver(P, "linear", PositionSensor())
    A = 80.0
    expected = obs.kappa * A * (obs.repeatability + obs.nonlinearity * (obs.threshold / A) ** 2)
    assert obs.step_std(A) == pytest.approx(abs(expected), rel=1e-15)
    assert math.isfinite(obs.step_std(-A))


class _Wrapped:
    """A drive known only as a callable: the log evaluates it through Python."""

    def __init__(self, d):
        self.d = d

    def __call__(self, t):
        return self.d(t)


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_voltage_grid_is_numpys_interpolation_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    dt = 2e-5
    compiled, called = DriveLog(), DriveLog()
    t = 0.0
    for _ in range(40):
        if rng.uniform() < 0.2:
            d = Sawtooth(rng.uniform(40, 150), direction=int(rng.choice([-1, 1])), t0=t)
            t1 = t + int(rng.integers(1, 4)) * d.period
            rec, ref = d, d
        else:
            t1 = t + int(rng.integers(1, 12)) * dt + rng.choice([0.0, rng.uniform(0, dt)])  # on the grid or off
            # knots beyond the record and inside it, voltages of any sign
            kt = np.sort(np.r_[t - rng.uniform(0, dt), rng.uniform(t, t1, int(rng.integers(0, 3))),
                               t1 + rng.uniform(0, dt)])
            rec = PiecewiseLinear(kt, rng.uniform(-30, 150, kt.size))
            ref = _Wrapped(rec)
        compiled.add(t, t1, rec)
        called.add(t, t1, ref)
        t = t1
    k_end = int(t / dt)
    for _ in range(200):
        k0 = int(rng.integers(0, k_end))
        k1 = int(rng.integers(k0, min(k0 + 30, k_end) + 1))
        a, b = compiled.voltage_grid(k0, k1, dt), called.voltage_grid(k0, k1, dt)
        assert a.tobytes() == b.tobytes(), (k0, k1)
