"""Step maps: thresholds against an independent bisection and the mu_s N / q33 scaling, steps against rs phi."""

import dataclasses

import numpy as np
import pytest

from stickskid_ctrl import Parameters, Sawtooth, analytic_step_gain, reachability, simulate
from stickskid_ctrl.analysis.step_map import StepMap, step_map

P = Parameters.dynamic()


@pytest.fixture(scope="module")
def dyn_map():
    return step_map(P, "linear", np.linspace(0.0, 150.0, 16), frequencies=(2000.0, 9800.0), workers=1,
                    progress=False, resolution=0.1)


def test_threshold_matches_reachability_bisection(dyn_map):
    # reach.py bisects its own way (4 periods, both directions at once, so the larger of the two
    # directions' thresholds) to 0.05 V: the two agree to the sum of the two resolutions
    ref = reachability(P, "linear", resolution=0.05).threshold
    assert abs(np.max(dyn_map.threshold[1]) - ref) <= 0.1 + 0.05


def test_threshold_bracket_is_a_bracket(dyn_map):
    # a plain simulate of six periods from rest: at the bracket's foot some period after the first
    # does not skid, at its top every one does (the dynamic set's steps are even wherever it skids)
    for k, direction in enumerate(dyn_map.direction):
        lo, hi = dyn_map.threshold_bracket[1, 0, k]
        assert hi - lo <= dyn_map.resolution
        for A, all_skid in ((lo, False), (hi, True)):
            d = Sawtooth(amplitude=A, direction=int(direction))
            r = simulate(P, d, "linear", 6 * d.period)
            skids = np.histogram(r.switch_t[r.switch_kind == 1], bins=np.arange(7) * d.period)[0]
            assert bool(np.all(skids[1:] >= 1)) == all_skid


def test_steps_far_above_threshold_are_rs_times_the_phi_swing(dyn_map):
    # docs/model.md §10: the step is rs q33 d33 A / ri; the layer's dynamics change it by < 0.5 % here
    A = dyn_map.amplitude
    far = A > 3 * np.nanmax(dyn_map.threshold)
    expected = analytic_step_gain(P, "linear") * A[far]
    for i, k in np.ndindex(2, 2):
        steps = dyn_map.mean[i, 0, k, far] * dyn_map.direction[k]
        assert np.all(np.abs(steps / expected - 1) < 5e-3)
    assert np.all(dyn_map.reliable[..., far])
    assert not np.any(dyn_map.reliable[..., A < 10.0])


def test_backward_mirrors_forward(dyn_map):
    # the reverse sawtooth is the forward one mirrored in time and voltage, but for where the first
    # period from rest starts (forward: the slow ramp, reverse: the abrupt rise); the dynamic set's
    # tuned layer leaves almost no ringing, so steady steps mirror to 0.1 %, and thresholds (set by the
    # first period from rest and the ringing left by the previous skid) to 0.3 V
    ok = dyn_map.reliable[:, 0, 0]
    assert np.allclose(dyn_map.mean[:, 0, 1][ok], -dyn_map.mean[:, 0, 0][ok], rtol=1e-3)
    assert np.allclose(dyn_map.threshold[..., 0], dyn_map.threshold[..., 1], atol=0.3)


@pytest.mark.parametrize("seed", [0, 1])
def test_threshold_scales_as_mu_s_N_over_q33(seed):
    # in stick the friction demand is T = m rs phi'' with phi proportional to q33 U, and the skid starts
    # when it reaches mu_s N: the threshold moves as mu_s N / q33 (within the bisection's resolution)
    rng = np.random.default_rng(seed)
    f = dict(N=P.N * rng.uniform(0.7, 1.3), mu_s=P.mu_s * rng.uniform(0.8, 1.2), q33=P.q33 * rng.uniform(0.9, 1.1))
    f["mu_c"] = 0.8 * f["mu_s"]
    plant = dataclasses.replace(P, **f)
    base = step_map(P, "linear", [5.0, 10.0, 20.0], directions=(1,), workers=1, progress=False, resolution=0.05)
    m = step_map(plant, "linear", [5.0, 10.0, 20.0], directions=(1,), workers=1, progress=False, resolution=0.05)
    scale = (f["mu_s"] * f["N"] / f["q33"]) / (P.mu_s * P.N / P.q33)
    assert abs(m.threshold[0, 0, 0] - scale * base.threshold[0, 0, 0]) <= 0.05 * (1 + scale) + 1e-9


def test_loads_move_the_threshold_and_a_load_too_heavy_has_none():
    m = step_map(P, "linear", [20.0, 60.0], loads=(0.01, 0.02, 1.0), directions=(1,), workers=1, progress=False)
    assert m.threshold.shape == (1, 3, 1)
    th = m.threshold[0, :, 0]
    assert th[0] < th[1] and np.isnan(th[2])        # 1 N: mu_s N is 50x the dynamic set's; nothing steps at 60 V
    assert abs(th[0] / th[1] - 0.5) < 0.25 / th[1]  # proportional to the load, to the resolution
    assert "below the skid threshold" in m.reason[0, 2, 0, 0]


def test_table_csv_and_pandas(tmp_path, dyn_map):
    t = dyn_map.table()
    n = dyn_map.mean.size
    assert all(len(v) == n for v in t.values())
    assert np.allclose(t["stderr"], t["std"] / np.sqrt(dyn_map.periods - dyn_map.skip))
    dyn_map.to_csv(tmp_path / "map.csv")
    lines = (tmp_path / "map.csv").read_text().splitlines()
    assert lines[0].split(",")[:6] == ["amplitude", "frequency", "load", "direction", "step", "stderr"]
    assert len(lines) == n + 1
    pd = pytest.importorskip("pandas")
    df = dyn_map.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == n and df["reliable"].dtype == bool


def test_plot(dyn_map):
    import matplotlib

    matplotlib.use("Agg")
    fig = dyn_map.plot(over=dyn_map)
    assert fig.axes[0].get_xlabel() == "amplitude (V)"


@pytest.mark.parametrize("kwargs, match", [
    (dict(amplitudes=[10.0, 5.0]), "`amplitudes`.*increasing"),
    (dict(amplitudes=[-1.0, 5.0]), "`amplitudes`.*non-negative"),
    (dict(amplitudes=[5.0], directions=(2,)), "`directions`"),
    (dict(amplitudes=[5.0], frequencies=(0.0,)), "`frequencies`.*positive"),
    (dict(amplitudes=[5.0], periods=2), "`periods`"),
    (dict(amplitudes=[5.0], frequencies=(1e6,)), "`fall_time` \\+ `lull`"),
])
def test_bad_arguments_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        step_map(P, "linear", workers=1, progress=False, **kwargs)


def test_result_is_frozen(dyn_map):
    assert isinstance(dyn_map, StepMap)
    with pytest.raises(dataclasses.FrozenInstanceError):
        dyn_map.mode = "angular"


def test_cli_map_writes_the_table_and_the_figure(tmp_path, capsys):
    from stickskid_ctrl.cli import main

    code = main(["map", "--mode", "linear", "--amplitude", "0:40:3", "--frequency", "1000,9800", "--load", "0.02",
                 "--workers", "1", "--out", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert out.count("threshold 12.") == 4      # 2 frequencies x 2 directions, all near the 12.3 V of reach
    assert (tmp_path / "step_map_linear.png").stat().st_size > 10_000
    rows = (tmp_path / "step_map_linear.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 2 * 2


def test_cli_map_bad_grid_is_one_line(capsys):
    from stickskid_ctrl.cli import main

    assert main(["map", "--amplitude", "0:x:3"]) == 2
    assert "--amplitude expects START:STOP:COUNT" in capsys.readouterr().err
