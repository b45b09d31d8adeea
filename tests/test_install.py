"""Installed like any Python package: the wheel, in a fresh venv, runs the paper job and a user's CI folder
from an empty folder, and writes nothing into site-packages.

The wheel is built from a copy of the tracked files (nothing is written into the checkout), installed with
its dependencies from the package registries into a new venv (pip's own cache keeps that fast after the
first time), and used from an empty working folder with a fresh HOME, as a new user would:

    drc-cosim paper -o results/paper                                   # builds both FMUs into ./fmus
    drc-cosim reference record examples/ci/scenario.toml -o examples/ci/reference
    python -m pytest examples/ci -q                                    # the README's CI snippet

How compiled code reaches a user: the wheel carries C sources as package data, no binary. The DRC FMU and
the plant FMU's bridge are compiled when the FMUs are built (``drc-cosim build``, or the first ``paper``),
the plant kernel on first use into the per-user cache (``drc_fmu.native``); all need a C compiler, which
building the FMUs needs anyway, and one pure-Python wheel then serves every platform.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

pytestmark = [pytest.mark.fmu, pytest.mark.slow]  # builds a wheel, a venv, both FMUs; runs the paper job

REPO = Path(__file__).resolve().parents[1]
TIMEOUT = 1200


def _tracked() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    return [n for n in out.decode().split("\0") if n]


def _run(cmd, cwd, env, timeout=TIMEOUT) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, (f"{' '.join(map(str, cmd))} exited {proc.returncode} in {cwd}\n--- stdout\n"
                                  f"{proc.stdout[-4000:]}\n--- stderr\n{proc.stderr[-4000:]}")
    return proc


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Size and mtime of every file under `folder`, bytecode caches left out.

    ``__pycache__`` is the interpreter's: pytest rewrites the asserts of every module of a distribution that
    registers a pytest plugin (``drc_cosim.pytest_plugin``) and caches them as ``*-pytest-<version>.pyc``;
    nothing of the project is written there.
    """
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    src = tmp_path_factory.mktemp("src")
    for name in _tracked():
        if (REPO / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, src / name)
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), "."],
         src, os.environ.copy())
    (found,) = dist.glob("drc_cosim-*.whl")
    return found


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory):
    """(python of a fresh venv with the wheel installed, its site-packages, the environment to run in)."""
    root = tmp_path_factory.mktemp("venv")
    venv.create(root, with_pip=False)   # this process's pip installs into it (--python): ensurepip costs 10 s
    python = root / "bin" / "python"
    home = tmp_path_factory.mktemp("home")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV", "DRC_COSIM"))}
    env.update(HOME=str(home), PATH=f"{root / 'bin'}{os.pathsep}{env.get('PATH', '')}", MPLBACKEND="Agg",
               PIP_CACHE_DIR=os.environ.get("PIP_CACHE_DIR", str(Path.home() / ".cache" / "pip")),
               XDG_CACHE_HOME=str(home / ".cache"), XDG_DATA_HOME=str(home / ".local" / "share"))
    # --no-compile: byte-compiling every installed module (numpy, scipy, matplotlib, dask, ...) is half
    # the install's CPU time (50 s -> 25 s measured); the interpreter compiles what a run imports into
    # __pycache__, which _snapshot leaves out (the interpreter's, not the project's)
    _run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-compile",
          "--disable-pip-version-check", str(wheel), "pytest"], root, env)
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"], root, env)
                .stdout.strip())
    return python, site, env


def test_the_wheel_holds_the_two_packages_and_every_data_file(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"drc_cosim", "drc_fmu"}, f"top-level names in the wheel: {sorted(top)}"
    data = [n for n in _tracked() if n.split("/")[0] in top and not n.endswith(".py")]
    missing = [n for n in data if n not in names]
    assert data and not missing, f"tracked package files missing from the wheel: {missing}"
    assert not [n for n in names if n.endswith((".so", ".fmu", ".dll", ".dylib"))], "no binary in the wheel"


def test_paper_job_and_ci_folder_run_from_an_empty_folder_and_leave_site_packages_alone(installed, tmp_path):
    python, site, env = installed
    before = _snapshot(site)
    work = tmp_path / "user"
    work.mkdir()
    version = _run(["drc-cosim", "--version"], work, env).stdout.strip()
    assert version.startswith("drc-cosim ")
    # 2 s of each run instead of 4: the same job (build, five runs, metrics, figures); the numbers of the
    # full-length job are the README's, checked by tests/test_readme_commands.py
    _run(["drc-cosim", "paper", "-o", "results/paper", "--stop-time", "2", "--quiet"], work, env)
    for name in ("fmus/DelayedReferenceControl.fmu", "fmus/FlexibleFourBar.fmu", "results/paper/summary.md",
                 "results/paper/drc_tuned.csv", "results/paper/eigenvalues.md", "results/paper/fig4_crank_angle.png"):
        assert (work / name).is_file(), f"{name} not written in the working folder"
    summary = (work / "results/paper/summary.md").read_text(encoding="utf-8")
    assert summary.count("\n| ") >= 6, summary  # header + five runs
    # a bundled scenario, from the command line and from Python, finds the FMUs in ./fmus
    _run(["drc-cosim", "run", "paper_b", "--stop-time", "0.5", "-o", "out/b", "-q"], work, env)
    assert (work / "out/b/drc_b.csv").is_file()
    _run([python, "-c", "import drc_cosim; r = drc_cosim.run('paper_b', {'stop_time': 0.5}); assert r.completed"],
         work, env)
    # the README's CI snippet, on a copy of the folder a user copies
    shutil.copytree(REPO / "examples" / "ci", work / "examples" / "ci",
                    ignore=shutil.ignore_patterns("reference", "__pycache__", ".pytest_cache"))
    _run(["drc-cosim", "reference", "record", "examples/ci/scenario.toml", "-o", "examples/ci/reference"], work, env)
    _run(["drc-cosim", "reference", "compare", "examples/ci/scenario.toml", "examples/ci/reference"], work, env)
    tests = _run([python, "-m", "pytest", "examples/ci", "-q", "-p", "no:cacheprovider"], work, env)
    assert " passed" in tests.stdout and " failed" not in tests.stdout, tests.stdout
    after = _snapshot(site)
    changed = sorted(k for k in after if before.get(k) != after[k])
    assert not changed, f"written into site-packages: {changed[:20]}"
