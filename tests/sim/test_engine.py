"""The compiled integrator's contract: callable drives in threads and nested runs, non-finite
values ending a run with a status, the sample grid, the checks before the kernel reads, and
the shortcuts of its right-hand side and modal form."""

import dataclasses
import math
import threading

import numpy as np
import pytest

from stickskid_ctrl import Parameters, Sawtooth, simulate
from stickskid_ctrl.model.friction import stribeck
from stickskid_ctrl.model.plant import NPACK, PACK_FIELDS, PACK_INDEX, pack, stick_matrices
from stickskid_ctrl.sim import _engine, _output, _setup
from stickskid_ctrl.sim.lti import modal_form
from stickskid_ctrl.sim.clock import first_sample, last_sample

D = Sawtooth()
P = Parameters.dynamic()
SPAN = 0.05 * D.period  # stick only: the callable path is slow, this is what it must get right


def _scaled(k):
    return lambda t: k * float(D(t))


def test_callable_drives_in_four_threads_each_get_their_own_drive():
    alone = [simulate(P, _scaled(k), "linear", SPAN) for k in (0.4, 0.6, 0.8, 1.0)]
    got = [None] * 4
    barrier = threading.Barrier(4)

    def work(i, k):
        barrier.wait()
        got[i] = simulate(P, _scaled(k), "linear", SPAN)

    threads = [threading.Thread(target=work, args=(i, k)) for i, k in enumerate((0.4, 0.6, 0.8, 1.0))]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    for a, b in zip(alone, got):
        assert b.success, b.message
        # the same drive gives the same computation, bit for bit, whatever runs beside it
        assert np.array_equal(a.x, b.x) and np.array_equal(a.U, b.U)
    # and the drives were really different: x scales with the voltage in stick (linear model)
    assert got[0].x[-1] == pytest.approx(0.4 * got[3].x[-1], rel=1e-3)


def test_a_drive_that_calls_simulate_inside_keeps_its_own_drive():
    inner_results = []

    def drive(t):
        if not inner_results:  # a nested run with a callable drive of its own, during the outer run
            inner_results.append(simulate(P, _scaled(0.5), "linear", 0.01 * D.period))
        return float(D(t))

    outer = simulate(P, drive, "linear", SPAN)
    plain = simulate(P, lambda t: float(D(t)), "linear", SPAN)
    assert outer.success and inner_results[0].success
    assert np.array_equal(outer.x, plain.x)
    ref = simulate(P, _scaled(0.5), "linear", 0.01 * D.period)
    assert np.array_equal(inner_results[0].x, ref.x)


def test_a_drive_that_raises_leaves_no_drive_behind():
    def bad(t):
        raise RuntimeError("broken drive")

    with pytest.raises(RuntimeError, match="broken drive"):
        simulate(P, lambda t: bad(t) if t > 0.01 * D.period else 0.0, "linear", SPAN)
    assert not getattr(_engine._dopri.DRIVES, "stack", [])
    assert simulate(P, _scaled(1.0), "linear", SPAN).success


class _GoesBad:
    """A callable drive that is the sawtooth until t_bad, then `value` (u_max given: no probing)."""

    u_max = 150.0

    def __init__(self, t_bad, value):
        self.t_bad, self.value = t_bad, value

    def __call__(self, t):
        return self.value if t >= self.t_bad else float(D(t))


def _interval(message):
    a = message.split("between t = ")[1]
    return float(a.split(" s and ")[0]), float(a.split(" s and ")[1].split(" s")[0])


@pytest.mark.parametrize("bad_value", [math.nan, math.inf, 1e308])
def test_a_non_finite_value_ends_the_run_saying_which_state_and_when(bad_value):
    t_bad = 0.02 * D.period
    r = simulate(P, _GoesBad(t_bad, bad_value), "linear", SPAN)
    assert not r.success
    assert "non-finite" in r.message and "phi_dot" in r.message, r.message  # U enters through phi''
    t0, t1 = _interval(r.message)
    assert t0 <= t_bad <= t1  # the reported interval holds the first bad instant
    assert t1 - t0 < 1e-3 * D.period
    assert np.all(np.isfinite(r.x)) and r.t[-1] <= t_bad  # what was computed before it is kept
    assert r.final_state.t <= t_bad


# ------------------------------------------------------------------ grid
@pytest.mark.parametrize("t0, t_end, st, origin, period", [
    (0.0, 3 * D.period, D.fall_time / 8, 0.0, D.period),
    (0.37 * D.period, 2.9 * D.period, 1.3e-6, 0.0, D.period),
    (2e-5, 5e-4, 1e-5, 1.5e-5, 3e-5),       # boundaries that fall on grid points too
    (1e-6, 1.7e-5, 1e-6, 0.0, math.inf),    # no period: callable drives
    (0.0, 4 * D.period, math.inf, 0.0, D.period),  # period ends only
])
def test_sample_grid_is_the_sorted_union_of_grid_boundaries_and_ends(t0, t_end, st, origin, period):
    times, bounds = _output.sample_grid(t0, t_end, st, origin, period)
    grid = np.arange(first_sample(t0, st), last_sample(t_end, st) + 1) * st if math.isfinite(st) else np.zeros(0)
    if math.isfinite(period):
        j = np.arange(max(math.ceil((t0 - origin) / period - 1e-9), 0), math.floor((t_end - origin) / period + 1e-9) + 1)
        ref_b = np.clip(origin + j * period, t0, t_end)
    else:
        ref_b = np.zeros(0)
    ref = np.unique(np.concatenate((grid[(grid >= t0) & (grid <= t_end)], ref_b, [t0, t_end])))
    assert np.array_equal(times, ref)
    assert np.array_equal(bounds, ref_b)


# ------------------------------------------------------- kernel arguments
def _problem():
    kt, ku = D.knots(0.0, D.period)
    return (_engine.Problem(pack(P, "linear"), kt, ku, False, 1e-6, 1e-6 * np.array([7.5e-5, 470.0, 3e-8, 0.2, 2.5e-9]), math.inf, 10, 10**6),
            _engine.Start(0.0, np.zeros(5), 0, 0.0, 1e-8, 0.0),
            _engine.Samples(np.array([0.0, D.period]), np.zeros((_output.NROWS, 2)), np.zeros(2, dtype=np.int64)))


@pytest.mark.parametrize("field, bad", [
    ("atol", np.ones(4)), ("p", np.ones(NPACK - 1)), ("ku", np.ones(3)), ("y", np.zeros(6)),
    ("cols", np.zeros((_output.NROWS, 3))), ("phases", np.zeros(3, dtype=np.int64)), ("phase", 2), ("kt", np.array([0.0])),
])
def test_kernel_arguments_of_the_wrong_size_are_refused_before_the_call(field, bad):
    pb, st, smp = _problem()
    if field in pb._fields:
        pb = pb._replace(**{field: bad})
    elif field in st._fields:
        st = st._replace(**{field: bad})
    else:
        smp = smp._replace(**{field: bad})
    with pytest.raises(ValueError, match=f"`{field}`"):
        _engine.run(pb, _engine.NO_MODAL, st, smp)


def test_kernel_runs_with_the_checked_arguments():
    pb, st, smp = _problem()
    end, ev_f, kinds, stats = _engine.run(pb, _engine.NO_MODAL, st, smp)
    assert stats[_engine.S_STATUS] == _engine.OK and end[0] == D.period and kinds.size == ev_f.shape[1] >= 2


def test_packing_table_fills_every_field_in_order():
    p = Parameters.dynamic()
    v = pack(p, "angular")
    assert v.shape == (NPACK,) == (len(PACK_FIELDS),)
    for name in ("d31", "rs", "N", "mu_s", "sigma0", "a1"):
        assert v[PACK_INDEX[name]] == getattr(p, name)
    assert v[PACK_INDEX["J_stick"]] == p.stick_inertia("angular")
    assert v[PACK_INDEX["angular"]] == 1.0 and pack(p, "linear")[PACK_INDEX["angular"]] == 0.0
    q = dataclasses.replace(p, a1=0.0)
    assert pack(q, "linear")[PACK_INDEX["dx_order"]] == 1.0


def test_stribeck_curve_is_the_printed_formula_to_the_last_bit_where_the_exponential_is_skipped():
    # The shortcut g = mu_c for large (V/v_s)^2 must round exactly like the formula, over a wide box
    # of friction coefficients (mu_c down to 1e-6, mu_s - mu_c up to ten times mu_s) and speeds
    # around the cut (|V/v_s| up to 60).
    rng = np.random.default_rng(13)
    for _ in range(20000):
        mu_c = 10 ** rng.uniform(-6, 0)
        mu_s = mu_c + 10 ** rng.uniform(-8, 1) * rng.integers(0, 2)
        v_s = 10 ** rng.uniform(-6, -1)
        V = v_s * rng.uniform(-60, 60)
        assert stribeck(V, mu_c, mu_s, v_s) == mu_c + (mu_s - mu_c) * math.exp(-(V / v_s) ** 2)


def test_stick_modal_form_with_one_mode_per_conjugate_pair_rebuilds_the_full_one():
    # Seeded layers from a wide box (resonances 100 kHz - 2 MHz, damping 1e-3 - 0.1, both modes):
    # the kept modes, weighted, give the same states and outputs as all modes, to rounding.
    rng = np.random.default_rng(12)
    for _ in range(10):
        w1, w2 = 2 * math.pi * rng.uniform(1e5, 2e6, size=2)
        z1, z2 = rng.uniform(1e-3, 0.1, size=2)
        p = dataclasses.replace(Parameters.paper(), a1=1 / w1**2, b1=2 * z1 / w1, a2=1 / w2**2, b2=2 * z2 / w2)
        mode = ("linear", "angular")[int(rng.integers(2))]
        A, B, c, d, c_dx, d_dx, act = stick_matrices(p, mode)
        lam, V, Vinv, _ = modal_form(A)
        md, _ = _setup._modal(p, mode)
        assert md.lam.size == lam.size // 2 and np.all(md.weight == 2)  # two oscillatory modes: one of each pair
        x = rng.normal(size=len(act)) * np.abs(np.diag(V @ V.conj().T)) ** 0.5
        full = (V @ (Vinv @ x)).real
        half = (md.V @ (md.Vinv @ x)).real
        assert np.allclose(half, full, rtol=0, atol=1e-12 * np.abs(full).max())
        gain = p.stick_force_gain(mode)
        assert np.isclose((md.Cout[0] @ (md.Vinv @ x)).real, gain * (c @ x), rtol=1e-10, atol=0)
