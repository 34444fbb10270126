"""Step-map files: round trip, the noise of a synthetic measurement, and bad files refused by file, line and rule."""

import json
from pathlib import Path

import numpy as np
import pytest

from stickskid_ctrl import Parameters, RecordFormatError, StepData, read_step_data, step_map

P = Parameters.dynamic()


@pytest.fixture(scope="module")
def small_map():
    return step_map(P, "linear", [0.0, 10.0, 20.0, 40.0, 80.0], frequencies=(1000.0, 9800.0), workers=1,
                    progress=False)


@pytest.fixture
def written(tmp_path, small_map):
    path = tmp_path / "steps.csv"
    StepData.from_map(small_map, noise=0.02, seed=3).write(path, truth=P)
    return path


def test_round_trip(written, small_map):
    back = read_step_data(written)
    ref = StepData.from_map(small_map, noise=0.02, seed=3)
    assert back.mode == "linear" and back.truth == P and back.skip == small_map.skip
    # 8 significant digits in nm
    assert np.allclose(back.step, ref.step, rtol=1e-7, atol=1e-17)
    assert np.allclose(back.stderr, ref.stderr, rtol=1e-7, atol=1e-17)
    assert np.array_equal(back.steps_reliably, small_map.reliable.ravel())
    assert [t["amplitude"] for t in back.thresholds] == [t["amplitude"] for t in small_map.threshold_rows()]
    assert len(back.curve_keys()) == 4


def test_noise_is_the_asked_fraction_of_each_step(small_map):
    # each period's step gets 2 % Gaussian noise: the standard error of a mean of n = 5 periods is
    # 0.02 |step| / sqrt(5) on average times c4(5) = 0.94 (the sample std's bias); 16 rows: within 25 %
    d = StepData.from_map(small_map, noise=0.02, seed=0)
    on = d.steps_reliably
    ratio = d.stderr[on] / (0.02 * np.abs(d.step[on]) / np.sqrt(d.periods[on]))
    assert 0.94 * 0.75 < ratio.mean() < 0.94 * 1.25
    clean = StepData.from_map(small_map)
    # without noise the steady steps repeat: what is left is their settling from rest, < 0.1 %
    assert np.all(clean.stderr[on] < 1e-3 * np.abs(clean.step[on]))


def _edit_csv(path, line, column, value):
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    fields = lines[line - 1].split(",")
    fields[header.index(column)] = value
    lines[line - 1] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")


def _edit_json(path, **changes):
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta.update(changes)
    side.write_text(json.dumps(meta))


@pytest.mark.parametrize("edit, where, rule", [
    (lambda p: _edit_csv(p, 4, "step", "nan"), "steps.csv:4: column `step`", "every value is a finite number"),
    (lambda p: _edit_csv(p, 5, "amplitude", "5"), "steps.csv:5: column `amplitude`", "amplitudes increase"),
    (lambda p: _edit_csv(p, 3, "direction", "2"), "steps.csv:3: column `direction`", "+1 or -1"),
    (lambda p: _edit_json(p, rows=3), "steps.csv:21", "as many data lines as the sidecar's 'rows' (3)"),
    (lambda p: _edit_json(p, mode="angular"), "steps.json: column `step`", "unit of `step` in angular mode"),
    (lambda p: _edit_json(p, thresholds=[{"frequency": 5000.0, "load": 0.02, "direction": 1, "amplitude": 12.0}]),
     "steps.json: column `thresholds[0]`", "each threshold is of a curve in the table"),
    (lambda p: _edit_json(p, thresholds=[{"frequency": 1000.0, "load": 0.02, "direction": 1, "amplitude": 30.0,
                                          "resolution": 0.25}]),
     "steps.csv:4: column `amplitude`", "no row steps below its curve's threshold"),
    (lambda p: _edit_csv(p, 4, "step", "-5"), "steps.csv:4: column `step`", "moves in its direction"),
    (lambda p: p.with_suffix(".json").unlink(), "steps.json", "has a JSON sidecar"),
])
def test_bad_files_are_refused_naming_file_line_and_rule(written, edit, where, rule):
    edit(written)
    with pytest.raises(RecordFormatError) as info:
        read_step_data(written)
    assert where in str(info.value) and rule in str(info.value)


def test_a_curve_with_no_step_at_all_is_refused(written):
    # rows 2..6 are the 1000 Hz forward curve; mark them all as not stepping
    for line in range(2, 7):
        _edit_csv(written, line, "reliable", "0")
    with pytest.raises(RecordFormatError, match=r"steps.csv:2:.*1000 Hz, 0.02 N, direction \+1 \(lines 2..6\) "
                                                r"never steps; rule: every curve has at least one row that steps"):
        read_step_data(written)


def test_the_hidden_plants_dataset_is_what_its_script_writes(tmp_path, identification_script):
    # identification/make_step_maps.py rewrites the committed files: the table and sidecar byte for byte, the
    # skid record to 1e-3 pm (its last digit, 1e-5 pm, is the record solver's rounding at rtol 1e-10: 1e-15 of
    # its 40 nm; 1e-3 pm is 300 times under the record's 0.3 pm of noise)
    here = Path(__file__).resolve().parents[2] / "identification"
    identification_script("make_step_maps").main(tmp_path, names=["steps_hidden"])
    for name in ("steps_hidden.csv", "steps_hidden.json"):
        assert (tmp_path / name).read_bytes() == (here / "step_maps" / name).read_bytes(), name
    new, old = (np.loadtxt(d / "steps_hidden_skids.csv", delimiter=",", skiprows=1)
                for d in (tmp_path, here / "step_maps"))
    assert new.shape == old.shape and np.array_equal(new[:, 0], old[:, 0])
    assert np.max(np.abs(new[:, 1] - old[:, 1])) < 1e-3
