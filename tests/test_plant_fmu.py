"""The FlexibleFourBar FMU, run the way importers run it: fmpy CLI and FMU2Slave, in subprocesses;
a user's own pytest file; a C host with no Python; reloads and exits as a third party does them.

Nothing here ends a process early or unzips once: the processes exit the way a user's would. The
counts over many runs (200 fmpy, 50 libcosim, 50 C host) are `benchmarks/abort_counts.py`; the
tests run a few representative ones.
"""

import csv
import json
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from helpers import DRIVERS, PROJECT, drive_scenario, drive_scenario_cases, fmpy_cli

pytestmark = pytest.mark.fmu

EXAMPLE = PROJECT / "fmus" / "examples" / "q_ref_step.csv"
ERROR = 3   # fmi2Error (drc_fmu/fmi/glue.py: statuses)


@pytest.fixture(scope="module")
def fmu(fmu_dir):
    path = fmu_dir / "FlexibleFourBar.fmu"
    assert path.exists()
    return path


def drive(fmu, scenario, **args):
    """A scenario of tests/drivers/plant_scenarios.py, in a fresh interpreter."""
    return drive_scenario("plant_scenarios", fmu, scenario, **args)


BAD_PARAMETERS = [("coupler", 0.1), ("mass_B", -0.1), ("EI", -20.0), ("integration_step", 0.0)]
NON_FINITE = ["nan", "inf"]
HUGE_STEPS = [(1e300, 1e-3), (1e-3, 1e-300), (2000.0, 1e-3)]
CASES = {"bad_parameter": [{"name": n, "value": v} for n, v in BAD_PARAMETERS],
         "non_finite_reference": [{"value": v} for v in NON_FINITE],
         "huge_step": [{"h": h, "integration_step": i} for h, i in HUGE_STEPS]}
"""The cases of each refusal scenario the parametrized tests below check: all cases of one scenario run in one
fresh interpreter (the start of an interpreter with fmpy, numpy and scipy is most of a case's time), each on an
FMU instance of its own from its own unzipped copy, one after the other, as a master retrying with other values
does; each scenario keeps its own interpreter."""


@pytest.fixture(scope="module")
def refusals(fmu):
    """scenario -> {case (JSON) -> result}, each scenario of `CASES` run on first use."""
    done = {}

    def result(scenario, **args):
        if scenario not in done:
            results = drive_scenario_cases("plant_scenarios", fmu, scenario, CASES[scenario])
            done[scenario] = {json.dumps(c, sort_keys=True): r for c, r in zip(CASES[scenario], results)}
        return done[scenario][json.dumps(args, sort_keys=True)]
    return result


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
    out = drive(fmu, "holds_still")
    assert out["drift"] < 1e-9
    assert out["same"] and out["moved"] > 1e-7


def test_an_unset_reference_is_its_declared_start_and_the_servo_follows_it(fmu):
    """Setting only q0 = 0.3: q_ref is an input like any other, its value the declared start (0 rad),
    reported by fmi2GetReal and followed by the servo from the first step (the FMU warns at initialization)."""
    out = drive(fmu, "unset_reference")
    assert out["q_ref"] == out["start"] == 0.0
    assert out["q_span"][1] <= 0.3 and out["q_span"][0] < 0.29
    assert any("q_ref = 0 rad differs from q0 = 0.3 rad" in m for m in out["warnings"]), out["warnings"]


@pytest.mark.parametrize("name, value", BAD_PARAMETERS)
def test_bad_parameters_are_refused_with_a_message_naming_them(refusals, name, value):
    out = refusals("bad_parameter", name=name, value=value)
    messages = out["set"][1] + out["exit"][1] + out["step"][1]
    assert any(name in m for m in messages), messages
    assert out["step"][0] == ERROR
    assert np.isfinite(out["q"])


@pytest.mark.parametrize("value", NON_FINITE)
def test_non_finite_reference_is_refused(refusals, value):
    out = refusals("non_finite_reference", value=value)
    assert any("q_ref" in m for m in out["set"][1]), out["set"]
    assert out["step"][0] == ERROR and out["zero_step"][0] == ERROR
    assert np.all(np.isfinite(out["outputs"]))


@pytest.mark.parametrize("h, integration_step", HUGE_STEPS)
def test_a_step_of_more_than_a_million_internal_steps_is_refused_at_once(refusals, h, integration_step):
    """A host's doStep(0, 1e300), or an integration_step of 1e-300 s (inside its declared range), would
    run for ages: refused with fmi2Error naming communicationStepSize, in well under a second."""
    out = refusals("huge_step", h=h, integration_step=integration_step)
    status, messages = out["step"]
    assert status == ERROR, out
    assert any("communicationStepSize" in m and "at most 1000000 per fmi2DoStep" in m for m in messages), messages
    assert out["seconds"] < 1.0 and np.isfinite(out["q"])


# ------------------------------------------------------------- third-party hosts


def test_user_style_pytest_file_passes_in_one_pytest_process(fmu):
    """tests/user_style: five tests each calling fmpy.simulate_fmu on the .fmu path, one process."""
    proc = subprocess.run([sys.executable, "-m", "pytest", "-o", "addopts=", "-p", "no:cacheprovider", "-q",
                           str(PROJECT / "tests" / "user_style")], cwd=PROJECT, capture_output=True, text=True,
                          timeout=600, env={**os.environ, "DRC_PLANT_FMU": str(fmu)})
    print(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "5 passed" in proc.stdout, proc.stdout


def test_twenty_simulate_fmu_calls_on_the_fmu_path_in_one_process(fmu):
    """Each call unzips into a new folder, loads the binary, frees it and deletes the folder."""
    proc = subprocess.run([sys.executable, str(DRIVERS / "plant_scenarios.py"), "reloads", str(fmu), "20"],
                          capture_output=True, text=True, timeout=600)
    print(f"{proc.stdout.count(' ok')} of 20 calls, exit {proc.returncode}")
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
    assert proc.stdout.count(" ok") == 20


def test_fmpy_cli_exits_0_every_time(fmu, tmp_path):
    """A few runs of the real `python -m fmpy simulate`; benchmarks/abort_counts.py does 200."""
    codes = [fmpy_cli("simulate", str(fmu), "--stop-time", "0.2", "--output-file", str(tmp_path / f"{k}.csv"))
             .returncode for k in range(5)]
    assert codes == [0] * 5


def test_libcosim_runner_exits_0_every_time(fmu_dir, tmp_path):
    """`python -m drc_cosim.libcosim_run paper_b` (both FMUs) as a user runs it; 50 runs in the benchmark."""
    codes = [subprocess.run([sys.executable, "-m", "drc_cosim.libcosim_run", "paper_b", "--fmu-dir", str(fmu_dir),
                             "--out", str(tmp_path / f"{k}.csv")], cwd=PROJECT, capture_output=True,
                            timeout=600).returncode for k in range(2)]
    assert codes == [0, 0]


def test_a_libcosimpy_script_frees_the_plant_at_interpreter_shutdown_quietly(fmu_dir):
    """tests/user_style/libcosim_user.py: both FMUs in a libcosimpy execution held by module globals,
    freed by libcosimpy's __del__ while Python shuts down (libcosim's log at INFO). The plant must
    free itself without a word (no "[FMI status=fatal] the Python interpreter has been finalized")
    and the process exit 0."""
    proc = subprocess.run([sys.executable, str(PROJECT / "tests" / "user_style" / "libcosim_user.py"),
                           str(fmu_dir / "DelayedReferenceControl.fmu"), str(fmu_dir / "FlexibleFourBar.fmu"), "0.8"],
                          cwd=PROJECT, capture_output=True, text=True, timeout=600)
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, output
    # the witness: the execution (and with it every FMU instance) was destroyed during shutdown
    assert "execution destroyed at interpreter shutdown: done" in proc.stderr, output
    assert "fatal" not in output.lower() and "[error]" not in output.lower() and "finalized" not in output, output
    q = float(proc.stdout.split("plant.q = ")[1].split()[0])
    assert q > 0.1, proc.stdout                       # the DRC's move (starts at 0.5 s) reached the plant


def _write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return path


@pytest.mark.parametrize("args, reason, call", [
    ("input", "q_ref = nan rejected: must be a finite number in [-2.7569, 2.7569]", "fmi2SetReal"),
    (("--start-values", "model", "nonlinar"),
     "model = 'nonlinar' rejected: must be one of 'nonlinear', 'linear'", "fmi2SetString"),
], ids=["nan-in-input-csv", "misspelt-enum"])
def test_fmpy_cli_on_bad_input_exits_1_with_the_reason_on_the_terminal(fmu, tmp_path, args, reason, call):
    """Without --debug-logging: the FMU's message on stdout (fmpy's logger), the failed call on stderr."""
    if args == "input":
        bad = _write_csv(tmp_path / "bad.csv", ["time", "q_ref"], [(0, 0), (0.05, 0.01), (0.1, "nan"), (0.2, 0)])
        args = ("--input-file", str(bad))
    proc = fmpy_cli("simulate", str(fmu), "--stop-time", "0.2", *args)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert f"[ERROR] {call}: {reason}" in proc.stdout, proc.stdout
    assert f"{call} failed with status 3 (error)" in proc.stderr, proc.stderr[-1000:]


def test_a_c_host_without_python_runs_the_plant_as_fmpy_does(fmu, tmp_path):
    """tests/hosts/fmi2_host: dlopen of the binary from a program with no Python in it (no preload)."""
    from hosts import EXIT_OK, compile_host, run_host, unzip

    host = compile_host(tmp_path)
    dynamic = subprocess.run(["readelf", "-d", str(host)], capture_output=True, text=True, check=True).stdout
    assert "libpython" not in dynamic
    unzipped = unzip(fmu, tmp_path / "unzipped")
    ramp = _write_csv(tmp_path / "ramp.csv", ["time", "q_ref"], [(0, 0), (0.1, 0), (0.3, 0.05), (0.5, 0.05)])
    watch = ["q", "strain_crank", "strain_follower"]
    assert "LD_PRELOAD" not in os.environ           # the binary brings its libpython itself
    run = run_host(host, unzipped, inputs=ramp, record=watch, stop=0.5, step=1e-3, cycles=3,
                   work_dir=tmp_path)
    assert run.returncode == EXIT_OK, run.stderr      # three cycles, each bit-identical to the first
    reference = tmp_path / "fmpy.csv"
    proc = fmpy_cli("simulate", str(fmu), "--input-file", str(ramp), "--stop-time", "0.5",
                    "--output-interval", "0.001", "--output-file", str(reference))
    assert proc.returncode == 0, proc.stderr
    with open(reference) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(run.outputs["time"]) == 501
    # same code, same interpreter; the hosts interpolate the input table each in its own arithmetic
    # (ulps of q_ref), which the plant's Newton solver (tolerance 1e-9 m) carries into ~1e-14 of q
    for name in watch:
        expected = np.array([float(r[name]) for r in rows])
        np.testing.assert_allclose(run.outputs[name], expected, rtol=1e-9, atol=1e-13, err_msg=name)
    assert np.ptp(run.outputs["q"]) > 0.04                  # the ramp moved the crank


@pytest.mark.slow   # ~1 min: the interpreter and numpy/scipy start under valgrind
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind (optional external) not installed")
def test_c_host_under_memcheck_no_invalid_access_no_leak(fmu, tmp_path):
    """The C host under memcheck: first the error path (a linkage that does not assemble:
    fmi2ExitInitializationMode fails in the model, the host frees the instance), then two cycles of
    a small mesh with a state serialized, restored and replayed. Only glibc's loader is suppressed
    (tests/hosts/python.supp says why); an error in the core, the backend or the host fails.

    Both paths run in one host process (``--fail-first``): most of a run under valgrind is the
    interpreter starting and importing numpy and scipy, once per process. The refused instance is
    the first, so the interpreter starts inside it, as in a process that runs only the error path;
    the cycles after it are the normal path, the second of which was already an instance after a
    freed one. Leaks and invalid accesses of both paths are in the one log."""
    from hosts import EXIT_OK, PYTHON_SUPPRESSIONS, compile_host, memcheck, memcheck_problems, run_host, unzip

    host = compile_host(tmp_path)
    unzipped = unzip(fmu, tmp_path / "unzipped")
    small = {"elements_crank": 1, "elements_coupler": 1, "elements_follower": 1}
    ramp = {"time": [0.0, 0.02, 0.06], "q_ref": [0.0, 0.0, 0.02]}
    run = run_host(host, unzipped, start_values=small, inputs=ramp, record=["q", "strain_crank"], stop=0.06,
                   cycles=2, replay=0.03, fail_first={"coupler": 0.1},
                   wrapper=memcheck(tmp_path / "run.log", PYTHON_SUPPRESSIONS), work_dir=tmp_path, timeout=1800)
    text = (tmp_path / "run.log").read_text()
    assert run.returncode == EXIT_OK and not memcheck_problems(text), text[-4000:] + run.stderr
    assert np.ptp(run.outputs["q"]) > 0                 # the model ran (and moved)
    # the refused instance: the model's reason, and the call that failed with fmi2Error
    assert "does not assemble" in run.stderr, run.stderr
    assert "fmi2ExitInitializationMode returned fmi2Error at t = 0 (--fail-first)" in run.stderr, run.stderr


def test_the_hosts_fail_first_instance_must_be_refused(fmu, tmp_path):
    """``--fail-first`` (the memcheck test's error path) with start values the FMU accepts: the host says
    so and exits 5, so the memcheck run cannot pass on an error path that was not taken."""
    from hosts import EXIT_MISMATCH, compile_host, run_host, unzip

    unzipped = unzip(fmu, tmp_path / "unzipped")
    run = run_host(compile_host(tmp_path), unzipped, stop=0.01, fail_first={"elements_crank": 1}, work_dir=tmp_path)
    assert run.returncode == EXIT_MISMATCH, run.stderr
    assert "the --fail-first instance initialized without an error" in run.stderr, run.stderr


def test_without_a_resource_location_instantiation_fails_with_the_reason(fmu, tmp_path):
    """An empty or missing resource location: NULL from fmi2Instantiate and a message; the model is
    never looked up in the host's working folder (run from an empty one here)."""
    out = drive(fmu, "no_resource_location")
    for case in ("empty", "none"):
        assert out[case]["instance"] is False, out
        assert any("the resource location must be a local folder" in m for m in out[case]["messages"]), out


def test_a_renamed_binary_still_finds_its_model(fmu, tmp_path):
    """The model class is found by the model identifier compiled into the binary, not by the file's
    name: a host that loads the binary under another name (a link, a copy) gets the same model."""
    from hosts import EXIT_OK, compile_host, run_host, unzip

    unzipped = unzip(fmu, tmp_path / "unzipped")
    binaries = unzipped / "binaries" / "linux64"
    (binaries / "FlexibleFourBar.so").rename(binaries / "Renamed.so")
    (unzipped / "modelDescription.xml").write_text((unzipped / "modelDescription.xml").read_text().replace(
        'modelIdentifier="FlexibleFourBar"', 'modelIdentifier="Renamed"'))
    run = run_host(compile_host(tmp_path), unzipped, record=["q"], stop=0.01, work_dir=tmp_path)
    assert run.returncode == EXIT_OK, run.stderr
    assert len(run.outputs["q"]) == 11


def test_threads_of_a_c_host_run_their_own_instances_at_once(fmu, tmp_path):
    """tests/hosts/fmi2_threads.c: four threads instantiate (concurrently, one unzip folder) and step.

    The binary starts the interpreter in the first thread that instantiates and releases its GIL,
    so the other threads get in; each instance's result equals the others' bit for bit.
    """
    import fmpy
    from hosts import HERE, read_model, unzip

    exe = tmp_path / "fmi2_threads"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", f"-I{os.path.dirname(fmpy.__file__)}/c-code",
                    str(HERE / "fmi2_threads.c"), "-o", str(exe), "-ldl", "-lpthread"], check=True, capture_output=True)
    model = read_model(unzip(fmu, tmp_path / "unzipped"))
    library = model.directory / "binaries" / "linux64" / f"{model.model_identifier}.so"
    proc = subprocess.run([str(exe), str(library), (model.directory / "resources").as_uri(), model.guid, "4", "300",
                           "0.001", str(model.vr("q_ref")), str(model.vr("q"))],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    finals = dict(line.split() for line in proc.stdout.splitlines())
    assert sorted(finals) == ["T0", "T1", "T2", "T3"]
    assert len(set(finals.values())) == 1, finals            # same inputs, same answer in every thread
    assert float(finals["T0"]) > 0.005                       # the ramp moved the crank


def test_the_binary_is_the_projects_build_of_the_export_library(fmu, tmp_path):
    """-z nodelete and libpython named as an auxiliary dependency (drc_fmu.fmi.build.link_flags: why)."""
    from drc_fmu.fmi.build import libpython_soname

    with zipfile.ZipFile(fmu) as z:
        binary = tmp_path / "plant.so"
        binary.write_bytes(z.read("binaries/linux64/FlexibleFourBar.so"))
    dynamic = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True, check=True).stdout
    assert "NODELETE" in dynamic
    assert f"Auxiliary library: [{libpython_soname()}]" in dynamic
    assert "NEEDED" in dynamic and "Shared library: [libpython" not in dynamic  # not a hard dependency


@pytest.mark.parametrize("rehash", [False, True], ids=["corrupted", "crafted"])
def test_a_corrupted_serialized_state_never_crashes_the_importer(fmu, rehash):
    """tests/hosts/corrupt_state.py on the plant: 8-byte slots of a serialized state (every 23rd)
    set to NaN, 1e9 and -1 in turn. A damaged copy (checksum not fixed) is always refused; a
    crafted one (checksum fixed) is refused where it breaks the core's fields or the payload's
    plain-data structure or finiteness, and accepted where it is another finite plant state (the
    plant checks no more than shapes and finiteness); the process never crashes."""
    driver = PROJECT / "tests" / "hosts" / "corrupt_state.py"
    proc = subprocess.run([sys.executable, str(driver), str(fmu), "--steps=20", "--stride=23",
                           *(["--rehash"] if rehash else [])], capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, f"exit {proc.returncode}:\n{proc.stdout[-600:]}\n{proc.stderr[-600:]}"
    accepted, cases = (int(x) for x in proc.stdout.strip().splitlines()[-1].split()[1::2])
    assert cases > 100
    if not rehash:
        assert accepted == 0
    else:
        assert 0 < accepted < cases       # NaN slots in the core's values or the payload are refused


def test_a_crafted_state_is_refused_and_runs_nothing(fmu, tmp_path):
    """A pickle payload whose __reduce__ calls os.system (checksum fixed), garbage, a NaN and a
    truncated payload: fmi2DeSerializeFMUstate refuses each with fmi2Error, no command runs, and
    the instance still restores a genuine state."""
    marker = tmp_path / "pwned"
    out = drive(fmu, "crafted_states", marker=str(marker))
    for case in ("pickle", "garbage", "nan", "truncated"):
        status, messages = out[case]
        assert status == ERROR, (case, out[case])
        assert any("fmi2DeSerializeFMUstate: state rejected: the model's part is not a state of this FMU" in m
                   for m in messages), (case, messages)
    assert out["marker_exists"] is False and not marker.exists()
    assert out["good_again"][0] == 0
