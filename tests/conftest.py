"""Session fixtures shared by the whole suite: the FMUs, built once per test run.

Under pytest-xdist (``-n 2``, the command `.ci/run` runs) every worker is a session of its own;
the session fixtures that build something build it once per run, in the run's shared base
folder, under a file lock (:func:`once_per_run`), and the other workers use what the first one
built.
"""

import fcntl
import json
import os
import re
import shutil
import subprocess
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
from helpers import README_COMPARE, README_PAPER  # noqa: E402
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


def _readme_command(folder: Path, fmu_dir: Path | None, command: str, name: str) -> None:
    """Run `command` (a README command) with bash in `folder` as a user runs it there: the session's FMUs in
    ``./fmus`` when `fmu_dir` is given (up to date, so nothing is built), an empty preset folder of its own,
    no FMU folder from the environment; what it prints is kept in ``<name>.stdout``; a non-zero exit fails."""
    if fmu_dir is not None:
        (folder / "fmus").mkdir(exist_ok=True)
        for fmu in fmu_dir.glob("*.fmu"):
            shutil.copy2(fmu, folder / "fmus" / fmu.name)
    env = {k: v for k, v in os.environ.items() if k != "DRC_COSIM_FMU_DIR"}
    env.update(MPLBACKEND="Agg", DRC_COSIM_PRESETS=str(folder / ".presets"))
    proc = subprocess.run(["bash", "-c", command], cwd=folder, env=env, capture_output=True, text=True, timeout=1800)
    (folder / f"{name}.stdout").write_text(proc.stdout, encoding="utf-8")
    assert proc.returncode == 0, f"{command} exited {proc.returncode}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"


@pytest.fixture(scope="session")
def paper_job(request, fmu_dir) -> Path:
    """Folder in which the README's paper job ran once per test run: :data:`README_PAPER` from a folder
    whose ``fmus/`` holds the session's FMUs, as a user runs it after ``drc-cosim build``.

    ``results/paper`` holds what the job wrote, ``paper.stdout`` what it printed. The job is deterministic
    (about 20 s of CPU): tests/test_paper_cosim.py checks its files against its own CSVs, and
    tests/test_readme_commands.py's step for the same command takes a copy of them (the markers of README.md
    and docs/reproduction.md then check their numbers) instead of running it a second time. Tests only read
    the folder (each copies what it changes).
    """
    return once_per_run(request, "paper_job", lambda out: _readme_command(out, fmu_dir, README_PAPER, "paper"))


@pytest.fixture(scope="session")
def tiny_study(request) -> Path:
    """Folder of the tiny comparison study (17 closed-loop runs on a two-worker Dask LocalCluster, the
    analysis, its tables and figures drawn on the workers), run once per test run by the README's command
    :data:`README_COMPARE` (``drc_fmu.study.compare.run_study("tiny", ...)`` behind it) from an empty folder.

    Its runs are deterministic, and ``runs.jsonl`` is resumed by the next call on the same study, so
    tests/test_study.py checks these runs' numbers and resumes copies of them, and
    tests/test_readme_commands.py's step for the same command takes a copy of this folder instead of
    running it a second time. ``result.json`` (beside the folder) holds what the command reported: the
    counts, from its first line, and the selection, from ``summary.json``. Tests only read the folder
    (each copies what it changes).
    """
    def make(out: Path) -> None:
        _readme_command(out, None, README_COMPARE, "compare")
        first = (out / "compare.stdout").read_text(encoding="utf-8").splitlines()[0]
        m = re.match(r"compare: (\d+) runs \((\d+) failed\); this call ran (\d+) ", first)
        assert m, f"{README_COMPARE}: unexpected first line {first!r}"
        summary = json.loads((out / "out" / "study" / "summary.json").read_text(encoding="utf-8"))
        (out / "result.json").write_text(json.dumps({"runs": int(m[1]), "failed": int(m[2]), "ran": int(m[3]),
                                                     "selected": summary["selected"]}), encoding="utf-8")

    return once_per_run(request, "tiny_study", make) / "out" / "study"
