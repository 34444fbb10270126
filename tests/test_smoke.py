"""Fast end-to-end checks that the package imports and a default run behaves."""

from stickskid_ctrl import Parameters, Sawtooth, simulate


def test_paper_run_steps_forward():
    d = Sawtooth()
    r = simulate(Parameters.paper(), d, "linear", 2 * d.period)
    assert r.success, r.message
    # MODEL.md §10: the step is about rs times the swing of phi, 37.5 nm here
    assert 10e-9 < r.period_displacement.min() < 60e-9
