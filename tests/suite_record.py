"""What a test run costs, test by test: wall and CPU seconds, written as a record the README quotes.

``python -m pytest -n 2 --dist loadfile --suite-record=docs/data/suite_durations.json`` writes, after
the run, one JSON file: the command, the machine (cores, CPU model) and its load average before and
after, the run's wall and CPU seconds, every test file's total on its worker, and the slowest
tests. The README's table of the slowest tests and its figures for the suite are markers on that
record (``tests/docs_markers.py``), so they are never typed by hand.

CPU seconds of a test are the worker's own plus its finished child processes' (``getrusage``:
subprocesses, the Dask cluster's processes, valgrind), over setup, call and teardown. Wall seconds
are load-dependent; CPU seconds much less so, which is why both are recorded. Under pytest-xdist the
workers measure and the controller, which sees every report, writes the file. Without the option
nothing is measured or written.
"""

from __future__ import annotations

import json
import os
import platform
import resource
import time
from pathlib import Path

import pytest

SLOWEST = 25
"""How many tests the record lists one by one (the README shows the first ten)."""


def _cpu() -> float:
    """CPU seconds (user + system) of this process and of its children that have ended."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _enabled(config) -> bool:
    return bool(config.getoption("suite_record", None))


def pytest_addoption(parser):
    # give it as --suite-record=PATH: before the conftest that defines the option is loaded, pytest takes a
    # separate existing PATH for a test path and then looks for conftests there, not under testpaths
    parser.addoption("--suite-record", metavar="PATH", default=None,
                     help="write every test's wall and CPU seconds and the run's totals to PATH (JSON), e.g. "
                          "--suite-record=docs/data/suite_durations.json")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    # the CPU of one phase (setup, call or teardown), measured around the phase that just ran: makereport
    # is called right after it, so the interval is the phase plus pytest's own bookkeeping
    outcome = yield
    if _enabled(item.config):
        start = item.stash.get(_PHASE_START, None)
        if start is not None:
            outcome.get_result().user_properties.append(("cpu_seconds", _cpu() - start))


_PHASE_START = pytest.StashKey[float]()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    if _enabled(item.config):
        item.stash[_PHASE_START] = _cpu()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_call(item):
    if _enabled(item.config):
        item.stash[_PHASE_START] = _cpu()


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_teardown(item):
    if _enabled(item.config):
        item.stash[_PHASE_START] = _cpu()


class Recorder:
    """Collects the reports of every test (on the controller under xdist) and writes the record."""

    def __init__(self, config, path: Path):
        self.config, self.path = config, path
        self.tests: dict[str, dict] = {}
        self.workers: dict[str, float] = {}
        self.start, self.load_before = time.monotonic(), os.getloadavg()

    def pytest_runtest_logreport(self, report):
        entry = self.tests.setdefault(report.nodeid, {"wall": 0.0, "cpu": 0.0, "worker": "", "outcome": "passed"})
        entry["wall"] += report.duration
        entry["cpu"] += sum(v for k, v in report.user_properties if k == "cpu_seconds")
        node = getattr(report, "node", None)
        if node is not None:
            entry["worker"] = node.workerinput["workerid"]
        if report.failed or (report.when == "call" and report.outcome != "passed"):
            entry["outcome"] = report.outcome

    def pytest_testnodedown(self, node, error):
        # each worker's whole CPU (collection, fixtures, tests, children), sent back when it ends
        self.workers[node.workerinput["workerid"]] = node.workeroutput.get("cpu_seconds", 0.0)

    def pytest_sessionfinish(self, session):
        wall = time.monotonic() - self.start
        if self.workers:   # xdist: the controller's own CPU (its ended children are the workers, counted above)
            usage = resource.getrusage(resource.RUSAGE_SELF)
            own = usage.ru_utime + usage.ru_stime
        else:              # one process ran everything
            own = _cpu()
        files: dict[str, dict] = {}
        for nodeid, t in self.tests.items():
            f = files.setdefault(nodeid.split("::")[0], {"wall": 0.0, "cpu": 0.0, "tests": 0, "worker": t["worker"]})
            f["wall"] += t["wall"]
            f["cpu"] += t["cpu"]
            f["tests"] += 1
        slowest = sorted(self.tests.items(), key=lambda kv: -kv[1]["wall"])[:SLOWEST]
        args, skip = [], False
        for a in map(str, self.config.invocation_params.args):   # the command without this option
            if not skip and not a.startswith("--suite-record"):
                args.append(a)
            skip = a == "--suite-record"
        record = {
            "command": "python -m pytest " + " ".join(map(str, args)) + f" --suite-record={self.path.as_posix()}",
            "machine": {"cores": os.cpu_count(), "cpu": _cpu_model(), "python": platform.python_version()},
            "load_average_before": round(self.load_before[0], 2),
            "load_average_after": round(os.getloadavg()[0], 2),
            "tests": len(self.tests),
            "failed": sum(t["outcome"] == "failed" for t in self.tests.values()),
            "wall_seconds": round(wall, 1),
            "cpu_seconds": round(own + sum(self.workers.values()), 1),
            "worker_cpu_seconds": {k: round(v, 1) for k, v in sorted(self.workers.items())},
            "worker_test_wall_seconds": {w: round(sum(t["wall"] for t in self.tests.values() if t["worker"] == w), 1)
                                         for w in sorted({t["worker"] for t in self.tests.values()})},
            "files": {k: {"wall": round(v["wall"], 1), "cpu": round(v["cpu"], 1), "tests": v["tests"],
                          "worker": v["worker"]}
                      for k, v in sorted(files.items(), key=lambda kv: -kv[1]["wall"])},
            # a list of rows: tests/docs_markers.py reads it as a table (check marker PATH#slowest)
            "slowest": [{"rank": str(i + 1), "test": nodeid, "wall s": f"{t['wall']:.0f}", "CPU s": f"{t['cpu']:.0f}",
                         "worker": t["worker"]} for i, (nodeid, t) in enumerate(slowest)],
        }
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def pytest_configure(config):
    if getattr(config.option, "dist", "no") == "loadfile":
        config.option.loadscopereorder = False   # keep the collection order (pytest_collection_modifyitems)
    path = config.getoption("suite_record", None)
    if path and not hasattr(config, "workerinput"):   # the controller, or a run without xdist
        config.pluginmanager.register(Recorder(config, Path(path)), "suite_record")


def pytest_sessionfinish(session):
    config = session.config
    if _enabled(config) and hasattr(config, "workerinput"):
        config.workeroutput["cpu_seconds"] = _cpu()


# -- the order files run in: longest first, by the committed record ------------------------------------

RECORD = Path(__file__).resolve().parents[1] / "docs" / "data" / "suite_durations.json"
"""The record of the last full run (``--suite-record``), whose per-file wall seconds order the files."""


def pytest_collection_modifyitems(session, config, items):
    # Under `-n 2 --dist loadfile` each file runs whole on one worker, and a worker takes the next file
    # when it is free: the longest files go first, so that no long file starts last and runs alone at the
    # end (longest-processing-time-first). xdist's own order (most tests first) is switched off for that
    # (pytest_configure). Files the record does not know go after the known ones, in collection order;
    # the order of the tests within a file is kept (module fixtures, the README's steps in order).
    try:
        walls = {k: v["wall"] for k, v in json.loads(RECORD.read_text(encoding="utf-8"))["files"].items()}
    except (OSError, ValueError, KeyError, TypeError):
        return
    position = {}
    for i, item in enumerate(items):
        position.setdefault(item.nodeid.split("::")[0], i)
    items.sort(key=lambda item: (-walls.get(item.nodeid.split("::")[0], -1.0), position[item.nodeid.split("::")[0]]))
