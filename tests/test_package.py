"""Fast end-to-end checks that the package imports, a default run behaves and its encodings agree."""

import ast
import dataclasses
import importlib
import math
import sys
from pathlib import Path

import numpy as np
import pytest

import stickskid_ctrl
import stickskid_ctrl.analysis.linear as new_linear
from stickskid_ctrl import SKID, STICK, Parameters, Phase, PlantState, Sawtooth, SwitchKind, simulate
from stickskid_ctrl.positioning.stick_model import fine_model
from stickskid_ctrl.sim.simulate import SWITCH_KINDS


def test_paper_run_steps_forward():
    d = Sawtooth()
    r = simulate(Parameters.paper(), d, "linear", 2 * d.period)
    assert r.success, r.message
    # docs/model.md §10: the step is about rs times the swing of phi, 37.5 nm here
    assert 10e-9 < r.period_displacement.min() < 60e-9


def test_old_module_paths_still_import_and_warn_where_they_went():
    sys.modules.pop("stickskid_ctrl.linear", None)
    with pytest.warns(DeprecationWarning, match="stickskid_ctrl.analysis.linear"):
        old = importlib.import_module("stickskid_ctrl.linear")
    assert old is new_linear
    with pytest.warns(DeprecationWarning, match="positioning.closed_loop"):
        from stickskid_ctrl.closed_loop import run_closed_loop  # noqa: F401
    # names that moved out of a module: found where they were, with a warning saying where they went
    with pytest.warns(DeprecationWarning, match="has moved to `stickskid_ctrl.analysis.limits`"):
        from stickskid_ctrl.analysis.linear import stick_limit_slope
    assert stick_limit_slope is stickskid_ctrl.stick_limit_slope
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        new_linear.nothing  # noqa: B018


@pytest.mark.parametrize("mode", ["linear", "angular"])
def test_switch_kinds_lead_to_the_phase_they_name(mode):
    # every event of a Fig. 14 run is a SwitchKind, and the phase sampled between
    # it and the next event is the one its name says (a reversal keeps skidding)
    d = Sawtooth()
    r = simulate(Parameters.paper(), d, mode, 3 * d.period, sample_time=d.fall_time / 64)
    assert r.success and r.switch_t.size >= 6
    assert set(np.unique(r.switch_kind)) <= set(SwitchKind) == set(SWITCH_KINDS)
    after = {SwitchKind.STICK_TO_SKID: SKID, SwitchKind.SKID_TO_STICK: STICK, SwitchKind.REVERSAL: SKID}
    bounds = np.append(r.switch_t, r.t[-1] + 1.0)
    for kind, t0, t1 in zip(r.switch_kind, bounds[:-1], bounds[1:]):
        inside = (r.t > t0) & (r.t < t1)
        assert np.all(r.phase[inside] == after[SwitchKind(kind)])
    assert r.final_state.phase is Phase(r.phase[-1])


def test_plant_states_are_values():
    d = Sawtooth()
    r = simulate(Parameters.dynamic(), d, "linear", 0.5 * d.period)
    s = r.final_state
    with pytest.raises(ValueError, match="read-only"):
        s.y[0] = 1.0
    y = np.zeros(5)
    rest = PlantState(0.0, y, STICK, 0.0, math.nan, 0.0, "linear")
    y[0] = 1.0  # the caller's array is not the state's
    assert rest.y[0] == 0.0 and not rest.y.flags.writeable
    assert s == s and s != dataclasses.replace(s)  # identity: no array comparison, no exception
    assert simulate(Parameters.dynamic(), d, "linear", d.period, initial=s).success  # still continues


def test_fine_models_are_values():
    m = fine_model(Parameters.dynamic(), "linear", 20e-6)
    for a in (m.Phi, m.Gamma0, m.Gamma1, m.c):
        assert not a.flags.writeable
    with pytest.raises(ValueError, match="read-only"):
        m.Phi[0, 0] = 0.0
    assert m == m and m != dataclasses.replace(m)


# ------------------------------------------------------------------ the package's shape
PACKAGE = Path(stickskid_ctrl.__file__).parent
SOURCES = {str(p.relative_to(PACKAGE)): p.read_text() for p in sorted(PACKAGE.rglob("*.py"))}
OPTIONAL = {"dask", "distributed", "pandas", "matplotlib"}  # imported where used, so the package runs without them
MAX_MODULE, MAX_FUNCTION = 500, 80  # lines


def _functions(tree):
    return [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]


def _code_lines(fn):
    """Lines of a function from its first statement after the docstring to its end."""
    body = fn.body
    if len(body) > 1 and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        body = body[1:]
    return fn.end_lineno - body[0].lineno + 1


def long_modules(sources):
    return [f"{name} ({n} lines)" for name, text in sources.items() if (n := len(text.splitlines())) > MAX_MODULE]


def long_functions(sources):
    """Functions whose code (the docstring aside: numpydoc documents every parameter) is over 80 lines
    without a comment on the signature saying why it is one piece."""
    long = []
    for name, text in sources.items():
        lines = text.splitlines()
        for fn in _functions(ast.parse(text)):
            signature = "\n".join(lines[fn.lineno - 1: fn.body[0].lineno - 1])
            if _code_lines(fn) > MAX_FUNCTION and "one piece" not in signature:
                long.append(f"{name}:{fn.lineno} {fn.name} ({_code_lines(fn)} lines)")
    return long


def imports_in_functions(sources):
    """Imports inside functions of anything but an optional dependency."""
    inside = []
    for name, text in sources.items():
        for fn in _functions(ast.parse(text)):
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    modules = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    modules = ["." * node.level + (node.module or "")]
                else:
                    continue
                if any(m.split(".")[0] not in OPTIONAL for m in modules):
                    inside.append(f"{name}:{node.lineno} in {fn.name}: {', '.join(modules)}")
    return inside


def test_no_module_is_over_500_lines():
    assert not long_modules(SOURCES), f"split these modules: {long_modules(SOURCES)}"


def test_long_functions_say_why_they_are_one_piece():
    assert not long_functions(SOURCES), "split these or say why each is one piece:\n" + "\n".join(long_functions(SOURCES))


def test_imports_inside_functions_are_of_optional_dependencies_only():
    inside = imports_in_functions(SOURCES)
    assert not inside, "import these at the top of the module:\n" + "\n".join(inside)


def test_the_shape_scans_find_what_breaks_the_rules():
    body = "    x = 1\n" * 80
    src = {
        "long.py": f"def f():\n    \'\'\'Doc.\'\'\'\n{body}    return x\n" + "y = 2\n" * 420,
        "ok.py": f"def g():  # one piece: a loop and its branches\n{body}    return x\n"
                 f"def h():\n    \'\'\'Doc.\'\'\'\n{body}\n",
        "imports.py": "def p():\n    import matplotlib.pyplot as plt\n    from dask import delayed\n"
                      "    return plt, delayed\ndef q():\n    from ..sim import simulate\n    import os\n",
    }
    assert long_modules(src) == ["long.py (503 lines)"]
    assert long_functions(src) == ["long.py:1 f (81 lines)"]  # g says why; h is 80 lines of code
    assert imports_in_functions(src) == ["imports.py:6 in q: ..sim", "imports.py:7 in q: os"]
