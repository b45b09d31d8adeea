"""Many independent runs on Dask, written as they arrive, resumable.

Every point ``(method, condition)`` is one task (`drc_fmu.study.runner.run_point`), scheduled on a
`dask.distributed` cluster: a ``LocalCluster`` with one single-threaded worker process per
local core by default (the plant is pure Python: threads would share one GIL), or an existing
cluster with ``scheduler="tcp://host:8786"``. Each finished record is appended to a JSON-lines
file and flushed at once, so an interrupted sweep loses only the runs in flight; run the same
sweep again with the same file and only the missing points run (matched by
`drc_fmu.study.runner.point_id`).

A LocalCluster started here runs with `CLUSTER_CONFIG`: `distributed`'s own periodic work (the
statistical profiler sampling the task thread every 10 ms, the event-loop tick monitor every 20 ms
in every event loop, the memory and system monitors) costs about 0.18 of a core on an idle
two-worker cluster with the defaults, about 0.02 without it (benchmarks/bench_study.py measures
both): on a two-core machine a tenth of the sweep.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from .runner import condition_of, point_id, run_point, static_tables


def read_records(path: Path) -> list[dict]:
    """Records of a results file (JSON lines); a torn last line (killed mid-write) is ignored."""
    path = Path(path)
    if not path.exists():
        return []
    records = []
    for line in path.read_text().splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return records


def _task(point):
    method, condition, stop_time, *tables = point
    return run_point(method, condition, stop_time, *tables)


def run_sweep(points, results: Path, *, scheduler: str | None = None, workers: int | None = None,
              stop_time: float | None = None, quiet: bool = False, plain: bool = False,
              client=None) -> list[dict]:
    """Run every ``(method, condition)`` of `points` not yet in `results`; return all their records.

    Parameters
    ----------
    points : iterable of (dict, str)
        Methods (`drc_fmu.study.methods`) and condition names.
    results : Path
        JSON-lines file, appended to (created if missing).
    scheduler : str, optional
        Address of an existing Dask scheduler; default a LocalCluster.
    workers : int, optional
        LocalCluster worker processes (default: the number of cores).
    stop_time : float, optional
        Run length [s] (default `drc_fmu.study.runner.STOP_TIME`).
    plain : bool
        Run in this process, without Dask (the baseline of benchmarks/bench_dask.py).
    client : dask.distributed.Client, optional
        Use this client (see :func:`dask_client`) instead of starting a cluster for this sweep.
    """
    from .runner import STOP_TIME

    stop = STOP_TIME if stop_time is None else float(stop_time)
    results = Path(results)
    results.parent.mkdir(parents=True, exist_ok=True)
    points = list(points)
    wanted = {point_id(m, c): (m, c) for m, c in points}
    done = {r["id"]: r for r in read_records(results) if r.get("id") in wanted}
    todo = [(m, c, stop) for i, (m, c) in wanted.items() if i not in done]
    say = (lambda *a: None) if quiet else (lambda *a: print(*a, file=sys.stderr, flush=True))
    say(f"sweep: {len(wanted)} runs, {len(done)} already in {results}, {len(todo)} to run")
    if not todo:
        return [done[i] for i in wanted]
    from drc_cosim.progress import Progress

    progress = Progress(["sweep"], **({"tty": False, "plain_every": None} if quiet else {}))
    t0 = time.perf_counter()
    if results.exists() and results.stat().st_size and not results.read_bytes().endswith(b"\n"):
        with open(results, "a", encoding="utf-8") as sink:   # a torn last line: end it, read_records skips it
            sink.write("\n")
    with open(results, "a", encoding="utf-8") as sink:
        def keep(record, k):
            sink.write(json.dumps(record) + "\n")
            sink.flush()
            done[record["id"]] = record
            progress.update("sweep", k, len(todo))

        if plain:
            for k, point in enumerate(todo, 1):
                keep(_task(point), k)
        else:
            with (dask_client(scheduler, workers) if client is None else _borrowed(client)) as c:
                _run_on_dask(todo, keep, c)
    progress.close()
    wall = time.perf_counter() - t0
    failed = sum(1 for p in todo if done[point_id(p[0], p[1])].get("error"))
    say(f"sweep: {len(todo)} runs in {wall:.1f} s = {len(todo) / wall:.2f} runs/s"
        + (f"; {failed} runs failed (recorded with their error)" if failed else ""))
    return [done[i] for i in wanted]


class _borrowed:
    def __init__(self, client):
        self.client = client

    def __enter__(self):
        return self.client

    def __exit__(self, *exc):
        return False


CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,          # the sampling profiler (10 ms) of the dashboard
    "distributed.admin.tick.interval": "1s",              # blocked-event-loop check, 20 ms by default
    "distributed.admin.system-monitor.interval": "5s",    # CPU/memory/network history of the dashboard
    "distributed.worker.memory.monitor-interval": "1s",   # the memory limits, checked at 100 ms by default
}
"""Dask settings of a LocalCluster started by :class:`dask_client` (an existing scheduler keeps its own)."""


class dask_client:
    """``with dask_client(scheduler, workers) as client``: an existing scheduler or a LocalCluster.

    LocalCluster: `workers` single-threaded worker processes (default: every core), dashboard on a free port,
    Dask settings `config` (default `CLUSTER_CONFIG`; ``{}``: distributed's own. They are read when the
    scheduler, nannies and workers start: a worker process gets its nanny's configuration).

    With ``lazy=True`` the client is a stand-in that connects (or starts the LocalCluster) on first use, and
    `started` tells whether it has: a call that finds every run in its results file and draws a figure or two
    here starts no cluster (two worker processes importing the project cost ~10 s of CPU).
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None, config: dict | None = None,
                 lazy: bool = False):
        self.scheduler, self.workers = scheduler, workers
        self.config = CLUSTER_CONFIG if config is None else config
        self.lazy = lazy
        self.cluster = self.client = None

    def __enter__(self):
        return _LazyClient(self._open) if self.lazy else self._open()

    def _open(self):
        from dask.distributed import Client, LocalCluster

        if self.scheduler:
            self.client = Client(self.scheduler)
        else:
            import dask

            n = self.workers or os.cpu_count() or 1
            with dask.config.set(self.config):
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            dashboard_address=":0")
                self.client = Client(self.cluster)
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False


class _LazyClient:
    """A Dask client that `start` makes on first use (:class:`dask_client` with ``lazy=True``)."""

    def __init__(self, start):
        self._start, self._client = start, None

    @property
    def started(self) -> bool:
        return self._client is not None

    def __getattr__(self, name):
        if self._client is None:
            self._client = self._start()
        return getattr(self._client, name)


_TABLES: dict = {}
"""`drc_fmu.study.runner.static_tables` of the conditions swept from this process, by Condition (a frozen
dataclass: equal definitions share an entry)."""


def _run_on_dask(todo, keep, client) -> None:
    from dask.distributed import as_completed

    # each condition's static tables once on the cluster (not once per worker), kept here for the next sweep
    # of this process (a study's second stage), handed to its runs
    missing = [c for c in dict.fromkeys(condition_of(c) for _, c, _ in todo) if c not in _TABLES]
    _TABLES.update(zip(missing, client.gather(client.map(static_tables, missing, pure=False))))
    todo = [(m, c, stop, _TABLES[condition_of(c)]) for m, c, stop in todo]
    futures = client.map(_task, todo, pure=False)
    # results fetched by as_completed in the background, not one round trip per future.result(): the
    # calling process (with a LocalCluster's scheduler in it) spends about a quarter less CPU per run
    for k, (future, record) in enumerate(as_completed(futures, with_results=True), 1):
        keep(record, k)
        future.release()
