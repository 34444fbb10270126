"""The supervisor's learnt step: recovery of known steps from the observer's corrections, and closed loops
on plants whose steps near the threshold are far from the model's."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from stickskid_ctrl import Parameters, Sawtooth
from stickskid_ctrl.analysis.reach import reachability
from stickskid_ctrl.positioning.closed_loop import assert_reaches, run_closed_loop
from stickskid_ctrl.analysis.steps import analytic_step_gain
from stickskid_ctrl.model.params import MODES
from stickskid_ctrl.positioning.controller import PositioningController
from stickskid_ctrl.positioning.observer import KAPPA_UNCERTAINTY
from stickskid_ctrl.positioning._step_learning import StepLearner

P = Parameters.dynamic()
KAPPA = 2.5e-10  # m/V: the stub observer's step per volt (a plain plant: the step is kappa A)
LATENCY = 40e-6


class _Observer:
    """What the observer's estimate is at a plan: the skids whose blanked time has ended before its last
    reading are seen (the plant's step), the later ones predicted (kappa A), plus the estimate's noise;
    its standard deviation counts each step not seen yet at the prediction's spread (`spread` of it)."""

    def __init__(self, rng, noise, spread=0.0, kappa=KAPPA):
        self.kappa, self.kappa0 = kappa, KAPPA  # learnt, and the model's (the prior)
        self.t, self.rng, self.noise, self.spread = -math.inf, rng, noise, spread
        self.skids = []  # (end of the blanked time, plant's step, predicted step)

    def effective_amplitude(self, A):
        return A

    def step_std(self, A):
        return self.spread * KAPPA * A

    def estimate(self, t):
        self.t = t - LATENCY
        x = sum(made if end < self.t else pred for end, made, pred in self.skids)
        unseen = sum((self.spread * pred) ** 2 for end, made, pred in self.skids if end >= self.t)
        return x + self.rng.normal(0.0, self.noise), math.sqrt(self.noise**2 + unseen)


def _run_single_steps(made_per_direction, n_plans, noise_fraction, seed=0, spread=0.0, amplitudes=None,
                      kappa=KAPPA, made_on_reversal=None):
    """Single-period chunks at 30 V (or at ``amplitudes[direction]``), three forward then three backward,
    planned one after the other; the observer predicts kappa A (`kappa`, the model's KAPPA by default).
    The first step of each three after the first three makes ``made_on_reversal[direction]`` when given.

    (Strictly alternating steps would be seen in pairs only: a forward skid's blanked time ends as the
    next period's reverse skid starts, so only their difference would be seen.)"""
    d = Sawtooth()
    obs = _Observer(np.random.default_rng(seed), noise_fraction * KAPPA * 30.0, spread, kappa)
    steps = StepLearner(SimpleNamespace(obs=obs), d, 1e-6, 150.0, [20.0, 150.0])
    amplitudes = amplitudes or {1: 30.0, -1: 30.0}
    t, missing = 0.0, []
    for k in range(n_plans):
        x, s = obs.estimate(t)
        missing.append(steps.observe(x, s))
        way = 1 if k % 6 < 3 else -1
        steps.planned(t, 1, amplitudes[way], way)
        made = made_per_direction[way]
        if made_on_reversal is not None and k >= 3 and k % 3 == 0:
            made = made_on_reversal[way]
        # where the observer reads the skid again (the end of its blanked time, as the supervisor reckons it)
        end = t + (d.period - d.lull if way == 1 else d.fall_time) + max(1e-6, d.lull)
        obs.skids.append((end, way * made, way * kappa * amplitudes[way]))
        t += d.period
    return steps, missing


def test_learnt_step_recovers_steps_far_from_the_prediction_each_way():
    # forward the plant steps 11 x the prediction, backward half of it (a threshold shifted below the
    # model's, and a plant that steps unequally both ways): single steps, three each way in turn, each
    # seen one or two plans later, some mixed in the corrections with the next; 40 plans, the estimate's
    # noise 2 % of a prediction: each way's step is a least-squares mean over ~15 corrections, ~1 % of it
    p = KAPPA * 30.0
    steps, missing = _run_single_steps({1: 11.0 * p, -1: 0.5 * p}, 40, 0.02)
    assert steps.step(30.0, 1) == pytest.approx(11.0 * p, rel=0.03)
    assert steps.step(30.0, -1) == pytest.approx(0.5 * p, rel=0.05)
    assert all(m is None for m in missing)
    # the amplitude of a forward step of 5.5 p on the learnt curve: at 30 V the curve is 11 p, at the
    # floor of the curve (20 V) the prediction: between them, never above 30 V
    assert 20.0 <= steps.amplitude_for(5.5 * p, 20.0, 1) <= 30.0


def test_a_step_not_read_yet_counts_at_its_learnt_size():
    # the same plant (forward 11 x the prediction): a forward step planned and not read yet at the next
    # plan (its blanked time ends after the observer's last reading) is in the estimate at the observer's
    # prediction p; the supervisor's estimate adds the learnt step instead, 10 p more (to the learnt
    # step's 3 %); once read, nothing is added
    p = KAPPA * 30.0
    steps, _ = _run_single_steps({1: 11.0 * p, -1: 0.5 * p}, 40, 0.02)
    d, obs = Sawtooth(), steps.obs
    t = 40 * d.period
    x, s = obs.estimate(t)
    steps.observe(x, s)
    steps.planned(t, 1, 30.0, 1)
    obs.skids.append((t + d.period - d.lull + max(1e-6, d.lull), 11.0 * p, p))
    x, s = obs.estimate(t + d.period)  # the last reading 40 us before: the skid is not read
    steps.observe(x, s)
    assert steps.unread_correction() == pytest.approx(10.0 * p, rel=0.03)
    x, s = obs.estimate(t + 2 * d.period)
    steps.observe(x, s)
    assert steps.unread_correction() == 0.0


def test_steps_that_go_missing_are_reported():
    # the plant does not skid at 30 V either way: within a few plans the band's step is under a tenth of
    # the prediction
    steps, missing = _run_single_steps({1: 0.0, -1: 0.0}, 8, 0.02)
    assert pytest.approx(30.0) in missing and steps.step(30.0, 1) < 0.1 * KAPPA * 30.0


def test_a_missing_band_says_nothing_of_the_full_step():
    # forward, full-amplitude steps 1.3 x the prediction (kappa still learning); backward, steps at 30 V
    # that the plant does not make (the band goes missing, its ratio to the floor of a twentieth). The
    # backward full step, never seen, is the forward ratio's at the full amplitude: 1.3 x the prediction
    # (to the learnt ratio's few percent), not the missing band's twentieth carried up to 150 V; between
    # the band and the full amplitude the curve rises from the one to the other
    p150 = KAPPA * 150.0
    steps, missing = _run_single_steps({1: 1.3 * p150, -1: 0.0}, 24, 0.02, amplitudes={1: 150.0, -1: 30.0})
    assert any(m == pytest.approx(30.0) for m in missing)
    assert steps.step(150.0, 1) == pytest.approx(1.3 * p150, rel=0.03)
    assert steps.step(150.0, -1) == pytest.approx(1.3 * p150, rel=0.03)
    assert steps.step(30.0, -1) < 0.1 * KAPPA * 30.0
    assert KAPPA * 90.0 * 0.05 < steps.step(90.0, -1) < KAPPA * 90.0 * 1.3


def test_a_step_the_estimate_cannot_resolve_is_not_called_missing():
    # a plant in another regime of its step curve: it steps a fifth of the prediction each way, and the
    # prediction of a step not read yet is uncertain by all of itself (the estimate at a plan carries it),
    # while the readings that follow a skid fix the position to 2 % of a prediction. Each correction is
    # judged on the part of the estimate already read: a step that is surely made is never called
    # missing, and the fifth is learnt. Backward to 10 % over 12 plans; forward more slowly: the first
    # step of each three reverses, a step of its own, and the backward one is read only together with
    # the forward step before it (the forward skid's readings come after the next period's abrupt
    # rise), so that forward step is learnt through the pair, against the reversing step's prior (the
    # prediction, five times the plant's step): 0.29 p after 12 plans, 0.22 p after 72
    p = KAPPA * 30.0
    steps, missing = _run_single_steps({1: 0.2 * p, -1: 0.2 * p}, 12, 0.02, spread=1.0)
    assert all(m is None for m in missing)
    assert steps.step(30.0, 1) == pytest.approx(0.2 * p, rel=0.5)
    assert steps.step(30.0, -1) == pytest.approx(0.2 * p, rel=0.1)


def test_the_first_step_reversing_a_run_is_not_its_band():
    # two single steps then a run of four periods at 30 V, each way in turn; the first single step after
    # each run makes nothing (its abrupt slope meets the run's last skid the other way: seen on the wide
    # box, a backward step right after a forward run moving forward), every other step the prediction p. The band is learnt as p (to 3 %, the estimate's 2 % noise over ~20
    # corrections) and never called missing; the reversals' shortfall goes to their offset. (Taken as
    # the band's, the steps that made nothing pull the band towards nothing, and it goes missing.)
    d = Sawtooth()
    p = KAPPA * 30.0
    obs = _Observer(np.random.default_rng(0), 0.02 * p)
    steps = StepLearner(SimpleNamespace(obs=obs), d, 1e-6, 150.0, [20.0, 150.0])
    t, missing = 0.0, []
    for k in range(12):
        way = 1 if k % 2 == 0 else -1
        for j, n in enumerate((1, 1, 4)):
            x, s = obs.estimate(t)
            missing.append(steps.observe(x, s))
            steps.planned(t, n, 30.0, way)
            for _ in range(n):
                end = t + (d.period - d.lull if way == 1 else d.fall_time) + max(1e-6, d.lull)
                made = 0.0 if (k > 0 and j == 0) else p
                obs.skids.append((end, way * made, way * p))
                t += d.period
    assert all(m is None for m in missing)
    assert steps.step(30.0, 1) == pytest.approx(p, rel=0.03)
    assert steps.step(30.0, -1) == pytest.approx(p, rel=0.03)


def test_a_step_that_reverses_the_last_chunk_is_learnt_as_its_own():
    # single steps, three each way in turn: the first of each three reverses the last chunk, and makes
    # what a plant whose skids outlast the period makes there (forward 0.3 x, backward 2.5 x its other
    # steps: the last skid the other way and its own meet), every other step the prediction p. The
    # band's step and the reversing step are each learnt (to 5 %: the estimate's 2 % noise over ~13 and
    # ~7 corrections), and neither is called missing. (Taken as the band's, the reversals pull each way's
    # learnt step towards theirs: 0.40 p forward, 1.32 p backward.)
    p = KAPPA * 30.0
    steps, missing = _run_single_steps({1: p, -1: p}, 42, 0.02, made_on_reversal={1: 0.3 * p, -1: 2.5 * p})
    assert all(m is None for m in missing)
    assert steps.step(30.0, 1) == pytest.approx(p, rel=0.05)
    assert steps.step(30.0, -1) == pytest.approx(p, rel=0.05)
    assert steps.step(30.0, 1, reverses=True) == pytest.approx(0.3 * p, rel=0.1)  # 0.3 p: 10 % of it, 0.03 p
    assert steps.step(30.0, -1, reverses=True) == pytest.approx(2.5 * p, rel=0.05)
    # a reversing step far from every reversing step seen (2 % of the full amplitude) is its band's
    assert steps.step(60.0, 1, reverses=True) == steps.step(60.0, 1)


def test_the_amplitude_nearest_a_step_on_a_curve_with_regimes():
    # forward single steps at 30 and 150 V in turn; the plant steps twice the prediction at 30 V and a
    # fifth of it at 150 V (on some wide-box plants the step jumps several-fold between amplitudes, down as
    # well as up): at 30 V the learnt curve steps 60 kappa, at 150 V 30 kappa. Asked for a step of 30
    # kappa from 30 V up, the curve made non-decreasing gives 30 V (twice the step asked); the nearest
    # amplitude is the full one, whose step is the one asked to the learnt step's few percent
    d = Sawtooth()
    obs = _Observer(np.random.default_rng(0), 0.02 * KAPPA * 30.0)
    steps = StepLearner(SimpleNamespace(obs=obs), d, 1e-6, 150.0, [20.0, 150.0])
    t = 0.0
    for k in range(30):
        x, s = obs.estimate(t)
        assert steps.observe(x, s) is None
        A = 30.0 if k % 2 == 0 else 150.0
        steps.planned(t, 1, A, 1)
        made = 2.0 * KAPPA * 30.0 if A == 30.0 else 0.2 * KAPPA * 150.0
        obs.skids.append((t + d.period - d.lull + max(1e-6, d.lull), made, KAPPA * A))
        t += d.period
    size = 30.0 * KAPPA
    assert steps.step(30.0) == pytest.approx(2.0 * size, rel=0.05)
    assert steps.step(150.0) == pytest.approx(size, rel=0.05)
    assert steps.step(steps.amplitude_for(size, 30.0)) > 1.5 * size
    assert steps.nearest_amplitude(size, 30.0) == 150.0


def test_missing_is_judged_against_the_models_step():
    # the observer's kappa learnt on long runs at 20 x the model's (a model whose full amplitude sits
    # near its threshold, a plant whose threshold is lower): at 30 V the plant steps as its model, a
    # twentieth of the observer's prediction. That is a step (the plant's curve is not the model's
    # scaled), never missing, and it is learnt (to 3 %)
    p = KAPPA * 30.0
    steps, missing = _run_single_steps({1: p, -1: p}, 24, 0.02, kappa=20.0 * KAPPA)
    assert all(m is None for m in missing)
    assert steps.step(30.0, 1) == pytest.approx(p, rel=0.03)
    assert steps.step(30.0, -1) == pytest.approx(p, rel=0.03)


def test_a_step_known_only_to_its_prior_is_not_called_missing():
    # the estimate's noise as large as a step (readings that cannot resolve one): the learnt step stays
    # near its prior, within two of its standard deviations of nothing, which says nothing of whether
    # the plant skids; a band is missing only when it is surely under half the prediction
    p = KAPPA * 30.0
    steps, missing = _run_single_steps({1: p, -1: p}, 12, 1.0)
    assert all(m is None for m in missing)


@pytest.fixture(scope="module")
def ctl():
    return PositioningController(P)


@pytest.mark.parametrize("fN, fmu, fq, target", [
    (0.7, 0.8, 1.1, (3.3e-6, -0.41e-3)),  # threshold 0.51 x the model's: steps near the floor larger
    (1.3, 1.15, 0.92, (0.8e-6, 0.6e-3)),  # threshold 1.62 x: the floor just above the plant's threshold
])
def test_reaches_targets_on_plants_whose_threshold_moved(ctl, fN, fmu, fq, target):
    # the default controller of the dynamic set on plants at the edges of the box (N +-30 %, mu +-20 %,
    # q33 +-10 %): the threshold, mu_s N / q33, moves by 0.51 x and 1.62 x, so near the floor the plant's
    # steps are far from the model's; within the tolerances inside the settling budget
    c = ctl
    plant = dataclasses.replace(P, N=P.N * fN, mu_s=P.mu_s * fmu, mu_c=P.mu_c * fmu, q33=P.q33 * fq)
    r = run_closed_loop(plant, c, target=target, sensor=dataclasses.replace(c.sensor, seed=5))
    assert_reaches(r, max_settling_time="budget")


@pytest.mark.parametrize("draw, copy, target, seed", [
    # angular steps of about one tolerance near the skid threshold: 4900 of them (1.1 s of stepping)
    (dict(e=0.000605, ri=0.001221, q31=0.8122, a1=1.49e-13, b1=4.74e-08, a2=4.617e-13, b2=1.217e-07,
          rs=0.0003502, m=3.579e-07, J_C=1.755e-14, J_O=1.415e-10, R=0.01953, N=0.01595, sigma1=56.08),
     dict(q33=1.077, N=0.01979, mu_c=0.2314, mu_s=0.2893), (8.7086e-6, 0.43867e-3), 7),
    # 230 linear steps, the angular target inside the fine window
    (dict(q31=0.5436, a1=3.205e-14, b1=2.849e-08, a2=4.688e-14, b2=1.269e-08, N=0.0256, sigma1=0.4474),
     dict(q33=0.9317, N=0.02789, mu_c=0.2031, mu_s=0.2538), (-8.0844e-6, 0.58863e-6), 92296179),
])
def test_steps_near_the_threshold_are_not_trusted_beyond_the_threshold_uncertainty(draw, copy, target, seed):
    # wide-box plants designed on the draw and run on a copy whose threshold moved (N, mu, q33): the
    # coarse estimate must weigh its stick readings against steps whose size near the threshold is
    # uncertain by about half; trusting them to 5 % left the first 6.5 tolerances off in hold (its
    # estimate 0.11 tol certain), the second 1.01 x its budget; within the tolerances inside the budget
    ctl = PositioningController(dataclasses.replace(P, **draw))
    r = run_closed_loop(dataclasses.replace(P, **{**draw, **copy}), ctl, target=target,
                        sensor=dataclasses.replace(ctl.sensor, seed=seed))
    assert_reaches(r, max_settling_time="budget")


def test_long_runs_go_at_the_full_amplitude_where_the_step_is_learnt():
    # a wide-box plant whose step jumps by a fifth between the amplitudes at which its model's step curve
    # is measured (127.5 and 150 V; the copy's jumps sit elsewhere than the draw's): 16 periods at 141 V,
    # then a run of 151 at 147 V on the step learnt at 141 V, overshot the linear target by 1.2 um (94
    # periods of the 133 the move needs) and it settled at 1.02 x its budget. The long runs go at the
    # full amplitude, where the first chunk learns the step: the periods commanded are the move's own
    # (133 at the plant's full step) plus a few single landing ones, and it settles inside the budget
    draw = dict(q31=0.7272, a1=8.789e-14, b1=5.194e-08, a2=2.596e-13, b2=7.276e-08, N=0.04877, sigma1=2.206)
    ctl = PositioningController(dataclasses.replace(P, **draw))
    plant = dataclasses.replace(P, **{**draw, "q33": 1.036, "N": 0.05544, "mu_c": 0.226, "mu_s": 0.2825})
    target = (-5.6025e-6, 0.14598e-3)
    r = run_closed_loop(plant, ctl, target=target, sensor=dataclasses.replace(ctl.sensor, seed=1721221114))
    assert_reaches(r, max_settling_time="budget")
    full = reachability(plant, "linear", u_range=ctl.u_range, drive=ctl.drives["linear"]).full_step
    needed = math.ceil(abs(target[0]) / full)
    assert needed <= r.steps_commanded["linear"] <= needed + 6


def _run_on_copy(draw, copy, target, seed):
    """The default controller designed on the draw (Parameters.dynamic() with `draw`), run on its copy."""
    ctl = PositioningController(dataclasses.replace(P, **draw))
    r = run_closed_loop(dataclasses.replace(P, **{**draw, **copy}), ctl, target=target,
                        sensor=dataclasses.replace(ctl.sensor, seed=seed))
    return ctl, r


def _assert_lands(ctl, r, spare, modes=MODES):
    """Within the tolerances inside the settling budget, with no hunt: the periods commanded in each of
    `modes` are at most the move's own at the copy's full step plus `spare` (a landing of single ones)."""
    assert_reaches(r, max_settling_time="budget")
    for mode in modes:
        full = reachability(r.params, mode, u_range=ctl.u_range, drive=ctl.drives[mode]).full_step
        assert r.steps_commanded[mode] <= math.ceil(abs(r.target[MODES.index(mode)]) / full) + spare


def test_lands_on_a_plant_whose_step_curve_has_two_regimes():
    # a wide-box plant whose linear step curve has two regimes: its copy steps 6.6-8.3 nm from 115 to
    # 132.5 V and 55.7-62.2 nm from 135 to 150 V (the model's curve, measured at 127.5 and 150 V,
    # interpolates between them), in a fine window of 25.7 nm. Landing steps judged on estimates
    # uncertain by +-18 nm (a forward step near the jump not read yet) were called missing, the lowest
    # amplitude went to 150 V, and the supervisor hunted with single full steps (415 periods commanded
    # for a move of 141): 1.31 x its budget. Judged on what was read, and missing only when surely so,
    # the small steps land it inside the budget
    draw = dict(q31=0.7995389694019192, a1=5.297308944740677e-13, b1=1.4384565320567804e-07,
                a2=2.5368907902688225e-12, b2=1.5446112627409716e-07, N=0.04004924217666595,
                sigma1=64.40737789983723)
    copy = dict(q33=1.0139642247987704, N=0.04210877185562124, mu_c=0.1949727097890862,
                mu_s=0.24371588723635773)
    ctl, r = _run_on_copy(draw, copy, (8.744617967738282e-06, -0.0004006770058002342), 645158065)
    _assert_lands(ctl, r, 20, modes=("linear",))


@pytest.mark.parametrize("draw, copy, target, seed", [
    # the linear copy steps 12 x its model forward (29.5 nm at 150 V, the model's threshold near 150 V)
    # and overshot by 21 nm; the fine voltage reached its bound and ramped back to 0 V, and the plan
    # after the exit read the estimate at the fine filter's last voltage (7 nm off, 50 standard
    # deviations); a backward step then looked missing and a backward run of 76 periods went out on the
    # model's backward step, never seen: 2.2 um off, 1.27 x the budget
    (dict(q31=0.6893787736264947, a1=5.198206422924125e-13, b1=9.160158870597404e-08,
          a2=1.888063819976106e-12, b2=2.3448378689059703e-07, N=0.023803806871051828,
          sigma1=20.894000474095765),
     dict(q33=1.0656890887527242, N=0.02243896258986349, mu_c=0.2015417080255516, mu_s=0.2519271350319395),
     (3.493372541404884e-06, 0.00036738225966393735), 810284350),
    # the copy's linear steps are 41 nm against the observer's 32 nm prediction: each landing step,
    # judged before its readings at the prediction, looked 9 nm short of the fine window's hand-over
    # band, and the supervisor alternated full steps forward and back for 5 ms: 1.13 x the budget
    (dict(q31=0.6835345866834373, a1=3.499881661568164e-13, b1=7.582455360135934e-08,
          a2=9.149433105996669e-13, b2=1.6935620067701926e-07, N=0.03247268302735204,
          sigma1=0.7101534828292186),
     dict(q33=0.9583167668544639, N=0.02567351290253206, mu_c=0.2009443723835184, mu_s=0.251180465479398),
     (-6.122206041960674e-07, 4.299189999893761e-05), 718020704),
    # another geometry: the linear mode was handed to fine on an estimate with its last steps unread and
    # 3.3 nm short once read, beyond the copy's fine window (5.8 nm of stick travel); decided again only
    # after 10 ms at the voltage bound (an exit and a step at 13.5 ms): 1.51 x the budget
    (dict(e=0.0006018398748406832, ri=0.0014991207210389244, q31=0.7705872461597305,
          a1=2.6827798146716655e-14, b1=1.5168936789034607e-08, a2=7.456242865195751e-14,
          b2=4.842624760530605e-08, rs=0.0005719306806111111, m=1.5594514876802926e-06,
          J_C=2.0404156655289124e-13, J_O=1.1291768671744403e-10, R=0.00792970153022328,
          N=0.01791074581770573, sigma1=1.0245716478444666),
     dict(q33=0.9499326619287217, N=0.020876206670499515, mu_c=0.2008957306605127, mu_s=0.25111966332564084),
     (2.2488419502817878e-07, 9.029351081524901e-05), 2093097416),
    # another geometry, an angular fine window of 1.1 urad (steps of 0.7-1.4 urad near the floor): the
    # angular mode was handed to fine on an estimate 0.11 urad off the target, uncertain by 0.74 urad (a
    # landing step not read yet), and 0.83 urad off once read; each fine phase then sat at a bound
    # until sure it was outside the hold band (6.5 and 3.8 ms, twice): 1.09 x the budget
    (dict(e=0.0005364365288554312, ri=0.0008894122548516177, q31=0.7253427854269177,
          a1=1.4357948887191425e-13, b1=1.0223024914020243e-08, a2=4.510083551792892e-13,
          b2=1.1781970522154902e-07, rs=0.000345829308977427, m=3.4476810068848095e-07,
          J_C=1.6493417841513882e-14, J_O=9.379857753917093e-11, R=0.016147046992959845,
          N=0.02175367154203703, sigma1=54.31464860463886),
     dict(q33=1.0541092074561353, N=0.025128371689991623, mu_c=0.20379792052927567,
          mu_s=0.25474740066159457),
     (2.106991778004181e-06, -0.0003949586556203624), 763320246),
    # the wait for the unread landing steps read the linear estimate 9.2 +- 1.4 nm from the window's
    # middle: past the hand-over band (7.5 nm), well inside the fine window's reach (15 nm); the
    # supervisor landed again with single steps of 26-49 nm, each unread to +-15-44 nm, and hunted for
    # 3 ms: 1.54 x the budget. Read, in the fine filter, a target surely inside the reach is handed over
    (dict(q31=0.7001588813556934, a1=4.4889219318262425e-13, b1=1.3140071706047813e-07,
          a2=2.5068867901708917e-12, b2=1.8945922077691215e-07, N=0.018766192065260805,
          sigma1=202.7101292561087),
     dict(q33=1.0199228772226947, N=0.017663533705246388, mu_c=0.20064991466684012,
          mu_s=0.25081239333355015),
     (3.297200007531725e-07, -2.3339409365574033e-05), 639554220),
    # another geometry: a backward landing step at 104.8 V moved the copy 20 nm forward; its band went
    # missing, and with no backward step seen at the full amplitude the missing band's ratio (a
    # twentieth) was carried up to 150 V: a backward run of 10 periods planned for 23 nm went 447 nm,
    # 1.05 x the budget. The full step that way is now the other way's learnt ratio
    (dict(e=0.0005010588312763679, ri=0.0008632606712802759, q31=0.8050956136656551,
          a1=1.330295827537743e-13, b1=1.7707346244070263e-08, a2=5.28452271255047e-13,
          b2=1.443463039134125e-07, rs=0.0003738481306453706, m=4.355392770081909e-07,
          J_C=2.434881017786329e-14, J_O=3.758053366795106e-11, R=0.008912117482557267,
          N=0.04471631796217686, sigma1=5.867322347855075),
     dict(q33=1.039087865861874, N=0.04920018631379699, mu_c=0.19845224333846845,
          mu_s=0.24806530417308556),
     (5.985166510724186e-07, 0.0002081194524742578), 1701872672),
])
def test_landing_decisions_read_the_steps_as_learnt(draw, copy, target, seed):
    # wide-box plants designed on the draw and run on a perturbed copy: each decision of a landing is
    # taken on the estimate at the present voltage, with the steps not read yet at their learnt sizes,
    # and a hand-over to fine waits for them when their spread exceeds its band; within the tolerances inside the settling budget, and no hunt (the periods commanded are the
    # move's own at the copy's full steps, plus a landing of a few single ones)
    ctl, r = _run_on_copy(draw, copy, target, seed)
    _assert_lands(ctl, r, 20)


def test_no_landing_step_on_the_readings_noise():
    # another geometry, an angular copy whose fine gain is 1.8 x its model's (a push-pull residual near
    # cancelling) and whose steps jump from 0.03 urad at 127.5 V to 2 urad at 150 V: each landing step
    # was read, after its wait, to +-0.35 urad against a hand-over band of 0.08 urad, and the next step
    # was chosen on that noise: 25 steps in 4 ms, 1.05 x the budget. The supervisor now waits at 0 V
    # while the readings make such an estimate surer: within the budget, and the angular periods
    # commanded are the move's own plus a landing of a few. (Its linear copy steps 20 times its model,
    # 25.6 nm in 5.3 nm of stick travel: 54 periods for a move of 14, learning that step.)
    draw = dict(e=0.0006741117193626064, ri=0.0011600683418313074, q31=0.6147339516762297,
                a1=2.7710630286120055e-14, b1=2.861205320294517e-08, a2=1.5311946694844046e-13,
                b2=7.416309894817614e-08, rs=0.00031244591442519513, m=2.5425308794064816e-07,
                J_C=9.92832368908125e-15, J_O=4.568651939677854e-11, R=0.013090915369375272,
                N=0.04641838022954697, sigma1=43.388277725240364)
    copy = dict(q33=1.0910052646314643, N=0.056356484744186905, mu_c=0.1775538613872645, mu_s=0.22194232673408062)
    target = (3.3503266616685605e-07, 0.0007229622534393552)
    ctl, r = _run_on_copy(draw, copy, target, 513427056)
    _assert_lands(ctl, r, 20, modes=("angular",))


def test_the_coarse_filter_estimate_is_no_reason_to_wait():
    # another geometry whose angular copy steps 100 times its model (2.1 urad against 0.02 urad) with a
    # fine gain whose sign the coarse filter has wrong: its landings went in and out of fine mode, and
    # waiting at 0 V on the coarse filter's estimates (its gain learnt on ramps, of the wrong sign) for
    # readings made it 1.42 x the budget. The wait for an estimate that cannot tell the reach is taken
    # on the fine filter's estimates only, read at 0 V: within the budget, as without it
    draw = dict(e=0.000360366211968805, ri=0.0014378282128073283, q31=0.815895659618147,
                a1=2.2963920222592835e-13, b1=5.403975361553866e-08, a2=3.2332991544878155e-13,
                b2=6.340050041044354e-08, rs=0.0003319415337054669, m=3.0487827220200586e-07,
                J_C=1.3437227139625214e-14, J_O=3.869401436865194e-11, R=0.010931814502774882,
                N=0.039411449863893576, sigma1=122.00366153359154)
    copy = dict(q33=1.048454487924579, N=0.029533348356873854, mu_c=0.19988424423755155, mu_s=0.24985530529693942)
    _, r = _run_on_copy(draw, copy, (5.08413509147304e-06, -0.0002294531781804639), 1445838953)
    assert_reaches(r, max_settling_time="budget")


# an angular model whose threshold (146 V) sits just under the full amplitude, and its copy
_NEAR_FULL = (dict(e=0.00044328591828615525, ri=0.0010994268970652668, q31=0.5252975880436125,
                    a1=2.0156507418950222e-13, b1=3.9815255708358415e-08, a2=4.93704171785339e-13,
                    b2=5.4471821641588804e-08, rs=0.00037059316488874936, m=4.2426177136393907e-07,
                    J_C=2.330712483674996e-14, J_O=1.3610521448188107e-10, R=0.017538897851293526,
                    N=0.036393185737121324, sigma1=3.4736919556496724),
               dict(q33=1.0219368046057589, N=0.02741757070899133, mu_c=0.2215524691354258, mu_s=0.27694058641928226),
               (-3.989842599285125e-06, -0.0003106697370599587), 960021044)


@pytest.mark.parametrize("draw, copy, target, seed", [
    # another geometry whose angular model's threshold (146 V) sits just under the full amplitude: its
    # full step is 0.032 urad, the analytic one 1.44 urad, and its copy (threshold 119 V) steps 1.75 urad.
    # With kappa's prior at the model's step +- a few percent, the first chunk's 28 urad surprise went to
    # the position, the fine gain (of the wrong sign) and kappa (negative); the observer later lost the
    # angle by 5 urad and the landing hunted: 1.46 x the budget
    _NEAR_FULL,
    # another, threshold 148 V (full step 0.033 urad, analytic 1.70 urad; the copy's threshold 104 V, its
    # full step 2.49 urad): its angular fine phases entered and left at a voltage bound a dozen times on
    # a fine gain learnt at a fraction of the copy's: 1.62 x the budget
    (dict(e=0.0006150612884563783, ri=0.001444863099999806, q31=0.9071412152058931,
          a1=1.0400603504687325e-13, b1=2.5716554216961456e-08, a2=3.863636982963804e-13,
          b2=5.858565474985725e-08, rs=0.0003413895351217737, m=3.3165939055899654e-07,
          J_C=1.546153821275874e-14, J_O=3.83404510238985e-11, R=0.010408274048944828,
          N=0.03960643326628068, sigma1=0.8322511134244523),
     dict(q33=1.079458102070928, N=0.0324759305516146, mu_c=0.18495602649297116, mu_s=0.23119503311621395),
     (-2.5870294117224683e-07, 0.00010846766024765224), 1531356155),
])
def test_a_model_near_its_threshold_learns_the_full_step_as_kappa(draw, copy, target, seed):
    # kappa's prior covers the analytic step: the first chunk's surprise is learnt as kappa (the
    # observer's full step within 5 % of the copy's, measured by reachability from rest: the long runs'
    # readings fix it to about a percent, and each run's first step from rest differs) rather than spread
    # over the position and the fine gain; within the tolerances inside the settling budget, with no hunt
    ctl, r = _run_on_copy(draw, copy, target, seed)
    assert_reaches(r, max_settling_time="budget")
    full = reachability(r.params, "angular", u_range=ctl.u_range, drive=ctl.drives["angular"]).full_step
    assert r.kappa["angular"] * ctl.amplitude == pytest.approx(full, rel=0.05)
    assert r.steps_commanded["angular"] <= math.ceil(abs(target[1]) / full) + 20


def test_kappas_prior_covers_the_analytic_step():
    # the dynamic set: its full steps are the analytic ones, to a few tenths of a percent above: kappa's
    # prior keeps its 2 % (the observers of before, to the bit)
    ctl = PositioningController(P)
    assert ctl.kappa_uncertainty == {"linear": KAPPA_UNCERTAINTY, "angular": KAPPA_UNCERTAINTY}
    # a model whose angular threshold sits at 146 V steps 0.032 urad at 150 V, the analytic step 1.44
    # urad: its prior is 44 times kappa, and a copy whose threshold the box puts at 119 V (1.75 urad)
    # is within about one standard deviation of it; the linear mode, far above its threshold, keeps 2 %
    draw, copy, _, _ = _NEAR_FULL
    ctl = PositioningController(dataclasses.replace(P, **draw))
    sd = ctl.kappa_uncertainty["angular"]
    assert sd == pytest.approx(analytic_step_gain(ctl.params, "angular") / ctl.kappa["angular"] - 1.0, rel=1e-3)
    assert ctl.kappa_uncertainty["linear"] == KAPPA_UNCERTAINTY
    full = reachability(dataclasses.replace(ctl.params, **copy), "angular", u_range=ctl.u_range,
                        drive=ctl.drives["angular"]).full_step
    assert abs(full / ctl.amplitude - ctl.kappa["angular"]) <= 1.5 * sd * ctl.kappa["angular"]


@pytest.mark.parametrize("draw, copy, target, seed", [
    # a linear model whose threshold (136 V) sits near the full amplitude (3.5 nm at 150 V) and a copy
    # whose skids outlast the period: it steps 38 nm at the full amplitude, 3 nm at 140 V, and the first
    # step of a chunk that reverses the last one makes another step (25 nm forward after a backward step
    # at 150 V, 47 nm backward after a forward one at 140 V), in a fine window of 7.1 nm. Taken as their
    # bands' steps, the reversals made a band go missing; the lowest amplitude went to 149.3 V, and the
    # supervisor hunted with single full steps (249 periods for a move of 142): 1.24 x the budget
    (dict(e=0.00041440789492731627, ri=0.0011341138568134385, q31=0.6126110374077385,
          a1=2.7540449164704954e-13, b1=4.3465530486560424e-08, a2=5.276939246512255e-13,
          b2=4.7462842748554166e-08, rs=0.0003495723089567227, m=3.5608424198118854e-07,
          J_C=1.7405511579531832e-14, J_O=3.385260560978511e-11, R=0.00939825882511017,
          N=0.050026603263068986, sigma1=5.86432197242181),
     dict(q33=0.9887192462369423, N=0.05618658682130557, mu_c=0.16975519817017132, mu_s=0.21219399771271413),
     (-5.39898378952199e-06, 0.00015505749038740918), 1001506769),
    # a linear copy whose step curve has regimes: 43 nm at 116-127 V, 13.5 nm at 150 V, in a fine window
    # of 17 nm; with the floor at 127 V, the smallest step was taken as the floor's, a step back was
    # planned at the floor (43 nm where 13 were asked) and the supervisor cycled to t_max. The smaller
    # step of the floor's and the full one's lands it. (Learnt as their bands', its reversals made a
    # landing of 48 single periods: 492 for a move of 444.)
    (dict(q31=0.8294982907489736, a1=3.09165190097177e-13, b1=7.241114892607787e-08,
          a2=1.3887436980330791e-12, b2=1.9419437592718694e-07, N=0.051211618678011245,
          sigma1=34.12582185550884),
     dict(q33=0.9255335750052418, N=0.057971577912400755, mu_c=0.22688423193693735, mu_s=0.2836052899211717),
     (5.966951180364512e-06, -0.0003685509077179627), 4),
])
def test_lands_on_a_copy_whose_steps_depend_on_the_last_direction(draw, copy, target, seed):
    # within the tolerances inside the settling budget, with no hunt (the linear periods commanded are
    # the move's own at the copy's full step, plus a landing of a few dozen single ones at most)
    ctl, r = _run_on_copy(draw, copy, target, seed)
    _assert_lands(ctl, r, 40, modes=("linear",))


def test_lands_on_a_copy_whose_single_steps_vary_by_the_fine_window():
    # an angular copy whose skids outlast the period (a dwell at 0 V after each chunk): its landing steps
    # are learnt at 1.2-4.1 urad in a fine window of 2.5 urad (+-1.26 urad), 3.5 urad in a run, and a
    # single step's size depends on what came before it. Each single step costs 0.35 ms (the period and
    # the dwell). Stepping back whenever a floor step overshot past half the reach, the landing drew 26
    # periods beyond the move's own, and settled at 1.0007 x the budget; a step read before the next
    # plan lands anywhere surely inside the reach (the hand-over of a read estimate)
    draw = dict(q31=0.8685530277297668, a1=3.7028085048711426e-13, b1=1.2811488829279436e-08,
                a2=1.0352215906138156e-12, b2=3.565364654226521e-08, N=0.03307981330202724,
                sigma1=141.25114775025955)
    copy = dict(q33=1.034739342853471, N=0.040206904128116436, mu_c=0.23729779564866718,
                mu_s=0.29662224456083397)
    target = (-1.6280977956991667e-06, 0.000784753255350708)
    ctl, r = _run_on_copy(draw, copy, target, 1771628005)
    assert ctl.dwell["angular"] > 0.0
    _assert_lands(ctl, r, 20, modes=("angular",))
