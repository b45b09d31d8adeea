"""The FMUs are self-contained: each runs from the fmpy command line in a fresh virtual
environment that has only fmpy and the numeric packages the FMU itself declares in
resources/requirements.txt (this project, pythonfmu and drc_fmu are not installed there).

The venv is built once per test session (about 15-20 s with a warm pip cache). Results
in the clean venv are compared with the project's own Python API run in this process,
so the test fails if the FMU carried different code, or none.
"""

import csv
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from helpers import fmpy_cli_command

MODELS = ("DelayedReferenceControl", "FlexibleFourBar")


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


def built(fmu_dir, name):
    path = fmu_dir / f"{name}.fmu"
    if not path.exists():
        pytest.skip(f"{name}.fmu is not built (its script is missing)")
    return path


@pytest.fixture(scope="session")
def clean_python(tmp_path_factory, fmu_dir):
    """Interpreter of a fresh venv with fmpy and the union of the FMUs' declared requirements."""
    import fmpy

    reqs = sorted({r for name in MODELS if (fmu_dir / f"{name}.fmu").exists()
                   for r in requirements(fmu_dir / f"{name}.fmu")})
    venv = tmp_path_factory.mktemp("clean_venv")
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, env=clean_env(), cwd=venv)
    python = venv / "bin" / "python"
    proc = subprocess.run([str(python), "-m", "pip", "install", "-q", f"fmpy=={fmpy.__version__}", *reqs],
                          capture_output=True, text=True, env=clean_env(), cwd=venv, timeout=900)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return python


def run_clean(python, *args, cwd, timeout=600):
    proc = subprocess.run([str(python), *args], capture_output=True, text=True, env=clean_env(), cwd=cwd,
                          timeout=timeout)
    return proc


def read_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = [h.strip('"') for h in rows[0]]
    data = np.array([[float(x) for x in row] for row in rows[1:]])
    return {name: data[:, i] for i, name in enumerate(header)}


def write_csv(path, columns: dict):
    names = list(columns)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names)
        for row in zip(*columns.values()):
            w.writerow([repr(float(x)) for x in row])


# ------------------------------------------------------------------------------------ the venv


def test_clean_venv_has_neither_the_project_nor_pythonfmu(clean_python, tmp_path):
    for module in ("drc_fmu", "cosim", "pythonfmu"):
        proc = run_clean(clean_python, "-c", f"import {module}", cwd=tmp_path)
        assert proc.returncode != 0 and "ModuleNotFoundError" in proc.stderr, (module, proc.stderr)
    proc = run_clean(clean_python, "-c", "import fmpy, numpy, scipy; print(fmpy.__file__)", cwd=tmp_path)
    assert proc.returncode == 0 and str(clean_python.parent.parent) in proc.stdout, proc.stderr


@pytest.mark.parametrize("name", MODELS)
def test_fmu_carries_what_it_needs(fmu_dir, name):
    fmu = built(fmu_dir, name)
    with zipfile.ZipFile(fmu) as z:
        names = set(z.namelist())
        md = ET.fromstring(z.read("modelDescription.xml"))
    assert "documentation/index.html" in names
    from drc_fmu.fmi.build import embedded_package_name

    assert {f"resources/{embedded_package_name(name)}/__init__.py", "resources/pythonfmu/fmi2slave.py"} <= names
    assert not any(n.startswith("resources/drc_fmu/") for n in names)  # never shadows an importer's drc_fmu
    assert {r.split(">")[0].split("=")[0] for r in requirements(fmu)} >= {"numpy", "scipy"}
    assert md.find("CoSimulation").get("needsExecutionTool") == "false"


# ------------------------------------------------------------------------------------- the DRC

# breakpoints of a piecewise-linear strain record [s], [1]: linear interpolation by fmpy's
# input reader is then exact at every communication point
BREAKS = [0.0, 0.5, 0.7, 0.9, 1.1, 1.4, 2.5]
CRANK = [0.0, 0.0, 3e-4, -2e-4, 1e-4, 0.0, 0.0]


def strains_at(t):
    eps_c = np.interp(t, BREAKS, CRANK)
    return eps_c, -0.4 * eps_c


def test_drc_in_clean_venv_matches_the_python_controller(clean_python, fmu_dir, tmp_path):
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl, simulate

    fmu = built(fmu_dir, "DelayedReferenceControl")
    h, stop = 1e-3, 2.5
    t_in = np.array(BREAKS)
    write_csv(tmp_path / "strains.csv", {"time": t_in, "strain_crank": CRANK,
                                         "strain_follower": [-0.4 * x for x in CRANK]})
    proc = run_clean(*fmpy_cli_command(clean_python, "simulate", str(fmu), "--input-file", "strains.csv",
                     "--stop-time", str(stop), "--output-interval", str(h), "--output-file", "out.csv"),
                     cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = read_csv(tmp_path / "out.csv")
    t = out["time"]
    assert len(t) == round(stop / h) + 1 and t[-1] == pytest.approx(stop)

    params = parameter_set("b")
    params.Omega = np.ones(len(params.M_ER))
    ref = simulate(DelayedReferenceControl(params), t, np.column_stack(strains_at(t[:-1])))
    for i, name in enumerate(("q_ref", "qd_ref", "tau", "l", "beta")):
        np.testing.assert_allclose(out[name], ref[:, i], rtol=1e-9, atol=1e-12, err_msg=name)
    # the record made the DRC act, and the delayed reference still ends on the planned target
    assert np.max(np.abs(out["tau"])) > 1e-3
    assert out["q_ref"][-1] == pytest.approx(params.q_end, abs=1e-6)


# ----------------------------------------------------------------------------------- the plant

Q_BREAKS = [0.0, 0.2, 0.5, 1.5]
Q_REF = [0.0, 0.0, 0.1, 0.1]


def test_plant_in_clean_venv_matches_the_python_plant(clean_python, fmu_dir, tmp_path):
    from drc_fmu.plant.model import Plant

    fmu = built(fmu_dir, "FlexibleFourBar")
    h, stop = 1e-3, 1.5
    write_csv(tmp_path / "q_ref.csv", {"time": Q_BREAKS, "q_ref": Q_REF})
    proc = run_clean(*fmpy_cli_command(clean_python, "simulate", str(fmu), "--input-file", "q_ref.csv",
                     "--stop-time", str(stop), "--output-interval", str(h), "--output-file", "out.csv"),
                     cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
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


def test_in_process_fmu_ignores_the_importers_drc_fmu(fmu_dir):
    """An importer that already loaded (here: sabotaged) its own drc_fmu does not change the FMU's code."""
    from helpers import run_json

    out = run_json(f"""
        import json
        import drc_fmu.control.motion
        drc_fmu.control.motion.MotionLaw.at = lambda self, l: (123.0, 0.0)      # the importer's copy, broken
        from fmpy import simulate_fmu
        res = simulate_fmu(r"{built(fmu_dir, 'DelayedReferenceControl')}", stop_time=1.0, output_interval=1e-3,
                           start_values={{"drc_enabled": False}}, output=["q_ref"])
        print(json.dumps([float(res["q_ref"][0]), float(res["q_ref"][-1])]))
    """)
    assert out[0] == 0.0 and 0.0 < out[1] < 0.7
