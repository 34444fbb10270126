"""Fast end-to-end checks that the package imports and a default run behaves."""

from stickskid_ctrl import Parameters, Sawtooth, simulate


def test_paper_run_steps_forward():
    d = Sawtooth()
    r = simulate(Parameters.paper(), d, "linear", 2 * d.period)
    assert r.success, r.message
    # docs/model.md §10: the step is about rs times the swing of phi, 37.5 nm here
    assert 10e-9 < r.period_displacement.min() < 60e-9


def test_old_module_paths_still_import_and_warn_where_they_went():
    import importlib
    import sys

    import pytest

    import stickskid_ctrl.analysis.linear as new

    sys.modules.pop("stickskid_ctrl.linear", None)
    with pytest.warns(DeprecationWarning, match="stickskid_ctrl.analysis.linear"):
        old = importlib.import_module("stickskid_ctrl.linear")
    assert old is new
    with pytest.warns(DeprecationWarning, match="positioning.closed_loop"):
        from stickskid_ctrl.closed_loop import run_closed_loop  # noqa: F401
