"""The generic C host (tests/hosts/fmi2_host.c) checked on the empty C FMU of the benchmarks.

These tests pin what the host promises in its header comment (input interpolation, recording,
cycles, exit codes, the logger), so that a failure in an FMU's test can be trusted to be the
FMU's. The empty FMU stores its inputs (VR 0, 1) and returns them by fmi2GetReal.
"""

import importlib.util
import subprocess
from pathlib import Path

import numpy as np
import pytest

from hosts import EXIT_FMU_STATUS, EXIT_LOAD, EXIT_OK, EXIT_USAGE, compile_host, read_model, \
    run_host, unzip

_spec = importlib.util.spec_from_file_location(
    "empty_fmu_build", Path(__file__).resolve().parents[1] / "benchmarks" / "empty_fmu" / "build.py")
empty_build = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(empty_build)

pytestmark = pytest.mark.fmu


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    return compile_host(tmp_path_factory.mktemp("host"))


@pytest.fixture(scope="module")
def empty_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("empty")
    return unzip(empty_build.build(out), out / "unzipped")


def test_read_model_names_and_value_references(empty_dir):
    model = read_model(empty_dir)
    assert (model.model_identifier, model.vr("u2"), model.vr("y5")) == ("Empty", 1, 6)
    with pytest.raises(KeyError, match="known"):
        model.vr("u3")


def test_inputs_are_interpolated_linearly_and_held_after_the_table(host, empty_dir):
    # the value set before doStep(t) is what the FMU returns after that step, at t + h
    run = run_host(host, empty_dir, inputs={"time": [0.0, 0.01], "u1": [0.0, 1.0], "u2": [5.0, 5.0]},
                   record=["u1", "u2"], stop=0.02, step=0.004)
    assert run.returncode == EXIT_OK, run.stderr
    t = run.outputs["time"]
    assert t[-1] == 0.02 and len(t) == 6            # 5 steps of 4 ms
    set_at = np.clip(t[:-1], 0.0, 0.01) / 0.01
    np.testing.assert_allclose(run.outputs["u1"][1:], set_at, rtol=0, atol=1e-15)
    assert np.all(run.outputs["u2"][1:] == 5.0)


def test_last_step_is_shortened_to_land_on_the_stop_time(host, empty_dir):
    run = run_host(host, empty_dir, record=["y1"], stop=0.0105, step=0.001)
    assert run.returncode == EXIT_OK and run.outputs["time"][-1] == 0.0105
    assert len(run.outputs["time"]) == 12


def test_many_cycles_in_one_process(host, empty_dir):
    run = run_host(host, empty_dir, inputs={"time": [0.0, 1.0], "u1": [0.0, 1.0], "u2": [0, 0]},
                   record=["u1"], stop=0.1, cycles=200)
    assert run.returncode == EXIT_OK, run.stderr


def test_refused_start_value_exits_2_and_names_the_call(host, empty_dir):
    # the empty FMU refuses fmi2SetReal on an output
    run = run_host(host, empty_dir, start_values={"y1": 1.0})
    assert run.returncode == EXIT_FMU_STATUS
    assert "fmi2SetReal (start value) returned fmi2Error" in run.stderr


def test_unsupported_state_is_reported_not_ignored(host, empty_dir):
    run = run_host(host, empty_dir, record=["y1"], stop=0.01, replay=0.005)
    assert run.returncode == EXIT_FMU_STATUS and "fmi2GetFMUstate returned fmi2Error" in run.stderr


def test_bad_command_line_and_missing_binary(host, empty_dir, tmp_path):
    model = read_model(empty_dir)
    bad = subprocess.run([str(host), str(empty_dir), "Empty", model.guid, "--step", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == EXIT_USAGE and "--step must be > 0" in bad.stderr
    missing = subprocess.run([str(host), str(tmp_path), "Empty", model.guid],
                             capture_output=True, text=True)
    assert missing.returncode == EXIT_LOAD and "dlopen failed" in missing.stderr
