"""The FlexibleFourBar FMU, run the way importers run it: fmpy CLI and FMU2Slave, in subprocesses."""

import csv
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from helpers import FMU_PRELUDE, PROJECT, fmpy_cli, run_json

EXAMPLE = PROJECT / "fmus" / "examples" / "q_ref_step.csv"
ERROR = 3   # fmi2Error (drc_fmu/fmi/glue.py: statuses)


@pytest.fixture(scope="module")
def fmu(fmu_dir):
    path = fmu_dir / "FlexibleFourBar.fmu"
    assert path.exists()
    return path


DRIVER = FMU_PRELUDE + """
f = new("plant")
out = {{}}
{body}
print(json.dumps(out))
"""


def drive(fmu, body):
    return run_json(DRIVER.format(fmu=fmu, body=body))


def test_validates_and_declares_units(fmu):
    proc = fmpy_cli("validate", str(fmu))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    real = {sv.get("name"): sv.find("Real") for sv in root.iter("ScalarVariable")}
    expected = {"q_ref": "rad", "torque_disturbance": "N.m", "q": "rad", "qd": "rad/s", "strain_crank": "1",
                "strain_follower": "1", "strain_coupler": "1", "motor_torque": "N.m", "follower_angle": "rad",
                "EI": "N.m2", "Kpv": "N.m.s/rad", "gravity": "m/s2", "integration_step": "s"}
    for name, unit in expected.items():
        assert real[name].get("unit") == unit, name
    names = {sv.get("name") for sv in root.iter("ScalarVariable")}
    assert {"elements_crank", "elements_coupler", "elements_follower", "encoder_lines", "model", "q0", "q_e",
            "payload_mass", "ripple_amplitude", "ripple_periods", "Kpp", "Tiv", "T_current", "T_ff",
            "torque_limit"} <= names


def test_fmpy_cli_runs_the_example_reference(fmu, tmp_path):
    result = tmp_path / "out.csv"
    proc = fmpy_cli("simulate", str(fmu), "--input-file", str(EXAMPLE), "--output-file", str(result))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open(result) as handle:
        rows = list(csv.DictReader(handle))
    t = np.array([float(r["time"]) for r in rows])
    q = np.array([float(r["q"]) for r in rows])
    strain = np.array([float(r["strain_crank"]) for r in rows])
    assert t[-1] == pytest.approx(2.5)  # the default experiment: the whole maneuver
    assert q[0] == pytest.approx(0.0, abs=1e-12) and q[-1] == pytest.approx(0.7, abs=2e-3)
    assert np.ptp(strain[t < 0.5]) < 1e-9 < np.ptp(strain)  # still before the motion, strained during it


def test_holds_still_and_state_roll_back(fmu):
    out = drive(fmu, """
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.setReal([vr["q0"], vr["q_ref"]], [0.3, 0.3])
f.exitInitializationMode()
start = get(f, ["strain_crank", "strain_follower", "strain_coupler", "q"])
worst = 0.0
for k in range(500):
    f.doStep(k * 1e-3, 1e-3)
    now = get(f, ["strain_crank", "strain_follower", "strain_coupler", "q"])
    worst = max(worst, max(abs(a - b) for a, b in zip(now, start)))
out["drift"] = worst
state = f.getFMUstate()
f.setReal([vr["q_ref"]], [0.32])
first = []
for k in range(50):
    f.doStep(0.5 + k * 1e-3, 1e-3); first.append(get(f, ["strain_crank"])[0])
f.setFMUstate(state)
f.setReal([vr["q_ref"]], [0.32])
again = []
for k in range(50):
    f.doStep(0.5 + k * 1e-3, 1e-3); again.append(get(f, ["strain_crank"])[0])
out["same"] = first == again
out["moved"] = max(first) - min(first)
""")
    assert out["drift"] < 1e-9
    assert out["same"] and out["moved"] > 1e-7


def test_an_unset_reference_holds_the_initial_angle(fmu):
    """Setting only q0: the reference input starts at q0 (not at its declared start 0), so the crank stays."""
    out = drive(fmu, """
init(f, {"q0": 0.3})
out["q_ref"] = get(f, ["q_ref"])[0]
rows = run(f, 0.0, 300, 1e-3, ["q", "strain_crank"])
out["q_span"] = [min(r[0] for r in rows), max(r[0] for r in rows)]
""")
    assert out["q_ref"] == 0.3
    assert out["q_span"][0] == pytest.approx(0.3, abs=1e-9) and out["q_span"][1] == pytest.approx(0.3, abs=1e-9)


@pytest.mark.parametrize("setting, name", [
    ('f.setReal([vr["coupler"]], [0.1])', "coupler"),
    ('f.setReal([vr["mass_B"]], [-0.1])', "mass_B"),
    ('f.setReal([vr["EI"]], [-20.0])', "EI"),
    ('f.setReal([vr["integration_step"]], [0.0])', "integration_step"),
])
def test_bad_parameters_are_refused_with_a_message_naming_them(fmu, setting, name):
    out = drive(fmu, f"""
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
out["set"] = call(lambda: {setting})
out["exit"] = call(lambda: f.exitInitializationMode())
out["step"] = call(lambda: f.doStep(0.0, 1e-3))
out["q"] = get(f, ["q"])[0]
""")
    messages = out["set"][1] + out["exit"][1] + out["step"][1]
    assert any(name in m for m in messages), messages
    assert out["step"][0] == ERROR
    assert np.isfinite(out["q"])


@pytest.mark.parametrize("value", ["float('nan')", "float('inf')"])
def test_non_finite_reference_is_refused(fmu, value):
    out = drive(fmu, f"""
f.setupExperiment(startTime=0.0)
f.enterInitializationMode()
f.exitInitializationMode()
f.doStep(0.0, 1e-3)
out["set"] = call(lambda: f.setReal([vr["q_ref"]], [{value}]))
out["step"] = call(lambda: f.doStep(1e-3, 1e-3))
out["zero_step"] = call(lambda: f.doStep(1e-3, 0.0))
out["outputs"] = get(f, ["q", "strain_crank"])
""")
    assert any("q_ref" in m for m in out["set"][1]), out["set"]
    assert out["step"][0] == ERROR and out["zero_step"][0] == ERROR
    assert np.all(np.isfinite(out["outputs"]))
