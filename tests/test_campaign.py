"""The campaign runner (stickskid_ctrl.campaign): seeding, engines, incremental file, resume."""

import csv
import math
import time

import numpy as np
import pytest

from stickskid_ctrl import campaign
from stickskid_ctrl.campaign import run_campaign

N = 12
ITEMS = [0.1 * k for k in range(N)]


def _chaotic(item, rng):
    """A cheap task whose result depends on every bit of its inputs.

    A logistic map in its chaotic regime amplifies a difference in the last
    bit of its start by about 2 per iteration: after 200 iterations any
    difference in the item or the generator's draws is a difference of
    order one, so equal results mean bit-for-bit equal inputs. Later items
    finish first (shorter sleeps), so the completion order is not the item
    order.
    """
    time.sleep(0.002 * (N - 10 * item) / N)
    z = (item + rng.uniform()) % 1.0 * 0.98 + 0.01
    for _ in range(200):
        z = 3.99 * z * (1.0 - z)
    return {"item": item, "z": z, "draw": rng.integers(1 << 62), "tag": f"run-{item:.1f}"}


def _explode(item, rng):
    if item == "explode":
        raise ArithmeticError("this run was not to be run")
    return {"value": item * 2.0, "u": rng.uniform()}


def _bits(rows):
    """Every value as exact text (float.hex for floats), for bit-for-bit comparison."""
    return [{k: v.hex() if isinstance(v, float) else repr(v) for k, v in r.items()} for r in rows]


def test_run_i_draws_from_the_generator_of_seed_and_index():
    rows = run_campaign(_chaotic, ITEMS, seed=5, workers=1)
    for i, row in enumerate(rows):
        rng = np.random.default_rng([5, i])  # the documented rule, computed here independently
        u = rng.uniform()
        assert row["draw"] == rng.integers(1 << 62)
        z = (ITEMS[i] + u) % 1.0 * 0.98 + 0.01
        for _ in range(200):
            z = 3.99 * z * (1.0 - z)
        assert row["z"] == z
    # another seed gives other draws
    assert {r["draw"] for r in run_campaign(_chaotic, ITEMS, seed=6, workers=1)}.isdisjoint(r["draw"] for r in rows)


def test_same_bits_in_process_on_two_workers_and_on_a_dask_cluster(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    one = run_campaign(_chaotic, ITEMS, seed=3, workers=1)
    two = run_campaign(_chaotic, ITEMS, seed=3, workers=2, out=tmp_path / "two.csv")
    # threads rather than processes: a cluster that starts in a fraction of a second; the
    # runs still travel through the scheduler as tasks, out of order
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            on_client = run_campaign(_chaotic, ITEMS, seed=3, scheduler=client)
        by_address = run_campaign(_chaotic, ITEMS, seed=3, scheduler=cluster.scheduler_address,
                                  out=tmp_path / "dask.csv")
    assert _bits(one) == _bits(two) == _bits(on_client) == _bits(by_address)
    assert [r["item"] for r in one] == ITEMS  # item order, whatever the completion order

    # the files hold the same rows (in completion order), and read back bit for bit
    def read(name):
        with open(tmp_path / name, newline="") as f:
            return sorted(csv.DictReader(f), key=lambda r: int(r["index"]))

    assert read("two.csv") == read("dask.csv")
    assert [float(r["z"]).hex() for r in read("two.csv")] == [r["z"].hex() for r in one]


def test_resume_runs_only_the_missing_indices_and_drops_a_cut_row(tmp_path):
    out = tmp_path / "c.csv"
    full = run_campaign(_explode, [1.0, 2.0, 3.0, 4.0, 5.0], seed=1, out=out, workers=1)
    lines = out.read_text().splitlines(keepends=True)
    assert len(lines) == 6 and lines[0].strip() == "index,seed,value,u"
    # keep runs 0, 1, 3 and half of run 4's row, as a campaign killed mid-write leaves it
    out.write_text(lines[0] + lines[1] + lines[2] + lines[4] + lines[5][: len(lines[5]) // 2])
    # the kept runs' items would explode if they were run again
    resumed = run_campaign(_explode, ["explode", "explode", 3.0, "explode", 5.0], seed=1, out=out, resume=True,
                           workers=2)
    assert _bits(resumed) == _bits(full)
    with open(out, newline="") as f:
        assert sorted(int(r["index"]) for r in csv.DictReader(f)) == [0, 1, 2, 3, 4]
    # a finished campaign resumes without running anything
    assert _bits(run_campaign(_explode, ["explode"] * 5, seed=1, out=out, resume=True)) == _bits(full)


def test_resume_refuses_a_file_of_another_campaign(tmp_path):
    out = tmp_path / "c.csv"
    run_campaign(_explode, [1.0, 2.0, 3.0], seed=1, out=out, workers=1)
    with pytest.raises(ValueError, match="seed 1 breaks the rule"):
        run_campaign(_explode, [1.0, 2.0, 3.0], seed=2, out=out, resume=True)
    with pytest.raises(ValueError, match=r"index 2 breaks the rule: must be in \[0, 2\)"):
        run_campaign(_explode, [1.0, 2.0], seed=1, out=out, resume=True)
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a campaign file"):
        run_campaign(_explode, [1.0], out=tmp_path / "other.csv", resume=True)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failed_run_names_its_index_and_keeps_the_finished_rows(tmp_path, workers):
    out = tmp_path / "c.csv"
    with pytest.raises(RuntimeError, match=r"run 2 of the campaign failed \(ArithmeticError") as info:
        run_campaign(_explode, [1.0, 2.0, "explode"], out=out, workers=workers)
    assert isinstance(info.value.__cause__, ArithmeticError)
    with open(out, newline="") as f:
        kept = {int(r["index"]) for r in csv.DictReader(f)}
    assert 2 not in kept and kept <= {0, 1}
    assert kept == {0, 1} or workers == 2  # in process, runs 0 and 1 finish before run 2 starts


def test_progress_bar_on_stderr_for_long_campaigns_only(monkeypatch, capsys):
    run_campaign(_explode, [1.0, 2.0], workers=1)
    assert capsys.readouterr().err == ""  # short: no bar
    monkeypatch.setattr(campaign, "PROGRESS_AFTER", 0.0)
    run_campaign(_explode, [1.0, 2.0], workers=1)
    assert "2/2 runs" in capsys.readouterr().err
    run_campaign(_explode, [1.0, 2.0], workers=1, progress=False)
    assert capsys.readouterr().err == ""


def test_results_are_python_scalars_and_bad_results_are_refused():
    row = run_campaign(lambda item, rng: {"a": np.float64(item), "b": np.int64(3)}, [0.5], workers=1)[0]
    assert type(row["a"]) is float and type(row["b"]) is int
    with pytest.raises(TypeError, match="must return a dict"):
        run_campaign(lambda item, rng: item, [1], workers=1)
    with pytest.raises(ValueError, match="column 'index' breaks the rule"):
        run_campaign(lambda item, rng: {"index": item}, [1], workers=1)


def test_columns_must_be_the_same_in_every_run(tmp_path):
    with pytest.raises(ValueError, match="every run returns the columns of the first"):
        run_campaign(lambda item, rng: {f"c{item}": 1.0}, [1, 2], out=tmp_path / "c.csv", workers=1)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"seed": -1}, "`seed` = -1 breaks the rule"),
    ({"seed": 1.5}, "`seed` = 1.5 breaks the rule"),
    ({"workers": 0}, "`workers` = 0 breaks the rule"),
    ({"workers": 2, "scheduler": "tcp://localhost:8786"}, "give one or the other"),
    ({"resume": True}, "`resume` = True needs `out`"),
])
def test_bad_arguments_are_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        run_campaign(_explode, [1.0], **kwargs)


def test_non_finite_floats_round_trip_the_file(tmp_path):
    out = tmp_path / "c.csv"
    rows = run_campaign(lambda item, rng: {"v": item, "s": None}, [math.nan, math.inf, -0.0], out=out, workers=1)
    back = run_campaign(_explode, ["explode"] * 3, out=out, resume=True)
    assert _bits(back) == _bits(rows)
