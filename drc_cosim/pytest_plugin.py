"""pytest plugin of drc-cosim (entry point ``pytest11``: installing the package registers it).

Fixtures
--------
``cosim_run``
    ``cosim_run(scenario, overrides=None, **run_options) -> drc_cosim.api.Run``: runs a scenario
    (a file -- relative paths are tried next to the test file first --, a bundled name, or a
    table) once per test session and caches it, keyed by the scenario, the overrides and
    the options; later calls with the same arguments get the same results. A run that
    stops early fails the calling test with where and why; a scenario the selected master
    cannot run (Gauss-Seidel exchange on libcosim) skips it, saying so.
``cosim_reference``
    ``cosim_reference("reference") -> Path``: a reference folder, next to the test file,
    or under ``--cosim-reference-root`` when given.
``cosim_master``, ``cosim_artifacts``
    The selected master and the folder of run results and failure plots.

Options
-------
``--cosim-master=fmpy|libcosim``
    Which master runs every scenario of the session (the same tests against both).
``--cosim-fmu-dir=DIR``
    Take every component's FMU (by file name) from DIR (e.g. freshly built ones in CI).
``--cosim-artifacts=DIR``
    Where runs stream their CSV and status, and failing assertions write their plots
    (default: ``drc_cosim`` under pytest's temporary folder); upload it from CI.
``--cosim-reference-root=DIR``
    Look up reference folders by name under DIR instead of next to the test files.
``--cosim-isolate``
    Run each scenario in a fresh child process (``drc_cosim.api.run(isolate=True)``, about a
    second more per run): an FMU that crashes its process then fails its tests, not the
    whole session. Off by default: the project's FMUs run any number of times, with either
    master, in one process.

The assertion helpers are :mod:`drc_cosim.testing`.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

_CACHE_KEY = pytest.StashKey[dict]()


def pytest_addoption(parser) -> None:
    group = parser.getgroup("drc-cosim", "co-simulation tests (drc-cosim)")
    group.addoption("--cosim-master", choices=("fmpy", "libcosim"), default="fmpy",
                    help="co-simulation master for every scenario of the session (default fmpy)")
    group.addoption("--cosim-fmu-dir", default=None, help="take every component's FMU (by file name) from this folder")
    group.addoption("--cosim-artifacts", default=None,
                    help="folder for run results and failure plots (default: pytest's temporary folder/cosim)")
    group.addoption("--cosim-reference-root", default=None,
                    help="look up reference folders by name here instead of next to the test files")
    group.addoption("--cosim-isolate", action="store_true",
                    help="run each scenario in a fresh child process (a crashing FMU fails its tests, not the session)")


def pytest_configure(config) -> None:
    config.stash[_CACHE_KEY] = {}


def pytest_report_header(config) -> str:
    fmu_dir = config.getoption("--cosim-fmu-dir")
    return (f"drc-cosim: master {config.getoption('--cosim-master')}, FMUs "
            + (f"from {fmu_dir}" if fmu_dir else "as the scenarios name them"))


@pytest.fixture(scope="session")
def cosim_master(pytestconfig) -> str:
    """The master selected with ``--cosim-master`` ("fmpy" or "libcosim")."""
    return pytestconfig.getoption("--cosim-master")


@pytest.fixture(scope="session")
def cosim_artifacts(pytestconfig, tmp_path_factory) -> Path:
    """Folder of the session's run results and failure plots (``--cosim-artifacts``)."""
    from .testing import set_artifact_dir

    option = pytestconfig.getoption("--cosim-artifacts")
    folder = Path(option).resolve() if option else tmp_path_factory.getbasetemp() / "cosim"
    folder.mkdir(parents=True, exist_ok=True)
    set_artifact_dir(folder)
    return folder


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_")[:80] or "run"


def _resolve(scenario, test_dir: Path):
    """A relative scenario path next to the test file if it is there, else as given."""
    if isinstance(scenario, (str, Path)) and not Path(scenario).is_absolute() and (test_dir / scenario).exists():
        return (test_dir / scenario).resolve()
    return scenario


@pytest.fixture
def cosim_run(request, pytestconfig, cosim_master, cosim_artifacts):
    """``cosim_run(scenario, overrides=None, **options) -> Run``, each distinct run once per session.

    Options are those of :func:`drc_cosim.api.run` (``fmu_dir`` and ``master`` default to the
    command-line options). A run that does not complete fails the test.
    """
    cache = pytestconfig.stash[_CACHE_KEY]
    test_dir = Path(str(request.path)).parent

    def run(scenario, overrides=None, **options):
        from .api import run as run_scenario

        scenario = _resolve(scenario, test_dir)
        options.setdefault("master", cosim_master)
        options.setdefault("fmu_dir", pytestconfig.getoption("--cosim-fmu-dir"))
        options.setdefault("isolate", pytestconfig.getoption("--cosim-isolate"))
        table = isinstance(scenario, dict)
        key = json.dumps([scenario if table else str(scenario), overrides, options], sort_keys=True, default=str)
        if key not in cache:
            from .libcosim_run import NotSupportedError

            label = scenario.get("name", "table") if table else Path(str(scenario)).stem
            folder = cosim_artifacts / f"{len(cache):03d}-{_slug(label)}"
            try:
                cache[key] = run_scenario(scenario, overrides, output=folder, **options)
            except NotSupportedError as e:
                cache[key] = e
        res = cache[key]
        if isinstance(res, Exception):
            pytest.skip(f"not on the {options['master']} master: {res}")
        if not res.completed:
            pytest.fail(f"{res.name} ({res.master}) did not complete: {res.failure}; results: {res.csv}",
                        pytrace=False)
        return res

    return run


@pytest.fixture
def cosim_reference(request, pytestconfig):
    """``cosim_reference(name="reference") -> Path`` of a reference folder (see ``--cosim-reference-root``)."""
    root = pytestconfig.getoption("--cosim-reference-root")
    base = Path(root) if root else Path(str(request.path)).parent

    def folder(name: str = "reference") -> Path:
        return (base / name).resolve()

    return folder
