"""Record files (CSV + JSON sidecar) and lossless Parameters JSON."""

import dataclasses
import json
import math

import numpy as np
import pytest

from stickskid_ctrl import Parameters
from stickskid_ctrl.ident.dataio import RecordFormatError, ResponseRecord, read_record, write_record


def _record(n=50, seed=0):
    rng = np.random.default_rng(seed)
    fs = 5e6
    t = np.arange(n) / fs
    return ResponseRecord(
        t=t, U=rng.uniform(-10, 10, n),
        signals={"dx_C": 1e-9 * rng.standard_normal(n), "dz": 1e-9 * rng.standard_normal(n)},
        sample_rate=fs, condition={"kind": "free"}, excitation={"kind": "multisine", "amplitude": 10.0},
        sensor={"noise_level": 0.01}, truth=Parameters.dynamic(),
    )


@pytest.fixture
def written(tmp_path):
    rec = _record()
    path = tmp_path / "rec.csv"
    write_record(rec, path, units={"t": "us", "dx_C": "nm", "dz": "pm"})
    return rec, path


def test_round_trip_in_other_units(written):
    rec, path = written
    back = read_record(path)
    assert back.signal_names == ("dx_C", "dz")
    assert back.condition == {"kind": "free"} and back.sample_rate == rec.sample_rate
    assert back.truth == rec.truth  # the sidecar carries the truth losslessly
    # 8 significant digits written: relative error below 5e-8 of each value
    for a, b in [(back.t[1:], rec.t[1:]), (back.U, rec.U)] + [(back.signals[k], rec.signals[k]) for k in rec.signals]:
        np.testing.assert_allclose(a, b, rtol=5e-8, atol=0)
    assert back.units == {"t": "us", "U": "V", "dx_C": "nm", "dz": "pm"}


def test_seventeen_digits_are_lossless(tmp_path):
    rec = _record()
    path = tmp_path / "exact.csv"
    write_record(rec, path, digits=17)
    back = read_record(path)
    assert np.array_equal(back.U, rec.U) and np.array_equal(back.signals["dz"], rec.signals["dz"])


def _rewrite(path, edit):
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")


def _raises(path, match):
    with pytest.raises(RecordFormatError, match=match) as info:
        read_record(path)
    return info.value


def test_missing_column(written):
    _, path = written
    _rewrite(path, lambda L: L.__setitem__(slice(None), [",".join(x.split(",")[:3]) for x in L]))
    err = _raises(path, r"rec\.csv:1: column `dz`: missing column; rule: every column the sidecar lists")
    assert (err.line, err.column) == (1, "dz")


def test_non_monotonic_time(written):
    _, path = written

    def swap(L):
        L[5], L[6] = L[6], L[5]

    _rewrite(path, swap)
    # line 7 (0.8 us) now follows line 6 (1.0 us)
    err = _raises(path, r"rec\.csv:7: column `t`: decreasing time 0\.8 after 1\.0 on line 6; rule: time is strictly")
    assert err.line == 7


def test_repeated_time(written):
    _, path = written

    def repeat(L):
        f = L[11].split(",")
        f[0] = L[10].split(",")[0]
        L[11] = ",".join(f)

    _rewrite(path, repeat)
    _raises(path, r"rec\.csv:12: column `t`: repeated time")


def test_nan_value(written):
    _, path = written

    def nan(L):
        f = L[20].split(",")
        f[3] = "nan"
        L[20] = ",".join(f)

    _rewrite(path, nan)
    err = _raises(path, r"rec\.csv:21: column `dz`: value 'nan'; rule: every value is a finite number")
    assert (err.line, err.column, err.rule) == (21, "dz", "every value is a finite number")


def test_line_with_missing_field(written):
    _, path = written
    _rewrite(path, lambda L: L.__setitem__(30, L[30].rsplit(",", 1)[0]))
    _raises(path, r"rec\.csv:31: found 3 fields; rule: every line has as many fields as the header \(4\)")


def test_truncated_file(written):
    _, path = written
    _rewrite(path, lambda L: L.pop())
    _raises(path, r"found 49 data lines; rule: the CSV has as many data lines as the sidecar's 'samples' \(50\)")


def test_unknown_unit(written):
    _, path = written
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta["columns"]["dz"] = "furlong"
    side.write_text(json.dumps(meta))
    err = _raises(path, r"rec\.json: column `dz`: unknown unit 'furlong'; rule: a length column's unit is one of")
    assert err.file.endswith("rec.json")


def test_missing_sidecar(written):
    _, path = written
    path.with_suffix(".json").unlink()
    _raises(path, r"rec\.json: file not found; rule: every record CSV has a JSON sidecar")


def test_sampling_must_follow_sample_rate(written):
    _, path = written
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta["sample_rate"] = 4e6
    side.write_text(json.dumps(meta))
    _raises(path, r"rec\.csv:3: column `t`: interval .* rule: samples are uniform at the sidecar's 'sample_rate'")


def test_free_experiment_cannot_measure_x(written):
    rec, _ = written
    with pytest.raises(ValueError, match=r"`signals` has 'x', which a free experiment cannot measure"):
        ResponseRecord(t=rec.t, U=rec.U, signals={"x": rec.U}, sample_rate=rec.sample_rate)


# ------------------------------------------------ Parameters JSON, lossless
def _random_parameters(rng):
    values = {}
    for f in dataclasses.fields(Parameters):
        rule = f.metadata["rule"]
        mag = abs(f.default) if f.default else 1e-12
        v = float(mag * math.exp(rng.normal(0.0, 1.0)))  # full 53-bit mantissas
        if rule is None:  # d31, s13: signed, keep the default's sign
            v = math.copysign(v, f.default)
        elif rule == "non-negative" and rng.random() < 0.2:
            v = 0.0
        values[f.name] = v
    values["mu_s"] = values["mu_c"] * (1.0 + rng.random()) + 0.1 * rng.random() + 1e-3  # mu_s >= mu_c, > 0
    return Parameters(**values)


@pytest.mark.parametrize("seed", range(5))
def test_parameters_json_round_trip_is_lossless(seed, tmp_path):
    p = _random_parameters(np.random.default_rng(seed))
    assert Parameters.from_json(p.to_json()) == p
    path = tmp_path / "p.json"
    p.to_json(path)
    q = Parameters.from_json(path)
    # equality of every field to the last bit, not just ==
    assert all(float(getattr(q, f.name)).hex() == float(getattr(p, f.name)).hex() for f in dataclasses.fields(p))
