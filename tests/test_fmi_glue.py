"""The shared FMI glue: statuses, log messages, call order, units, state, reset.

A probe FMU (tests/glue/glue_probe.py: y integrates gain * u) is built once and driven
in a subprocess through FMPy's FMU2Slave, the way an importer uses it (the scenarios:
tests/drivers/glue_scenarios.py).
"""

import xml.etree.ElementTree as ET
import zipfile

import pytest

from helpers import PROJECT, drive_scenario, fmpy_cli

pytestmark = pytest.mark.fmu

PROBE = PROJECT / "tests" / "glue" / "glue_probe.py"


@pytest.fixture(scope="module")
def probe_fmu(tmp_path_factory, export_cache):
    from drc_fmu.fmi.build import build_python_fmu

    out = tmp_path_factory.mktemp("probe") / "GlueProbe.fmu"
    return build_python_fmu(PROBE, out, cache=export_cache)


def drive(fmu, scenario):
    return drive_scenario("glue_scenarios", fmu, scenario)


def test_probe_validates_and_declares_units(probe_fmu):
    proc = fmpy_cli("validate", str(probe_fmu))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with zipfile.ZipFile(probe_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    units = {u.get("name") for u in root.iter("Unit")}
    assert {"rad", "rad/s", "kg", "1"} <= units
    real = {sv.get("name"): sv.find("Real") for sv in root.iter("ScalarVariable")}
    assert real["u"].get("unit") == "rad/s" and real["y"].get("unit") == "rad"
    assert real["gain"].get("min") is None  # open lower bound is not an inclusive FMI min
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"


def test_bad_values_are_rejected_logged_and_refuse_the_next_step(probe_fmu):
    out = drive(probe_fmu, "bad_values")
    status, messages = out["step_before_init"]
    assert status == 3 and "fmi2DoStep: not allowed in phase instantiated" in messages[0]
    status, messages = out["bad_gain"]
    assert status == 3 and "gain = -1 rejected: must be in (0, inf)" in messages[0]
    status, messages = out["refused_by_gain"]
    assert status == 3 and "not allowed in phase error" in messages[0]
    assert out["bad_mode"][0] == 3 and "mode = 'c' rejected: must be one of 'a', 'b'" in out["bad_mode"][1][0]
    assert out["good_mode"][0] == 0


def test_nan_input_refuses_step_keeps_outputs_and_recovers(probe_fmu):
    out = drive(probe_fmu, "nan_input")
    assert "u = nan rejected" in out["nan"][1][0]
    assert out["refused"][0] == 3
    assert out["y_after_refusal"] == pytest.approx(0.1)
    assert out["recovered"][0] == 0 and out["y_after_recovery"] == pytest.approx(0.2)
    assert out["zero_step"][0] == 3 and "communicationStepSize = 0 s rejected" in out["zero_step"][1][0]
    assert out["backwards"][0] == 3 and "backwards" in out["backwards"][1][0]
    assert out["after_terminate"][0] == 3 and "not allowed in phase terminated" in out["after_terminate"][1][0]


def test_state_rollback_serialization_and_reset(probe_fmu):
    out = drive(probe_fmu, "rollback")
    assert out["y_restored"] == pytest.approx(0.2)
    assert out["y_first"] == out["y_replayed"]  # bit-exact replay
    assert out["y_deserialized"] == pytest.approx(0.2)
    assert out["gain_after_reset"] == 1.0 and out["y_second_run"] == pytest.approx(0.1)


def test_setup_errors_are_logged_and_block_stepping(probe_fmu):
    out = drive(probe_fmu, "setup_error")
    assert out["exit"][0] == 3 and "w[1] too big" in out["exit"][1][0]
    assert out["step"][0] == 3 and "not allowed in phase error" in out["step"][1][0]


def test_state_restores_into_a_reset_instance_with_its_own_parameters(probe_fmu):
    out = drive(probe_fmu, "restore_into_reset")
    assert out["restore_fresh"][0] == 0 and out["step_after_restore"][0] == 0
    assert out["gain_restored"] == 2.0
    assert out["y_first"] == out["y_replayed"] == out["y_other_params"]   # 0.2 + 2 * 0.1, bit-exact


def test_long_runs_keep_stepping_on_the_masters_time_grid(probe_fmu):
    out = drive(probe_fmu, "long_run")
    assert out["statuses"] == [0]
    assert out["gap"][0] == 3
