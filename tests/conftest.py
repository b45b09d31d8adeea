"""Session fixtures shared by the whole suite: the FMUs, built once per test run.

Under pytest-xdist (``-n 2``, the command `.ci/run` runs) every worker is a session of its own;
the session fixtures that build something build it once per run, in the run's shared base
folder, under a file lock (:func:`once_per_run`), and the other workers use what the first one
built.
"""

import fcntl
import json
import os
import sys
from pathlib import Path

import pytest

# Python's default bytecode caching for the test run, whatever the environment says: the suite starts some
# hundred interpreters (FMU instances, CLI runs, README steps, pytest in subprocesses) and with
# PYTHONDONTWRITEBYTECODE set each one recompiles every module it imports from source and each pytest
# process re-rewrites the asserts of every test module (collection alone 10.6 s CPU without caches, 5.3 s
# with them). The workers and every subprocess inherit the environment set here.
if os.environ.pop("PYTHONDONTWRITEBYTECODE", None) is not None:
    sys.dont_write_bytecode = False

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tests import helpers

# --suite-record PATH: every test's wall and CPU seconds, the record the README's slowest-tests table quotes
# and the order the files run in under xdist (longest first, by that record)
from suite_record import (pytest_addoption, pytest_collection_modifyitems,  # noqa: E402,F401 (hooks)
                          pytest_configure, pytest_runtest_call, pytest_runtest_makereport, pytest_runtest_setup,
                          pytest_runtest_teardown, pytest_sessionfinish)


def once_per_run(request, name: str, make) -> Path:
    """``make(folder)`` run once per test run, whatever the number of xdist workers; returns `folder`.

    The first worker to take the lock makes `folder` (a failure is recorded, and every worker
    fails with it: a broken build is never retried quietly by the next one); the others wait on
    the lock and reuse it.
    """
    tmp_path_factory = request.getfixturevalue("tmp_path_factory")
    if not hasattr(request.config, "workerinput"):  # no xdist worker: this session is the run
        folder = tmp_path_factory.mktemp(name)
        make(folder)
        return folder
    root = tmp_path_factory.getbasetemp().parent   # shared by the workers of this run
    folder, done = root / name, root / f"{name}.done"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            folder.mkdir(exist_ok=True)
            try:
                make(folder)
                done.write_text(json.dumps({"error": None}))
            except BaseException as exc:
                done.write_text(json.dumps({"error": f"{type(exc).__name__}: {exc}"}))
                raise
        error = json.loads(done.read_text())["error"]
    if error:
        pytest.fail(f"{name} failed in another worker of this run: {error}")
    return folder


@pytest.fixture(scope="session")
def fmu_dir(request) -> Path:
    """Every FMU the project registers (drc_fmu.fmi.build.FMUS), freshly built once per test run.

    Exactly what ``drc-cosim build`` writes. Tests only read these files (each unzips or copies
    what it changes). A registered FMU that cannot be built (its script renamed, a build error)
    fails every test that needs an FMU, with the reason: nothing the project builds is ever
    skipped for being missing.
    """
    from drc_fmu.fmi.build import FMUS, build

    def make(out: Path) -> None:
        try:
            built = build(list(FMUS), out=out, force=True, quiet=True)
        except Exception as exc:
            pytest.fail(f"building the FMUs {', '.join(FMUS)} failed: {type(exc).__name__}: {exc}", pytrace=True)
        missing = [name for name in FMUS if not (out / f"{name}.fmu").is_file()]
        assert not missing, f"the build reported {built} but did not write {', '.join(missing)} into {out}"

    return once_per_run(request, "fmus", make)


@pytest.fixture(scope="session")
def drc_fmu_file(fmu_dir) -> Path:
    """The DRC FMU of `fmu_dir` (``drc-cosim build``'s, built by `drc_fmu.fmi.native_build`)."""
    return fmu_dir / "DelayedReferenceControl.fmu"


@pytest.fixture(scope="session")
def export_cache(fmu_dir) -> Path:
    """Folder of the compiled export library (drc_fmu.fmi.export) that building `fmu_dir` filled.

    Tests that build their own pythonfmu FMUs (`drc_fmu.fmi.build.build_pythonfmu`) pass it as
    ``cache``, so the library (about 1 s of cc) is compiled once per session.
    """
    return fmu_dir / ".build"


@pytest.fixture(scope="session")
def tiny_study(request) -> Path:
    """Folder of the tiny comparison study (17 closed-loop runs on a two-worker Dask LocalCluster), run
    once per test run: ``drc_fmu.study.compare.run_study("tiny", folder, workers=2)``, the call behind
    ``drc-cosim compare -o folder --study tiny``.

    Its runs are deterministic, and ``runs.jsonl`` is resumed by the next call on the same study, so
    tests/test_study.py checks these runs' numbers and tests/test_readme_commands.py runs the README's
    ``drc-cosim compare`` on a copy of this ``runs.jsonl``: the command, its analysis, tables and
    figures run there, the 17 simulations once. ``result.json`` holds what ``run_study`` returned
    (the counts and the selection). Tests only read the folder (each copies what it changes).
    """
    def make(out: Path) -> None:
        from drc_fmu.study.compare import run_study

        result = run_study("tiny", out, workers=2, quiet=True)
        (out / "result.json").write_text(json.dumps({k: result[k] for k in ("runs", "ran", "failed", "selected")},
                                                    default=str), encoding="utf-8")

    return once_per_run(request, "tiny_study", make)
