"""The plant's command line: demo and simulate, and one-line errors."""

import csv

import numpy as np
import pytest

from stickskid_ctrl.cli import main


def test_demo_writes_both_figures_and_prints_steps(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "fig14_linear.png").stat().st_size > 10_000
    assert (tmp_path / "fig14_angular.png").stat().st_size > 10_000
    assert "linear: steps [" in out and "angular: steps [" in out


def test_simulate_writes_csv_consistent_with_the_steps(tmp_path, capsys):
    code = main(["simulate", "--mode", "linear", "--periods", "3", "--params", "dynamic",
                 "--direction", "-1", "--amplitude", "100", "--out", str(tmp_path)])
    assert code == 0
    path = tmp_path / "trajectory_linear.csv"
    with open(path) as f:
        header = next(csv.reader(f))
    assert header[0] == "t [s]" and header[7] == "x [m]"
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    t, U, x = data[:, 0], data[:, 1], data[:, 7]
    assert np.all(np.diff(t) > 0) and 0 <= U.min() and U.max() <= 100 + 1e-9
    # reverse drive at 100 V: three steps back, each about 2/3 of the 37.6 nm of 150 V
    assert -3 * 37.6e-9 < x[-1] < -3 * 0.5 * 37.6e-9
    assert (tmp_path / "trajectory_linear.png").exists()


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["simulate", "--set", "Nload=1"], "unknown parameter 'Nload'"),
        (["simulate", "--set", "N=abc"], "not a number"),
        (["simulate", "--set", "N=-1"], "`N` = -1.0"),
        (["simulate", "--mode", "sideways"], "--mode"),
        (["simulate", "--direction", "2"], "--direction"),
        (["simulate", "--frequency", "0"], "`frequency`"),
        (["simulate", "--periods", "0"], "--periods"),
    ],
)
def test_bad_input_is_one_line_on_stderr(argv, fragment, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and "Traceback" not in err
