"""The native DRC FMU in the hands of third-party hosts, as their users would drive it.

Only the ``.fmu`` file, FMPy, libcosimpy, the fmpy command line, valgrind and the generic C
host of ``tests/hosts`` (no Python in its process). The FMU is built once per module with
the product's own build function, exactly as ``drc-cosim build`` writes it; everything after
that uses the file path only. The one project import besides the build is the independent
reference: the Python core ``drc_fmu.control.drc`` run on the same strains, same start values
(preset "b") and the same communication grid, written to a reference CSV.

Agreement is asserted to 1e-12 relative (to each signal's range) for hosts that hand the FMU
exactly the inputs the reference saw (the C host's interpolation is reproduced bit for bit
below). FMPy interpolates the input table with numpy and libcosim counts time in integer
nanoseconds, so their inputs/steps can differ from the reference's by an ulp: 1e-9 there.
"""

from __future__ import annotations

import csv
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hosts import EXIT_FMU_STATUS, EXIT_OK, compile_host, memcheck, memcheck_problems, run_host, unzip

pytestmark = pytest.mark.fmu

PROJECT = Path(__file__).resolve().parents[1]
STRAINS = PROJECT / "fmus" / "examples" / "strains.csv"
PRESET = "b"
OUTPUTS = ("q_ref", "qd_ref", "tau", "l", "beta")
STEP = 1e-3


# ------------------------------------------------------------------------------ fixtures

@pytest.fixture(scope="module")
def drc_fmu(drc_fmu_file) -> Path:
    """The DRC FMU, built by ``drc-cosim build`` once per test run (a failing build fails the tests)."""
    return drc_fmu_file


@pytest.fixture(scope="module")
def drc_dir(drc_fmu, tmp_path_factory) -> Path:
    return unzip(drc_fmu, tmp_path_factory.mktemp("drc_unzipped"))


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    return compile_host(tmp_path_factory.mktemp("host"))


@pytest.fixture(scope="module")
def start_values() -> dict:
    from drc_fmu.control.design import preset_start_values

    return preset_start_values(PRESET)


@pytest.fixture(scope="module")
def strains() -> dict[str, np.ndarray]:
    table = np.genfromtxt(STRAINS, delimiter=",", names=True)
    return {name: table[name] for name in table.dtype.names}


def host_grid(start: float, stop: float, step: float) -> list[float]:
    """Communication points exactly as fmi2_host computes them (t_k = start + k step, last clipped)."""
    n = (stop - start) / step
    k = int(n)
    steps = k + 1 if n - k > 1e-9 else k
    return [min(start + i * step, stop) for i in range(steps + 1)]


def host_inputs_at(time: np.ndarray, column: np.ndarray, t: float) -> float:
    """fmi2_host's linear interpolation, held outside the table, in the same float operations."""
    hi = int(np.searchsorted(time, t, side="right"))
    if hi == 0:
        return float(column[0])
    if hi == len(time):
        return float(column[-1])
    t0, t1, y0, y1 = float(time[hi - 1]), float(time[hi]), float(column[hi - 1]), float(column[hi])
    return y0 if t == t0 else y0 + (y1 - y0) * (t - t0) / (t1 - t0)


@pytest.fixture(scope="module")
def reference(strains, tmp_path_factory) -> Path:
    """Reference CSV of the Python core on the example strains (the independent implementation)."""
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    ctl = DelayedReferenceControl(parameter_set(PRESET), t0=0.0)
    grid = host_grid(0.0, float(strains["time"][-1]), STEP)
    rows = [[grid[0], *(ctl.output()[k] for k in OUTPUTS)]]
    for t, t_next in zip(grid[:-1], grid[1:]):
        u = {name: host_inputs_at(strains["time"], strains[name], t)
             for name in ("strain_crank", "strain_follower")}
        out = ctl.step(t, t_next - t, u)
        rows.append([t_next, *(out[k] for k in OUTPUTS)])
    path = tmp_path_factory.mktemp("reference") / "drc_reference.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *OUTPUTS])
        w.writerows([[repr(x) for x in row] for row in rows])
    return path


def read_reference(path: Path) -> dict[str, np.ndarray]:
    table = np.genfromtxt(path, delimiter=",", names=True)
    return {name: table[name] for name in table.dtype.names}


def assert_close(actual: dict, expected: dict, rtol: float, names=OUTPUTS) -> None:
    """Each signal within rtol of its range (tau and qd_ref start at 0: no pointwise relative)."""
    for name in names:
        a, e = np.asarray(actual[name]), np.asarray(expected[name])
        assert a.shape == e.shape, f"{name}: {a.shape} samples, reference {e.shape}"
        scale = max(float(np.max(np.abs(e))), 1e-300)
        err = np.abs(a - e)
        k = int(np.argmax(err))
        assert err[k] <= rtol * scale, (f"{name} differs from the Python core by {err[k]:.3g} "
                                        f"({err[k] / scale:.2g} of its range) at t = {expected['time'][k]:.4f} s")


# ------------------------------------------------------------------------------ C host

def test_c_host_runs_the_example_strains_like_the_python_core(host, drc_dir, start_values, reference):
    ref = read_reference(reference)
    run = run_host(host, drc_dir, start_values=start_values, inputs=STRAINS, record=OUTPUTS,
                   stop=float(ref["time"][-1]), step=STEP)
    assert run.returncode == EXIT_OK, run.stderr
    assert np.array_equal(run.outputs["time"], ref["time"])
    assert_close(run.outputs, ref, rtol=1e-12)
    assert np.max(ref["tau"]) > 1e-3, "the example strains must make the DRC act"


def test_c_host_1000_instantiate_free_cycles_reproduce_the_first(host, drc_dir, start_values):
    # each cycle: instantiate, setup, start values, init, 300 steps through the move's start, free;
    # the host compares every cycle's trajectory with the first bit for bit
    run = run_host(host, drc_dir, start_values=start_values, inputs=STRAINS, record=OUTPUTS,
                   start=0.4, stop=0.7, cycles=1000)
    assert run.returncode == EXIT_OK, run.stderr


def test_c_host_state_serialized_and_restored_replays_bit_exactly(host, drc_dir, start_values):
    run = run_host(host, drc_dir, start_values=start_values, inputs=STRAINS, record=OUTPUTS,
                   stop=1.6, replay=0.8)
    assert run.returncode == EXIT_OK, run.stderr


def test_c_host_stops_on_a_nan_strain_with_the_reason(host, drc_dir, start_values, strains, tmp_path):
    bad = dict(strains)
    bad["strain_crank"] = strains["strain_crank"].copy()
    bad["strain_crank"][700] = math.nan
    run = run_host(host, drc_dir, start_values=start_values, inputs=bad, record=OUTPUTS, stop=1.0,
                   work_dir=tmp_path)
    assert run.returncode == EXIT_FMU_STATUS
    assert "fmi2SetReal (input) returned fmi2Error at t = 0.69" in run.stderr   # interpolated from row 700
    assert re.search(r"strain_crank.*nan", run.stderr, re.IGNORECASE), run.stderr


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind (optional external) not installed")
def test_c_host_under_memcheck_no_invalid_access_no_leak(host, drc_dir, start_values, tmp_path):
    # three cycles through the move, each with a state serialized, restored and replayed
    run = run_host(host, drc_dir, start_values=start_values, inputs=STRAINS, record=OUTPUTS,
                   stop=2.0, cycles=3, replay=1.0, wrapper=memcheck(tmp_path / "run.log"), work_dir=tmp_path)
    text = (tmp_path / "run.log").read_text()
    assert run.returncode == EXIT_OK and not memcheck_problems(text), text[-3000:] + run.stderr
    # the error path: a refused start value, after which the host frees the instance (FMI 2.0)
    bad = run_host(host, drc_dir, start_values={**start_values, "psi": -1.0}, stop=0.1,
                   wrapper=memcheck(tmp_path / "bad.log"), work_dir=tmp_path)
    text = (tmp_path / "bad.log").read_text()
    assert bad.returncode == EXIT_FMU_STATUS and not memcheck_problems(text), text[-3000:] + bad.stderr
    assert "psi" in bad.stderr


@pytest.fixture(scope="module")
def planner_dir(tmp_path_factory) -> Path:
    """A planner-input DRC FMU with a short history (300 samples: the ring wraps every 0.3 s; the
    peak delay of preset "b" on the example is 0.249 s), built by the user's ``drc-cosim build-drc``."""
    exe = Path(sys.executable).with_name("drc-cosim")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "drc_fmu"]
    out = tmp_path_factory.mktemp("planner") / "DRCPlanner.fmu"
    proc = subprocess.run([*cmd, "build-drc", "--plan", "input", "--history", "300", "-o", str(out), "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return unzip(out, out.parent / "unzipped")


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind (optional external) not installed")
def test_planner_input_fmu_under_memcheck_with_its_history_wrapping(host, planner_dir, start_values, strains,
                                                                      tmp_path):
    # the user's planner: a cycloidal move 0 -> 0.7 rad over [0.5, 1.1] s, written as q_plan/qd_plan
    t = strains["time"]
    u = np.clip((t - 0.5) / 0.6, 0.0, 1.0)
    plan = {**strains, "q_plan": 0.7 * (u - np.sin(2 * np.pi * u) / (2 * np.pi)),
            "qd_plan": 0.7 / 0.6 * (1.0 - np.cos(2 * np.pi * u))}
    gains = {k: v for k, v in start_values.items() if k.startswith(("k_", "A_dir", "C[", "I_cut", "psi"))}
    log = tmp_path / "planner.log"
    run = run_host(host, planner_dir, start_values=gains, inputs=plan, record=OUTPUTS, stop=2.0, cycles=2,
                   replay=1.0, wrapper=memcheck(log), work_dir=tmp_path)
    text = log.read_text()
    assert run.returncode == EXIT_OK and not memcheck_problems(text), text[-3000:] + run.stderr
    assert np.max(run.outputs["tau"]) > 0.1, "the DRC acts on the planner's move"
    assert run.outputs["q_ref"][-1] == pytest.approx(0.7, abs=1e-9), "and delivers its end position"


# ------------------------------------------------------------------------------ FMPy

def test_simulate_fmu_20_times_in_one_process(drc_fmu, start_values, strains, reference):
    import fmpy

    ref = read_reference(reference)
    signals = np.array(list(zip(strains["time"], strains["strain_crank"], strains["strain_follower"])),
                       dtype=[("time", float), ("strain_crank", float), ("strain_follower", float)])
    first = None
    for _ in range(20):
        res = fmpy.simulate_fmu(str(drc_fmu), start_values=start_values, input=signals,
                                output=list(OUTPUTS), stop_time=float(ref["time"][-1]), step_size=STEP,
                                output_interval=STEP)
        if first is None:
            first = res
            assert_close({k: res[k] for k in OUTPUTS}, ref, rtol=1e-9)
        else:
            assert all(np.array_equal(res[k], first[k]) for k in OUTPUTS)


def test_fmu2slave_many_instances_in_one_process_are_independent(drc_fmu, start_values, strains, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(drc_fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzipped = extract(str(drc_fmu), unzipdir=str(tmp_path / "unzipped"))
    scales = [0.5 + 0.01 * i for i in range(100)]

    def start(scale: float):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                        modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"drc{scale}")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        for name, value in start_values.items():
            if isinstance(value, bool):
                fmu.setBoolean([vr[name]], [value])
            elif isinstance(value, str):
                fmu.setString([vr[name]], [value])
            else:
                fmu.setReal([vr[name]], [value * scale if name.startswith("k_") else value])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        return fmu

    inputs = [vr["strain_crank"], vr["strain_follower"]]
    outputs = [vr[k] for k in OUTPUTS]
    steps = 1300                                             # through the move and past its end

    def drive(fmus):
        tau = np.empty((len(fmus), steps))
        for k in range(steps):                               # all instances advance together
            u = [float(strains["strain_crank"][k]), float(strains["strain_follower"][k])]
            for i, fmu in enumerate(fmus):
                fmu.setReal(inputs, u)
                fmu.doStep(k * STEP, STEP)
                tau[i, k] = fmu.getReal(outputs)[2]
        return tau

    crowd = [start(s) for s in scales]
    together = drive(crowd)
    for fmu in crowd:
        fmu.terminate()
        fmu.freeInstance()
    for i in (0, 37, 99):                                    # alone: the same numbers, bit for bit
        alone = start(scales[i])
        assert np.array_equal(drive([alone])[0], together[i]), f"instance {i} saw another's state"
        alone.terminate()
        alone.freeInstance()
    assert len({row.tobytes() for row in together}) == len(scales), "different gains, different tau"


def fmpy_cli(*args: str) -> subprocess.CompletedProcess:
    """The installed ``fmpy`` command, as a CI job runs it."""
    exe = Path(sys.executable).with_name("fmpy")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "fmpy.cli"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=300)


def test_fmpy_cli_simulates_the_example_strains(drc_fmu, tmp_path):
    out = tmp_path / "out.csv"
    proc = fmpy_cli("simulate", str(drc_fmu), "--input-file", str(STRAINS), "--output-file", str(out),
                    "--stop-time", "3.0", "--output-interval", "0.001")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    table = np.genfromtxt(out, delimiter=",", names=True)
    assert table["time"][-1] == pytest.approx(3.0) and np.all(np.isfinite(table["tau"]))


def test_fmpy_cli_nan_strain_exits_nonzero_and_says_why(drc_fmu, strains, tmp_path):
    bad = tmp_path / "nan_strains.csv"
    with open(bad, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "strain_crank", "strain_follower"])
        for k, t in enumerate(strains["time"][:1500]):
            crank = "nan" if k == 800 else repr(float(strains["strain_crank"][k]))
            w.writerow([repr(float(t)), crank, repr(float(strains["strain_follower"][k]))])
    proc = fmpy_cli("simulate", str(drc_fmu), "--input-file", str(bad), "--stop-time", "1.4",
                    "--output-file", str(tmp_path / "out.csv"))
    shown = proc.stdout + proc.stderr
    assert proc.returncode != 0, shown
    assert re.search(r"strain_crank", shown) and re.search(r"nan", shown, re.IGNORECASE), shown


def test_fmpy_cli_misspelt_profile_exits_nonzero_and_names_the_choices(drc_fmu, tmp_path):
    proc = fmpy_cli("simulate", str(drc_fmu), "--start-values", "profile", "trapezodal",
                    "--stop-time", "1.0", "--output-file", str(tmp_path / "out.csv"))
    shown = proc.stdout + proc.stderr
    assert proc.returncode != 0, shown
    assert "profile" in shown and "trapezodal" in shown and "trapezoidal" in shown, shown


# ------------------------------------------------------------------------------ libcosim

def test_libcosim_runs_the_example_strains_like_the_python_core(drc_fmu, start_values, strains, reference):
    pytest.importorskip("libcosimpy", reason="libcosimpy (optional second master) not installed")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    ref = read_reference(reference)
    steps = 1500
    execution = CosimExecution.from_step_size(step_size=int(round(STEP * 1e9)))
    index = execution.add_local_slave(CosimLocalSlave(fmu_path=str(drc_fmu.resolve()), instance_name="DRC"))
    variables = {v.name.decode(): v.reference for v in execution.slave_variables(index)}
    for name, value in start_values.items():
        setter = (execution.boolean_initial_value if isinstance(value, bool) else
                  execution.string_initial_value if isinstance(value, str) else execution.real_initial_value)
        assert setter(index, variables[name], value), name
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    manipulator = CosimManipulator.create_override()
    execution.add_manipulator(manipulator)
    strain_refs = [variables["strain_crank"], variables["strain_follower"]]
    out_refs = [variables[k] for k in OUTPUTS]
    got = np.empty((steps, len(OUTPUTS)))
    for k in range(steps):
        # the strains of t_k, for the step from t_k (libcosim initializes on its first step)
        assert manipulator.slave_real_values(index, strain_refs,
                                             [float(strains["strain_crank"][k]), float(strains["strain_follower"][k])])
        assert execution.step(1), f"libcosim step {k} failed"
        got[k] = observer.last_real_values(index, out_refs)
    expected = {"time": ref["time"][1:steps + 1], **{n: ref[n][1:steps + 1] for n in OUTPUTS}}
    assert_close({n: got[:, j] for j, n in enumerate(OUTPUTS)}, expected, rtol=1e-9)
