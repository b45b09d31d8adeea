"""The pytest plugin as a user's suite meets it: a test file in a fresh pytest process, the
plugin loaded from the installed entry point, the tests' integrator FMU (see test_master.py)."""

import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "fmus"))
from build_test_fmus import build as build_test_fmus  # noqa: E402

pytestmark = pytest.mark.fmu  # builds an FMU, runs pytest in subprocesses

SUITE = '''
SEEN = []

def test_first_use_runs(cosim_run):
    SEEN.append(cosim_run("loop.toml"))
    assert SEEN[0].completed and len(SEEN[0]) == 11

def test_the_same_run_is_cached_and_another_is_not(cosim_run):
    assert cosim_run("loop.toml") is SEEN[0]
    assert cosim_run("loop.toml", {"stop_time": 0.5}) is not SEEN[0]

def test_gauss_seidel(cosim_run):
    assert cosim_run("loop.toml", {"algorithm": "gauss-seidel"}).completed

def test_a_run_that_stops(cosim_run):
    cosim_run("loop.toml", {"components": {"B": {"start": {"fail_time": 0.45}}}})
'''


@pytest.fixture(scope="module")
def suite(tmp_path_factory, export_cache) -> Path:
    folder = tmp_path_factory.mktemp("user_suite")
    fmu = build_test_fmus(folder / "fmus", export_cache)["CosimTestIntegrator"]
    (folder / "loop.toml").write_text(textwrap.dedent(f'''
        name = "loop"
        step = 0.1
        stop_time = 1.0
        record = ["A.y", "B.y"]
        [components.A]
        fmu = "{fmu.as_posix()}"
        start = {{ gain = -1.0, x0 = 1.0 }}
        [components.B]
        fmu = "{fmu.as_posix()}"
        start = {{ gain = 1.0, x0 = 0.5 }}
        [connections]
        "A.y" = "B.u"
        "B.y" = "A.u"
        '''))
    (folder / "test_user.py").write_text(SUITE)
    return folder


def pytest_in(folder: Path, *args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", str(folder), *args],
                          cwd=folder, capture_output=True, text=True, timeout=300)


def test_runs_are_cached_per_session_and_a_stopped_run_fails_its_test(suite, tmp_path):
    proc = pytest_in(suite, f"--cosim-artifacts={tmp_path}")
    assert proc.returncode == 1 and re.search(r"\b1 failed, 3 passed\b", proc.stdout), proc.stdout + proc.stderr
    assert re.search(r"loop \(fmpy\) did not complete: stopped at t = 0.5 s \(step 5\) in component 'B', "
                     r"fmi2DoStep: discard", proc.stdout), proc.stdout
    runs = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert len(runs) == 4 and all((tmp_path / r / "loop.csv").is_file() for r in runs)  # 4 distinct runs, once each


def test_a_scenario_the_master_cannot_run_is_skipped_with_the_reason(suite, tmp_path):
    proc = pytest_in(suite, f"--cosim-artifacts={tmp_path}", "--cosim-master=libcosim", "-k", "not stops")
    assert proc.returncode == 0 and re.search(r"\b2 passed, 1 skipped\b", proc.stdout), proc.stdout + proc.stderr
    assert "not on the libcosim master: libcosim's fixed-step algorithm exchanges values Jacobi-style" in proc.stdout
