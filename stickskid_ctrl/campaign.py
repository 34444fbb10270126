"""Campaigns: one task over many items, on every core or on a Dask cluster.

A campaign is a list of items (targets, plants, drives, ...) and a task
``task(item, rng) -> dict`` run once per item. :func:`run_campaign` runs it
in this process, on local worker processes or on a Dask cluster, writes one
CSV row per run as runs finish, and can resume an interrupted campaign from
that file. Run ``i`` is given its own generator
``numpy.random.default_rng([seed, i])``, so its result depends on the
campaign's seed and its index only: the same on one worker, many workers or
a cluster (of identical machines and libraries), whatever the order in which
the runs finish.

This module is a leaf: any layer may import it; it imports nothing of the
package. Dask is an optional dependency (``pip install 'stickskid-ctrl[dask]'``),
imported only when a scheduler is given.
"""

import csv
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed

import numpy as np

__all__ = ["run_campaign", "available_cores"]

# Columns the runner writes before the task's own; a task may not use them.
INDEX, SEED = "index", "seed"
# The progress bar appears only once a campaign has run this long (s) ...
PROGRESS_AFTER = 2.0
# ... and is redrawn at most this often (s) on a terminal.
PROGRESS_EVERY = 0.25


def available_cores():
    """Return the number of cores this process may run on.

    Returns
    -------
    int
        The cores of the CPU affinity mask where the platform has one (a
        container or ``taskset`` may allow fewer than the machine has), else
        ``os.cpu_count()``, at least 1.

    Examples
    --------
    >>> available_cores() >= 1
    True
    """
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def run_campaign(task, items, *, seed=0, workers=None, scheduler=None, out=None, resume=False, progress=True):
    """Run ``task(item, rng)`` for every item; return the results in item order.

    Parameters
    ----------
    task : callable
        ``task(item, rng) -> dict``: one run. ``rng`` is the run's
        ``numpy.random.Generator``; the task draws all its randomness from
        it. The dict maps column names (str, not ``"index"`` or ``"seed"``)
        to scalars (int, float, bool, str or None), the same names in every
        run. For worker processes and Dask, `task` and the items must be
        picklable: a function defined at module level.
    items : iterable
        One item per run; run ``i`` gets ``items[i]``.
    seed : int, optional
        The campaign's seed (>= 0); run ``i`` draws from
        ``numpy.random.default_rng([seed, i])``.
    workers : int or None, optional
        Local worker processes; ``None`` uses every core
        (:func:`available_cores`), ``1`` runs in this process, with no
        pickling (the way to debug a task). Not with `scheduler`.
    scheduler : str or dask.distributed.Client or None, optional
        Run on a Dask cluster instead: the scheduler's address
        (``"tcp://host:8786"``, a client is opened and closed here) or a
        connected ``Client`` (left open). Needs the ``dask`` extra.
    out : str or os.PathLike or None, optional
        CSV file written one row per run as runs finish (columns ``index``,
        ``seed``, then the task's, in the order of the first result; floats
        written in full, so they read back bit for bit), flushed after
        every row: an interrupted campaign keeps the runs it finished.
        Without `resume` an existing file is replaced.
    resume : bool, optional
        Keep the rows already in `out` and run only the missing indices.
        A last line cut off mid-write is dropped and run again.
    progress : bool, optional
        Show a progress bar on stderr (runs done, rate, time left) once the
        campaign has run for 2 s.

    Returns
    -------
    list of dict
        ``len(items)`` results in item order, each the task's dict (numpy
        scalars as Python numbers). Rows kept from `out` on resume are read
        back from the CSV: numbers exactly, empty cells as None, and a
        string that reads as a number or a bool comes back as one.

    Raises
    ------
    TypeError
        `task` is not callable, or a result is not a dict.
    ValueError
        A bad `seed`, `workers`, both `workers` and `scheduler`, `resume`
        without `out`, a result whose columns differ from the first's, or a
        file to resume that is not this campaign's (other seed, indices out
        of range, no ``index`` column).
    RuntimeError
        A run raised; the message names its index, the original exception
        is chained, and the rows already finished are in `out`.
    ImportError
        `scheduler` given but Dask is not installed.

    Examples
    --------
    >>> import numpy as np
    >>> rows = run_campaign(_example_task, [1.0, 2.0, 3.0], seed=7, workers=1)
    >>> [r["scaled"] for r in rows]
    [2.0, 4.0, 6.0]
    >>> rows[0]["noise"] == np.random.default_rng([7, 0]).normal()
    True
    """
    if not callable(task):
        raise TypeError(f"`task` must be callable as task(item, rng) -> dict, got {task!r}")
    items = list(items)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"`seed` = {seed!r} breaks the rule: must be an integer >= 0")
    seed = int(seed)
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"`workers` = {workers!r} breaks the rule: must be None or an integer >= 1")
        if scheduler is not None:
            raise ValueError(f"`workers` = {workers!r} with `scheduler`: the cluster decides its workers, "
                             "give one or the other")
    if resume and out is None:
        raise ValueError("`resume` = True needs `out`, the CSV file of the campaign to resume")

    results = [None] * len(items)
    sink = _CsvSink(out, seed, len(items), resume) if out is not None else None
    if sink is not None:
        for i, row in sink.done.items():
            results[i] = row
    todo = [i for i in range(len(items)) if results[i] is None]
    bar = _Progress(len(items), len(items) - len(todo), progress)

    def finish(i, row):
        row = _clean(i, row)
        if sink is not None:
            sink.write(i, row)
        results[i] = row
        bar.update()

    try:
        if not todo:
            pass
        elif scheduler is not None:
            _run_dask(task, items, todo, seed, scheduler, finish)
        elif (workers or available_cores()) == 1 or len(todo) == 1:
            for i in todo:
                _collect(i, lambda i=i: _run_one(task, items[i], seed, i), finish, out)
        else:
            _run_local(task, items, todo, seed, min(workers or available_cores(), len(todo)), finish, out)
    finally:
        bar.close()
        if sink is not None:
            sink.close()
    return results


def _example_task(item, rng):
    """A task for the examples: twice the item and one normal draw."""
    return {"scaled": 2 * item, "noise": rng.normal()}


def _run_one(task, item, seed, i):
    """One run: the task on item i with the generator of (seed, i)."""
    return task(item, np.random.default_rng([seed, i]))


def _collect(i, result, finish, out):
    """finish(i, result()), a failure of the run re-raised as RuntimeError naming run i."""
    try:
        row = result()
    except Exception as exc:
        where = f"; the finished runs are in {os.fspath(out)}" if out is not None else ""
        raise RuntimeError(f"run {i} of the campaign failed ({type(exc).__name__}: {exc}){where}") from exc
    finish(i, row)


def _clean(i, row):
    """Check one result and convert numpy scalars to Python ones."""
    if not isinstance(row, dict):
        raise TypeError(f"run {i}: the task must return a dict, got {type(row).__name__}")
    clean = {}
    for key, value in row.items():
        if not isinstance(key, str) or key in (INDEX, SEED):
            raise ValueError(f"run {i}: column {key!r} breaks the rule: must be a str other than "
                             f"{INDEX!r} and {SEED!r}")
        clean[key] = value.item() if isinstance(value, np.generic) else value
    return clean


def _run_local(task, items, todo, seed, workers, finish, out):
    """Runs on a pool of local processes, results handled as they finish."""
    # fork (where there is one) starts a worker in milliseconds with the
    # parent's modules and compiled kernels; spawn would import and load
    # them again in every worker.
    context = multiprocessing.get_context("fork" if sys.platform == "linux" else None)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
    try:
        # as_completed waits on each future once; wait(FIRST_COMPLETED) in a
        # loop would register on every pending future at each result, a
        # parent's CPU that the workers' two cores pay for.
        runs = {pool.submit(_run_one, task, items[i], seed, i): i for i in todo}
        for future in as_completed(runs):
            _collect(runs[future], future.result, finish, out)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(task, items, todo, seed, scheduler, finish):
    """Runs on a Dask cluster, results handled as they finish."""
    try:
        from dask.distributed import Client, as_completed  # optional dependency
    except ImportError as exc:
        raise ImportError("a Dask scheduler needs dask.distributed: pip install 'stickskid-ctrl[dask]'") from exc
    client = Client(scheduler) if isinstance(scheduler, (str, os.PathLike)) else scheduler
    if not isinstance(client, Client):
        raise TypeError(f"`scheduler` must be an address or a dask.distributed.Client, got {scheduler!r}")
    futures = {}
    try:
        for i in todo:
            futures[client.submit(_run_one, task, items[i], seed, i, pure=False)] = i
        for future in as_completed(futures):
            _collect(futures[future], future.result, finish, None)
    finally:
        client.cancel(list(futures))
        if client is not scheduler:
            client.close()


def _parse(text):
    """A CSV cell back to the scalar written: bool, int, float, None or str."""
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


class _CsvSink:
    """The campaign's CSV file: rows already there, a row appended per run."""

    def __init__(self, path, seed, n, resume):
        self.path = os.fspath(path)
        self.seed = seed
        self.done = {}
        self.columns = None
        if resume and os.path.exists(self.path):
            self._read(n)
        mode = "a" if self.columns is not None else "w"
        self.file = open(self.path, mode, newline="", encoding="utf-8")  # closed in close()
        self.writer = csv.writer(self.file)

    def _read(self, n):
        with open(self.path, "rb+") as f:
            data = f.read()
            if data and not data.endswith(b"\n"):  # interrupted mid-row: drop the partial row
                f.truncate(data.rfind(b"\n") + 1)
        with open(self.path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
        if not rows:
            return
        header = rows[0]
        if header[:2] != [INDEX, SEED]:
            raise ValueError(f"`out` = {self.path!r} is not a campaign file: its columns must start with "
                             f"{INDEX!r}, {SEED!r}, got {header[:2]}")
        self.columns = header[2:]
        for line, cells in enumerate(rows[1:], start=2):
            i, seed = int(cells[0]), int(cells[1])
            if seed != self.seed:
                raise ValueError(f"`out` = {self.path!r}, line {line}: seed {seed} breaks the rule: "
                                 f"resume the campaign with its own seed ({self.seed} asked)")
            if not 0 <= i < n:
                raise ValueError(f"`out` = {self.path!r}, line {line}: index {i} breaks the rule: "
                                 f"must be in [0, {n}) for {n} items")
            self.done[i] = {k: _parse(v) for k, v in zip(self.columns, cells[2:])}

    def write(self, i, row):
        if self.columns is None:
            self.columns = list(row)
            self.writer.writerow([INDEX, SEED, *self.columns])
        elif list(row) != self.columns:
            raise ValueError(f"run {i}: columns {list(row)} break the rule: every run returns the "
                             f"columns of the first, {self.columns}")
        # repr gives the shortest text that reads back as the same float
        self.writer.writerow([i, self.seed, *("" if v is None else repr(v) if isinstance(v, float) else v
                                              for v in row.values())])
        self.file.flush()

    def close(self):
        self.file.close()


class _Progress:
    """A progress bar on stderr: runs done, rate and time left."""

    def __init__(self, total, done, enabled):
        self.total, self.done, self.start_done = total, done, done
        self.enabled = enabled and total > done
        self.start = self.last = time.monotonic()
        self.shown = False
        self.tty = sys.stderr.isatty()
        self.decile = -1

    def update(self):
        self.done += 1
        if not self.enabled:
            return
        now = time.monotonic()
        if now - self.start < PROGRESS_AFTER:
            return
        if self.tty:
            if now - self.last < PROGRESS_EVERY and self.done < self.total:
                return
        else:  # a log file: one line per tenth of the campaign
            decile = 10 * self.done // self.total
            if decile == self.decile:
                return
            self.decile = decile
        self.last = now
        self._draw(now)

    def _draw(self, now):
        frac = self.done / self.total
        rate = (self.done - self.start_done) / max(now - self.start, 1e-9)
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        bar = "#" * int(30 * frac)
        eta = f"{left:.0f} s left" if math.isfinite(left) else ""
        line = f"campaign [{bar:<30s}] {self.done}/{self.total} runs, {rate:.3g} runs/s, {eta}"
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        sys.stderr.flush()
        self.shown = True

    def close(self):
        if self.shown and self.tty:
            sys.stderr.write("\n")
            sys.stderr.flush()
