"""Skid records: what they see of the sliding contact, their file beside a step map, bad files refused."""

import dataclasses
import json

import numpy as np
import pytest

from stickskid_ctrl import Parameters, RecordFormatError, Sawtooth, SkidRecord, StepData, read_step_data, step_map
from stickskid_ctrl.ident.skid_record import rate_needed

P = Parameters.dynamic()
DRIVE = Sawtooth(amplitude=40.0, frequency=9800.0)


@pytest.fixture(scope="module")
def record():
    return SkidRecord.simulate(P, "linear", DRIVE, periods=2, sample_rate=2e7, noise_std=3e-13, seed=1)


@pytest.fixture(scope="module")
def small_map():
    return step_map(P, "linear", [0.0, 10.0, 20.0, 40.0], workers=1, progress=False)


@pytest.fixture
def written(tmp_path, small_map, record):
    path = tmp_path / "steps.csv"
    dataclasses.replace(StepData.from_map(small_map, noise=0.02, seed=3), skid_record=record).write(path)
    return path


def test_the_record_sees_the_sliding_friction_through_the_layer(record):
    # in a skid C stays put (docs/model.md §4) and the sliding torque rs T bends the layer: the
    # transversal effect moves C by q31 e s13 rs T / (2 ri S) (§3, §6), and T = mu_c N while sliding fast;
    # so the record's change with mu_c peaks at about that per unit ln(mu_c) (within a factor 2: the
    # layer's dynamics filter it, and T starts from mu_s N)
    bound = abs(P.q31 * P.e * P.s13) * P.rs * P.mu_c * P.N / (2 * P.ri * P.S)
    hi = record.predict(dataclasses.replace(P, mu_c=P.mu_c * 1.05))
    lo = record.predict(dataclasses.replace(P, mu_c=P.mu_c / 1.05))
    sens = np.abs(hi - lo) / (2 * np.log(1.05))
    assert 0.5 * bound < sens.max() < 2 * bound
    # and nothing of it outside the skids: within the stick the positions agree to the solver (1e-16 m)
    t_skid = DRIVE.ramp_time + np.array([0.0, DRIVE.period])
    far = np.min(np.abs(record.t[:, None] - t_skid[None, :]), axis=1) > 10e-6
    assert not far.any() or sens[far].max() < 1e-3 * bound


def test_rate_needed_follows_the_white_noise_information():
    # the information grows as fs / noise^2: ten times the noise needs a hundred times the rate
    a = rate_needed(P, "linear", DRIVE, noise_std=1e-12, periods=2)
    b = rate_needed(P, "linear", DRIVE, noise_std=1e-11, periods=2)
    assert 20 / DRIVE.fall_time < a < b and b == pytest.approx(100 * a, rel=1e-9)


def test_round_trip(written, record):
    back = read_step_data(written).skid_record
    assert back is not None and back.source.endswith("steps_skids.csv")
    assert back.drive == dataclasses.replace(DRIVE, t0=0.0) and back.load == P.N and back.periods == 2
    # 10 significant digits: t to 1e-16 s, positions to 1e-19 m
    assert np.allclose(back.t, record.t, rtol=1e-9, atol=0) and np.allclose(back.position, record.position,
                                                                            rtol=1e-9, atol=1e-21)
    assert back.noise_std == pytest.approx(3e-13, rel=1e-12)


def _edit_line(path, line, column, value):
    lines = path.read_text().splitlines()
    fields = lines[line - 1].split(",")
    fields[lines[0].split(",").index(column)] = value
    lines[line - 1] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")


def _edit_block(path, **changes):
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta["skid_record"].update(changes)
    side.write_text(json.dumps(meta))


def _skids(path):
    return path.with_name("steps_skids.csv")


def _t(path, line):
    """The time (us) on a line of the record (0.4 of a sample interval is 0.02 us at 20 MHz)."""
    return float(_skids(path).read_text().splitlines()[line - 1].split(",")[0])


def _drop_slopes(path):
    # keep only the samples before the first abrupt slope: the record holds no skid
    lines = _skids(path).read_text().splitlines()
    keep = [lines[0]] + [s for s in lines[1:] if float(s.split(",")[0]) < DRIVE.ramp_time * 1e6 + 0.5]
    _skids(path).write_text("\n".join(keep) + "\n")
    _edit_block(path, samples=len(keep) - 1)


@pytest.mark.parametrize("edit, where, rule", [
    (lambda p: _edit_line(_skids(p), 7, "x", "nan"), "steps_skids.csv:7: column `x`",
     "every value is a finite number"),
    (lambda p: _edit_line(_skids(p), 9, "t", "0"), "steps_skids.csv:9: column `t`", "strictly increasing"),
    (lambda p: _edit_line(_skids(p), 9, "t", repr(_t(p, 9) + 0.02)), "steps_skids.csv:9: column `t`",
     "on the sample grid"),
    (_drop_slopes, "steps_skids.csv:2: column `t`", "spans at least one abrupt slope"),
    (lambda p: _edit_block(p, amplitude=30.0), "steps.json: column `skid_record`",
     "is a row of the table that steps"),
    (lambda p: _edit_block(p, samples=5), "steps_skids.csv", "'skid_record.samples' (5)"),
    (lambda p: _edit_block(p, noise_std=0), "steps.json: column `skid_record.noise_std`", "positive"),
    (lambda p: _edit_block(p, columns={"t": "us", "theta": "nrad"}), "steps.json: column `skid_record.columns`",
     "a linear skid record has the columns t and x"),
    (lambda p: _skids(p).unlink(), "steps_skids.csv", "beside the step map"),
])
def test_bad_records_are_refused_naming_file_line_and_rule(written, edit, where, rule):
    edit(written)
    with pytest.raises(RecordFormatError) as info:
        read_step_data(written)
    assert where in str(info.value) and rule in str(info.value), str(info.value)
