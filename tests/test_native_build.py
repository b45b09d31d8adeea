"""`drc-cosim build-drc`: a DRC FMU for a user's own mechanism, on the made-up two-axis arm.

The example `fmus/examples/two_axis_arm.json` (r = 2 joints, n = 3 gauges, e = 3 modes) is
built with the command a user types, checked as a tool reads it, and run in a closed loop
against the toy plant that the file describes (`_plant`): the C FMU through FMU2Slave and the
Python core give the same loop, and the DRC damps the vibration the arm carries into the move.
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from drc_cosim.blocks import interconnect
from drc_fmu.control.drc import DelayedReferenceControl
from drc_fmu.control.model_file import load_model
from drc_fmu.control.parameters import start_values

pytestmark = pytest.mark.fmu

EXAMPLE = Path(__file__).resolve().parents[1] / "fmus" / "examples" / "two_axis_arm.json"


def _example_module():
    """fmus/examples/make_arm_strains.py: the example's toy plant `ToyArm` lives with the example."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_arm_strains", EXAMPLE.with_name("make_arm_strains.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


ARM = _example_module()
ToyArm, U0 = ARM.ToyArm, ARM.U0


@pytest.fixture(scope="module")
def example_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("build_drc") / "TwoAxisArm.fmu"
    proc = subprocess.run([shutil.which("drc-cosim"), "build-drc", str(EXAMPLE), "-o", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.strip() == str(out)
    return out


def test_the_example_fmu_has_the_users_names_and_the_files_model(example_fmu):
    md = read_model_description(str(example_fmu), validate=True)
    causal = {c: [v.name for v in md.modelVariables if v.causality == c] for c in ("input", "output")}
    assert causal["input"] == ["strain_root", "strain_mid", "strain_tip", "q_meas_shoulder", "q_meas_elbow",
                               "dq_gate"]
    assert causal["output"] == ["q_ref_shoulder", "q_ref_elbow", "qd_ref_shoulder", "qd_ref_elbow", "tau", "l",
                                "beta_shoulder", "beta_elbow", "dq_shoulder", "dq_elbow", "strain_dyn_root",
                                "strain_dyn_mid", "strain_dyn_tip"]
    starts = {v.name: v.start for v in md.modelVariables if v.causality == "parameter"}
    want = start_values(load_model(EXAMPLE))
    assert set(starts) == set(want)
    assert {"k_root", "A_dir[2,3]", "C[2,2]", "q_end_elbow"} <= set(starts)
    for name, value in want.items():
        if isinstance(value, (bool, str)):
            assert starts[name] == str(value).lower() or starts[name] == value, name
        else:
            assert float(starts[name]) == value, name
    # A_dir = M_ER^T Omega G_dir with G_dir = S^-1: the file's own numbers, reduced offline
    data = json.loads(EXAMPLE.read_text())
    M, G = np.array(data["M_ER"]), np.array(data["G_dir"])
    np.testing.assert_allclose([[float(starts[f"A_dir[{i + 1},{j + 1}]"]) for j in range(3)] for i in range(2)],
                               M.T @ G, rtol=1e-14)
    proc = subprocess.run([shutil.which("fmpy"), "validate", str(example_fmu)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout


def test_planner_mode_build_from_the_module_entry_point(tmp_path):
    out = tmp_path / "ArmPlanner.fmu"
    proc = subprocess.run([sys.executable, "-m", "drc_fmu", "build-drc", str(EXAMPLE), "-o", str(out),
                           "--plan", "input", "--history", "300", "--quiet"], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    md = read_model_description(str(out))
    names = {v.name: v for v in md.modelVariables}
    assert [v.name for v in md.modelVariables if v.causality == "input"] == [
        "strain_root", "strain_mid", "strain_tip", "q_plan_shoulder", "q_plan_elbow", "qd_plan_shoulder",
        "qd_plan_elbow", "q_meas_shoulder", "q_meas_elbow", "dq_gate"]
    assert "q_start_elbow" in names and not {"q_end_elbow", "t_start", "profile"} & set(names)
    with open(Path(extract(str(out), str(tmp_path / "x"))) / "sources" / "drc_config.h") as f:
        config = f.read()
    assert "#define DRC_PLAN_INPUT 1" in config and "#define DRC_HISTORY 300" in config


@pytest.mark.parametrize("change, text", [
    (lambda d: d.pop("gauges"), "'gauges' (a list of names) is required"),
    (lambda d: d.update(M_ER=[[0.1, 0.2, 0.3]] * 3), "M_ER must be e x r = e x 2"),
    (lambda d: d.update(G_dir=[[1.0, 0.0]] * 3), "G_dir / G0 must be e x n = 3 x 3, got (3, 2)"),
    (lambda d: d.pop("G_dir"), "with r = 2 actuators give G_dir"),
    (lambda d: d.update(gains={"root": 1.0, "mid": 1.0, "toe": 1.0}), "gains must name each gauge"),
    (lambda d: d.update(Mer=[1.0]), "unknown keys Mer"),
    (lambda d: d["parameters"].update(psi=-1.0), "psi = -1.0 rejected: must be in (0, inf)"),
    (lambda d: d["parameters"].update(q_end=[0.8]), "q_end must have shape (2,)"),
    (lambda d: d.update(actuators=["shoulder", "shoulder"]), "actuators has duplicate names 'shoulder'"),
])
def test_a_bad_model_file_is_refused_naming_the_key(tmp_path, change, text):
    data = json.loads(EXAMPLE.read_text())
    change(data)
    path = tmp_path / "arm.json"
    path.write_text(json.dumps(data))
    proc = subprocess.run([sys.executable, "-m", "drc_fmu", "build-drc", str(path), "-o",
                           str(tmp_path / "Arm.fmu")], capture_output=True, text=True)
    assert proc.returncode == 2 and text in proc.stderr, proc.stderr
    assert not (tmp_path / "Arm.fmu").exists()


def test_npz_model_files_give_the_same_controller(tmp_path):
    data = json.loads(EXAMPLE.read_text())
    arrays = {k: np.array(v) for k, v in data.items()
              if not k.startswith("_") and k not in ("parameters", "gains", "modes", "servo")}
    arrays.update({f"{k}.{name}": np.array(v) for k in ("modes", "servo") for name, v in data[k].items()})
    arrays["gains"] = np.array([data["gains"][g] for g in data["gauges"]])
    arrays.update({f"parameters.{k}": np.array(v) for k, v in data["parameters"].items()})
    np.savez(tmp_path / "arm.npz", **arrays)
    assert start_values(load_model(tmp_path / "arm.npz")) == start_values(load_model(EXAMPLE))


# ------------------------------------------------------------ closed loop
class FmuBlock:
    """An FMU in the `drc_cosim.blocks` interface, through FMPy's FMU2Slave (what a master does)."""

    def __init__(self, fmu, unzipped, start=None):
        self.md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.inputs = tuple(v.name for v in self.md.modelVariables if v.causality == "input")
        self.outputs = tuple(v.name for v in self.md.modelVariables if v.causality == "output")
        self.start, self.unzipped, self.slave = dict(start or {}), unzipped, None

    def reset(self, t0=0.0):
        if self.slave is not None:
            self.slave.freeInstance()
        self.slave = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipped,
                               modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="DRC")
        self.slave.instantiate()
        self.slave.setupExperiment(startTime=t0)
        for name, value in self.start.items():
            self.slave.setReal([self.vr[name]], [value])
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def output(self):
        return dict(zip(self.outputs, self.slave.getReal([self.vr[n] for n in self.outputs])))

    def step(self, t, h, inputs):
        self.slave.setReal([self.vr[n] for n in inputs], list(inputs.values()))
        self.slave.doStep(t, h)
        return self.output()

    def close(self):
        self.slave.freeInstance()
        self.slave = None


WIRING = {"DRC.q_ref_shoulder": "arm.q_ref_shoulder", "DRC.q_ref_elbow": "arm.q_ref_elbow",
          "arm.strain_root": "DRC.strain_root", "arm.strain_mid": "DRC.strain_mid", "arm.strain_tip": "DRC.strain_tip"}


def closed_loop(drc, arm):
    return interconnect({"DRC": drc, "arm": arm}, WIRING, step=1e-3, stop_time=2.5)


def residual(res, after=1.5):
    strains = np.column_stack([res[f"arm.strain_{g}"] for g in ("root", "mid", "tip")])
    return np.abs(strains[res["time"] > after]).max()


def test_the_example_fmu_runs_the_arm_like_the_python_core_and_damps_its_vibration(example_fmu, tmp_path):
    data = json.loads(EXAMPLE.read_text())
    params = load_model(EXAMPLE)
    fmu = FmuBlock(example_fmu, extract(str(example_fmu), str(tmp_path / "arm")))
    with_fmu = closed_loop(fmu, ToyArm(data, u0=U0))
    fmu.close()
    with_python = closed_loop(DelayedReferenceControl(params), ToyArm(data, u0=U0))
    for key in ("DRC.tau", "DRC.q_ref_shoulder", "DRC.q_ref_elbow", "arm.strain_tip"):
        np.testing.assert_allclose(with_fmu[key], with_python[key], rtol=1e-12, atol=1e-300, err_msg=key)
    assert np.max(np.abs(with_fmu["DRC.tau"])) > 1e-3
    # the same move with the DRC off: the vibration the arm started with rings on longer
    import dataclasses

    off = closed_loop(DelayedReferenceControl(dataclasses.replace(params, drc_enabled=False)), ToyArm(data, u0=U0))
    assert residual(with_fmu) < 0.75 * residual(off), (residual(with_fmu), residual(off))
    # path-preserving plan: with tau the joints move along the same straight line in joint space
    q = np.column_stack([with_fmu["DRC.q_ref_shoulder"], with_fmu["DRC.q_ref_elbow"]])
    start, end = np.array(data["parameters"]["q_start"]), np.array(data["parameters"]["q_end"])
    s = (q - start) @ (end - start) / ((end - start) @ (end - start))
    np.testing.assert_allclose(q, start + np.outer(s, end - start), atol=1e-15)


def test_planner_mode_from_the_command_line_follows_the_planners_csv(tmp_path):
    """The README's planner-mode commands: build-drc --plan input on the paper, fmpy simulate on a CSV."""
    import csv
    import dataclasses

    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import simulate

    fmu = tmp_path / "DRCPlanner.fmu"
    inputs = EXAMPLE.with_name("planner_inputs.csv")
    build = subprocess.run([shutil.which("drc-cosim"), "build-drc", "--plan", "input", "-o", str(fmu)],
                           capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    out = tmp_path / "planner_replay.csv"
    run = subprocess.run([shutil.which("fmpy"), "simulate", str(fmu), "--input-file", str(inputs),
                          "--output-interval", "0.001", "--stop-time", "3", "--output-file", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    got = np.genfromtxt(out, delimiter=",", names=True)
    with open(inputs) as f:
        rows = np.array([[float(x) for x in row] for row in list(csv.reader(f))[1:]])
    times = rows[:3001, 0]
    params = dataclasses.replace(parameter_set("b"), plan="input")
    ref = simulate(DelayedReferenceControl(params), times, rows[:3000, 1:])
    np.testing.assert_allclose(got["tau"], ref[:, 2], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(got["q_ref"], ref[:, 0], rtol=1e-12, atol=1e-300)
    # the planner wrote the paper's move: the delay is the built-in plan's to within 2e-4 s (0.1 %)
    builtin = simulate(DelayedReferenceControl(parameter_set("b")), times, rows[:3000, 1:3])
    assert np.max(np.abs(got["tau"] - builtin[:, 2])) < 2e-4 and np.max(got["tau"]) > 0.2


def test_the_readme_replay_of_the_arm_strains(example_fmu, tmp_path):
    """fmpy simulate on fmus/examples/two_axis_arm_strains.csv (made by make_arm_strains.py) = the Python core."""
    from drc_fmu.control.drc import simulate

    record = EXAMPLE.with_name("two_axis_arm_strains.csv")
    out = tmp_path / "arm_replay.csv"
    proc = subprocess.run([shutil.which("fmpy"), "simulate", str(example_fmu), "--input-file", str(record),
                           "--output-interval", "0.001", "--stop-time", "2.5", "--output-file", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    got = np.genfromtxt(out, delimiter=",", names=True)
    rows = np.genfromtxt(record, delimiter=",", skip_header=1)
    c = DelayedReferenceControl(load_model(EXAMPLE))
    ref = simulate(c, rows[:, 0], rows[:-1, 1:])
    for i, name in enumerate(c.outputs):
        # the dynamic strain is the input minus the maps: FMPy's interpolation of the CSV rows
        # rounds the input in its last bits, which shows where the strain crosses zero
        atol = 1e-18 if name.startswith("strain_dyn") else 1e-300
        np.testing.assert_allclose(got[name], ref[:, i], rtol=1e-12, atol=atol, err_msg=name)
    assert np.max(np.abs(got["tau"])) > 1e-3


def test_every_declared_scalar_is_bound_to_the_law_field_of_its_name():
    """The generated binding: each FMU variable -> the same-named field of DrcParams/DrcInputs/DrcOutputs,
    so a new declared parameter needs only its field in drc_law.h (the C compiler then checks the name)."""
    import dataclasses

    from drc_fmu.control.parameters import DRCParameters
    from drc_fmu.fmi import description
    from drc_fmu.params import spec

    @dataclasses.dataclass
    class WithExtra(DRCParameters):
        strain_bias_gain: float = spec(0.5, low=0.0, description="a parameter a new law could declare")

    params = WithExtra(gauges=("root", "mid", "tip"), actuators=("shoulder", "elbow"), gains=(1.0, 2.0, 3.0),
                       A_dir=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], C=[[1.0, 0.0], [0.0, 1.0]],
                       q_start=(0.0, 0.0), q_end=(1.0, 1.0))
    header = description.config_header(description.drc_spec(params, "X", "{g}"))
    bindings = header.split("#define FMU_BINDINGS(B)")[1]
    table = description.drc_variables(params)
    assert f"B({len(table) - 1}, DrcParams, strain_bias_gain)" in bindings
    by_name = {v.param.name: v for v in table}
    for name, line in (("strain_mid", "DrcInputs, strain[1]"), ("q_ref_elbow", "DrcOutputs, q_ref[1]"),
                       ("tau", "DrcOutputs, tau)"), ("k_tip", "DrcParams, k[2]"),
                       ("A_dir[2,3]", "DrcParams, A_dir[1][2]"), ("C[1,2]", "DrcParams, C[0][1]"),
                       ("q_start_elbow", "DrcParams, q_start[1]"), ("profile", "DrcParams, profile)")):
        assert f"B({by_name[name].vr}, {line}" in bindings, name
    assert bindings.count("B(") == len(table)
