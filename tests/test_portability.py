"""The FMUs are self-contained: each runs from the fmpy command line in a fresh virtual
environment where this project, pythonfmu and drc_fmu are not installed.

- The DRC FMU is native C (`drc_fmu.fmi.native_build`): it carries its C sources and a Linux
  binary that links only the C library, no Python code and no requirements; it runs in a venv
  that has only fmpy (and fmpy's own dependencies).
- The plant FMU is a Python FMU (the C core's Python backend): it carries its code as an embedded
  package (with any compiled kernel prebuilt beside its module) and declares its numeric packages
  in resources/requirements.txt; it runs once those are installed too, and writes nothing outside
  its folder.

One venv per module (``pip install fmpy``, ~18 s with a warm pip cache); the plant's requirements
are added to it by the plant test's fixture, after the DRC tests (file order), so the DRC runs
beside fmpy alone. Results in the clean venv are compared with the project's own Python code run
in this process, so a test fails if an FMU carried different code, or none.
"""

import csv
import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from helpers import DRIVERS, fmpy_cli_command

pytestmark = pytest.mark.fmu

DRC, PLANT = "DelayedReferenceControl", "FlexibleFourBar"


def requirements(fmu: Path) -> list[str]:
    with zipfile.ZipFile(fmu) as z:
        text = z.read("resources/requirements.txt").decode()
    return [line.strip() for line in text.splitlines() if line.strip() and not line.startswith("#")]


def clean_env() -> dict:
    """This process's environment without anything that would put the project on sys.path."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV",
                                                           "PYTHONSTARTUP", "PYTHONUSERBASE")}
    env["PYTHONNOUSERSITE"] = "1"
    return env


def pip_install(python, *packages):
    """This process's pip installs into the venv of `python` (``--python``: the venv needs no pip of its
    own, and ensurepip costs 10 s). --no-compile: byte-compiling every installed module is about half of
    pip's CPU time; the interpreter compiles what the runs import."""
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-compile",
                           "--disable-pip-version-check", *packages],
                          capture_output=True, text=True, env=clean_env(), cwd=python.parent, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def fmpy_python(tmp_path_factory):
    """Interpreter of a fresh venv with this process's fmpy version and nothing else of ours."""
    import fmpy

    venv = tmp_path_factory.mktemp("clean_venv")
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, env=clean_env(), cwd=venv)
    python = venv / "bin" / "python"
    pip_install(python, f"fmpy=={fmpy.__version__}")
    return python


@pytest.fixture(scope="module")
def plant_python(fmpy_python, fmu_dir):
    """The same venv once the plant FMU's declared requirements are installed in it."""
    pip_install(fmpy_python, *requirements(fmu_dir / f"{PLANT}.fmu"))
    return fmpy_python


def run_clean(python, *args, cwd, timeout=600):
    return subprocess.run([str(python), *args], capture_output=True, text=True, env=clean_env(), cwd=cwd,
                          timeout=timeout)


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = [h.strip('"') for h in rows[0]]
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(header)}


def write_csv(path, columns: dict):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(list(columns))
        for row in zip(*columns.values()):
            w.writerow([repr(float(x)) for x in row])


def assert_not_importable(python, modules, cwd):
    for module in modules:
        proc = run_clean(python, "-c", f"import {module}", cwd=cwd)
        assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr, (module, proc.stderr)


# ------------------------------------------------------------------------------------ what they carry


def test_drc_fmu_carries_c_sources_and_a_binary_without_python(fmu_dir, tmp_path):
    fmu = fmu_dir / f"{DRC}.fmu"
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        md = ET.fromstring(z.read("modelDescription.xml"))
        z.extractall(tmp_path)
    assert {f"binaries/linux64/{DRC}.so", "documentation/index.html", "sources/fmi2_core.c"} <= names
    sources = {Path(n).name for n in names if n.startswith("sources/")}
    assert {s for s in sources if s.endswith(".c")} >= {"fmi2_core.c", "model.c", "drc_law.c"}
    # no Python anywhere, no resources to unpack, nothing to install
    assert not any(n.endswith((".py", ".pyc")) or n.startswith("resources/") for n in names), sorted(names)
    assert md.find("CoSimulation").get("needsExecutionTool") == "false"
    # every source the FMU lists in its model description is in the archive
    listed = {f.get("name") for f in md.iter("File")}
    assert listed and listed <= sources, (listed, sources)
    # the binary links the C library and the maths library only: no libpython, no libstdc++
    dynamic = subprocess.run(["readelf", "-d", str(tmp_path / "binaries" / "linux64" / f"{DRC}.so")],
                             capture_output=True, text=True, check=True).stdout
    needed = {line.split("[")[1].rstrip("]") for line in dynamic.splitlines() if "(NEEDED)" in line}
    assert needed and all(lib.startswith(("libc.so", "libm.so")) for lib in needed), needed


def test_plant_fmu_carries_its_package_and_requirements(fmu_dir):
    fmu = fmu_dir / f"{PLANT}.fmu"
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        md = ET.fromstring(z.read("modelDescription.xml"))
        package = z.read("resources/slavemodule.txt").decode().split(".")[0]
    assert package.startswith("drc_fmu_")
    assert {"documentation/index.html", f"resources/{package}/__init__.py",
            f"resources/{package}/plant/model.py", f"binaries/linux64/{PLANT}.so"} <= names
    assert not any(n.startswith("resources/pythonfmu/") for n in names)   # no pythonfmu at run time
    assert not any(n.startswith("resources/drc_fmu/") for n in names)  # never shadows an importer's drc_fmu
    assert {r.split(">")[0].split("=")[0] for r in requirements(fmu)} >= {"numpy", "scipy"}
    assert md.find("CoSimulation").get("needsExecutionTool") == "false"
    # a module with a compiled kernel travels with its C sources and its library prebuilt beside it
    import importlib

    from drc_fmu import native
    from drc_fmu.fmi.build import PACKAGE_DIR, kernel_modules, package_files

    files = package_files("drc_fmu.fmi.models.flexible_four_bar")
    kernels = kernel_modules({".".join(p.relative_to(PACKAGE_DIR.parent).with_suffix("").parts): p
                              for p in files if p.suffix == ".py"})
    for name in kernels:
        kernel = importlib.import_module(name)
        folder = Path(kernel.__file__).resolve().parent.relative_to(PACKAGE_DIR).as_posix()
        library = native.library_filename(kernel.STEM, kernel.SOURCES, kernel.FLAGS)
        assert f"resources/{package}/{folder}/{library}" in names, (library, sorted(names))
        for source in kernel.SOURCES:
            assert f"resources/{package}/{Path(source).resolve().relative_to(PACKAGE_DIR).as_posix()}" in names


# ------------------------------------------------------------------------------------------ the DRC

# breakpoints of a piecewise-linear strain record [s], [1]: linear interpolation by fmpy's
# input reader is then exact at every communication point
BREAKS = [0.0, 0.5, 0.7, 0.9, 1.1, 1.4, 2.5]
CRANK = [0.0, 0.0, 3e-4, -2e-4, 1e-4, 0.0, 0.0]
FOLLOWER_RATIO = -0.4


def test_drc_in_a_venv_with_only_fmpy_matches_the_python_controller(fmpy_python, fmu_dir, tmp_path):
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl, simulate
    from drc_fmu.control.parameters import from_start_values

    assert_not_importable(fmpy_python, ("drc_fmu", "drc_cosim", "pythonfmu", "scipy"), tmp_path)
    h, stop = 1e-3, 2.5
    changed = {"I_cut": 0.3, "psi": 2e-4}                  # start values away from the defaults
    write_csv(tmp_path / "strains.csv", {"time": BREAKS, "strain_crank": CRANK,
                                         "strain_follower": [FOLLOWER_RATIO * x for x in CRANK]})
    start = [str(x) for pair in changed.items() for x in pair]
    proc = run_clean(*fmpy_cli_command(fmpy_python, "simulate", str(fmu_dir / f"{DRC}.fmu"), "--input-file",
                     "strains.csv", "--start-values", *start, "--stop-time", str(stop), "--output-interval",
                     str(h), "--output-file", "out.csv"), cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = read_csv(tmp_path / "out.csv")
    t = out["time"]
    assert len(t) == round(stop / h) + 1 and t[-1] == pytest.approx(stop)

    # the FMU's defaults are controller "b" (drc_fmu.fmi.native_build.paper_parameters)
    params = from_start_values(parameter_set("b"), changed)
    controller = DelayedReferenceControl(params)
    eps = np.interp(t[:-1], BREAKS, CRANK)
    ref = simulate(controller, t, np.column_stack([eps, FOLLOWER_RATIO * eps]))
    for i, name in enumerate(controller.outputs):
        np.testing.assert_allclose(out[name], ref[:, i], rtol=1e-9, atol=1e-12, err_msg=name)
    # the record made the DRC act, and the delayed reference still ends on the planned target
    assert np.max(np.abs(out["tau"])) > 1e-3
    assert out["q_ref"][-1] == pytest.approx(params.q_end, abs=1e-6)


# ---------------------------------------------------------------------------------------- the plant

Q_BREAKS = [0.0, 0.2, 0.5, 1.5]
Q_REF = [0.0, 0.0, 0.1, 0.1]


def test_plant_in_a_venv_with_its_requirements_matches_the_python_plant(plant_python, fmu_dir, tmp_path):
    from drc_fmu.plant.model import Plant

    assert_not_importable(plant_python, ("drc_fmu", "drc_cosim", "pythonfmu"), tmp_path)
    h, stop = 1e-3, 1.5
    write_csv(tmp_path / "q_ref.csv", {"time": Q_BREAKS, "q_ref": Q_REF})
    # a user with an empty home: the FMU must not write (compile a kernel, cache anything) outside its folder
    home = tmp_path / "home"
    home.mkdir()
    env = {**clean_env(), "HOME": str(home), "XDG_CACHE_HOME": str(home / ".cache")}
    env.pop("DRC_COSIM_CACHE", None)
    proc = subprocess.run(fmpy_cli_command(plant_python, "simulate", str(fmu_dir / f"{PLANT}.fmu"), "--input-file",
                                           "q_ref.csv", "--stop-time", str(stop), "--output-interval", str(h),
                                           "--output-file", "out.csv"),
                          capture_output=True, text=True, env=env, cwd=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert not any(home.rglob("*")), sorted(home.rglob("*"))    # nothing cached, nothing compiled
    out = read_csv(tmp_path / "out.csv")
    t = out["time"]
    assert len(t) == round(stop / h) + 1

    plant = Plant()
    ref = [plant.output()] + [plant.step(tk, h, {"q_ref": float(np.interp(tk, Q_BREAKS, Q_REF))}) for tk in t[:-1]]
    # the same code on possibly another numpy build: equal up to the plant's Newton tolerance
    for name, tol in (("q", 1e-7), ("strain_crank", 1e-8), ("strain_follower", 1e-8), ("motor_torque", 1e-4)):
        np.testing.assert_allclose(out[name], [r[name] for r in ref], rtol=0, atol=tol, err_msg=name)
    # and the servo did its job: the crank followed the 0.1 rad ramp (0.33 rad/s) and is settling
    # there, 1 s later moving at under a tenth of the ramp speed
    assert out["q"][-1] == pytest.approx(0.1, abs=1e-3)
    assert abs(out["qd"][-1]) < 0.1 * 0.1 / 0.3


def test_in_process_plant_fmu_ignores_the_importers_drc_fmu(fmu_dir):
    """An importer that already loaded (here: sabotaged) its own drc_fmu does not change the FMU's code."""
    proc = subprocess.run([sys.executable, str(DRIVERS / "sabotaged_importer.py"), str(fmu_dir / f"{PLANT}.fmu"),
                           "--q-ref", "0.1", "--stop-time", "1.0"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["broken_calls"] == 0
    assert out["q_first"] == 0.0 and out["q_last"] == pytest.approx(0.1, abs=5e-3)
