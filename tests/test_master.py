"""The co-simulation master on the tests' own integrator FMU (no four-bar physics).

Loop under test: two integrators in feedback, A: a' = -u_A, B: b' = +u_B, with
A.y -> B.u and B.y -> A.u (a harmonic oscillator). Each FMU takes one explicit Euler
step per communication step, so each exchange order has a closed-form discrete solution:

- Jacobi:            x_k+1 = J x_k,  J = [[1, -h], [h, 1]]        = r R(theta), r = sqrt(1 + h^2), theta = atan h
- Gauss-Seidel (A,B): x_k+1 = G x_k,  G = [[1, -h], [h, 1 - h^2]],  det G = 1,
                     G^k = (sin(k phi) G - sin((k - 1) phi) I) / sin(phi), cos(phi) = 1 - h^2 / 2

FMUs run in subprocesses (the CLI), as every pythonfmu FMU in a process shares its interpreter.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from drc_cosim.errors import CosimError, UnknownNameError
from drc_cosim.experiment import ComponentSpec, Experiment
from drc_cosim.master import Master
from drc_cosim.results import read_csv

sys.path.insert(0, str(Path(__file__).resolve().parent / "fmus"))
from build_test_fmus import build as build_test_fmus  # noqa: E402

H = 0.1

pytestmark = pytest.mark.fmu  # builds the test FMU and runs it through the CLI in subprocesses


@pytest.fixture(scope="module")
def integrator(tmp_path_factory, export_cache) -> Path:
    return build_test_fmus(tmp_path_factory.mktemp("test_fmus"), export_cache)["CosimTestIntegrator"]


def write_loop(folder: Path, fmu: Path, name: str, algorithm: str, order=("A", "B"), step=H, stop=3.0,
               b_start: str = "") -> Path:
    comps = {"A": "start = { gain = -1.0, x0 = 1.0 }", "B": f"start = {{ gain = 1.0, x0 = 0.5{b_start} }}"}
    text = f'name = "{name}"\nstep = {step!r}\nstop_time = {stop!r}\nalgorithm = "{algorithm}"\n'
    text += 'record = ["A.y", "B.y", "A.u"]\n'
    for c in order:
        text += f'[components.{c}]\nfmu = "{fmu.as_posix()}"\n{comps[c]}\n'
    text += '[connections]\n"A.y" = "B.u"\n"B.y" = "A.u"\n'
    path = folder / f"{name}.toml"
    path.write_text(text)
    return path


def cli(*args, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drc_fmu.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


def run_loop(tmp_path, integrator, name, algorithm, **kw):
    scenario = write_loop(tmp_path, integrator, name, algorithm, **kw)
    proc = cli("run", scenario, "-o", tmp_path / "out", "-q")
    status = json.loads((tmp_path / "out" / f"{name}.status.json").read_text())
    return proc, read_csv(tmp_path / "out" / f"{name}.csv"), status


def jacobi_closed_form(k, x0, h=H):
    r, th = math.hypot(1.0, h), math.atan(h)
    rot = np.array([[np.cos(k * th), -np.sin(k * th)], [np.sin(k * th), np.cos(k * th)]])
    return (r ** k)[:, None, None] * np.moveaxis(rot, -1, 0) @ x0


def gauss_seidel_closed_form(k, x0, g):
    phi = math.acos(0.5 * np.trace(g))
    mats = (np.sin(k * phi)[:, None, None] * g - np.sin((k - 1) * phi)[:, None, None] * np.eye(2)) / math.sin(phi)
    return mats @ x0


def test_jacobi_and_gauss_seidel_match_their_closed_forms(tmp_path, integrator):
    x0 = np.array([1.0, 0.5])
    k = np.arange(31)
    g_ab = np.array([[1.0, -H], [H, 1.0 - H * H]])
    g_ba = np.array([[1.0 - H * H, -H], [H, 1.0]])
    cases = {"jac": ("jacobi", ("A", "B"), jacobi_closed_form(k, x0)),
             "jac_ba": ("jacobi", ("B", "A"), jacobi_closed_form(k, x0)),
             "gs_ab": ("gauss-seidel", ("A", "B"), gauss_seidel_closed_form(k, x0, g_ab)),
             "gs_ba": ("gauss-seidel", ("B", "A"), gauss_seidel_closed_form(k, x0, g_ba))}
    got = {}
    for name, (algorithm, order, expected) in cases.items():
        proc, res, status = run_loop(tmp_path, integrator, name, algorithm, order=order)
        assert proc.returncode == 0, proc.stderr
        assert status["completed"] and status["algorithm"] == algorithm and status["steps"] == 30
        sim = np.column_stack([res["A.y"], res["B.y"]])
        np.testing.assert_allclose(sim, expected, rtol=0, atol=1e-12)
        # a recorded connected input holds its source's value at the same communication point
        np.testing.assert_array_equal(res["A.u"], res["B.y"])
        got[name] = sim
    # Jacobi does not depend on the order; the two algorithms differ by O(h^2) per step
    np.testing.assert_array_equal(got["jac"], got["jac_ba"])
    assert np.abs(got["gs_ab"] - got["jac"]).max() > 0.1
    assert np.abs(got["gs_ab"] - got["gs_ba"]).max() > 0.01
    # the energy a^2 + b^2 grows by (1 + h^2) per Jacobi step; Gauss-Seidel (det G = 1) stays bounded
    energy = (got["jac"] ** 2).sum(axis=1)
    np.testing.assert_allclose(energy[1:] / energy[:-1], 1.0 + H * H, rtol=1e-12)


def test_time_grid_is_an_integer_step_counter(tmp_path, integrator):
    h, stop = 1e-3, 3.0
    proc, res, status = run_loop(tmp_path, integrator, "grid", "jacobi", step=h, stop=stop)
    assert proc.returncode == 0, proc.stderr
    assert len(res) == 3001 and status["steps"] == 3000
    np.testing.assert_array_equal(res.time, np.arange(3001) * h)
    assert res.time[-1] == stop  # t_0 + k h with an integer k: no drift, the stop time is hit exactly


def test_fmu_error_status_keeps_rows_and_says_where(tmp_path, integrator):
    proc, res, status = run_loop(tmp_path, integrator, "fail", "jacobi", b_start=", fail_time = 0.45")
    assert proc.returncode == 1
    # B refuses the doStep that starts at t = 0.5 (first step starting after 0.45)
    fail = status["failure"]
    assert (fail["component"], fail["function"], fail["status"]) == ("B", "fmi2DoStep", "discard")
    assert fail["time"] == pytest.approx(0.5) and fail["step"] == 5 and status["t_end"] == pytest.approx(0.5)
    assert "fail_time reached" in fail["last_log"]
    assert "t = 0.5 s" in proc.stderr and "component 'B'" in proc.stderr
    # every row up to and including the communication point t = 0.5 is on disk and correct
    assert len(res) == 6
    expected = jacobi_closed_form(np.arange(6), np.array([1.0, 0.5]))
    np.testing.assert_allclose(np.column_stack([res["A.y"], res["B.y"]]), expected, atol=1e-12)
    # the FMU's own log line was forwarded under its instance name
    assert "[B] ERROR" in proc.stderr and "refusing the step" in proc.stderr


def test_error_status_from_a_python_exception_in_the_fmu(tmp_path, integrator):
    """The project's bridge answers an unexpected exception with fmi2Error (the instance can be
    reset), its message and traceback in the log; pythonfmu's own binary said fmi2Fatal."""
    proc, res, status = run_loop(tmp_path, integrator, "fatal", "gauss-seidel",
                                 b_start=", fail_time = 0.25, fail_raise = 1.0")
    assert proc.returncode == 1, proc.stderr  # reported, not a crash
    fail = status["failure"]
    assert (fail["component"], fail["status"], fail["step"]) == ("B", "error", 3)
    assert "RuntimeError: integrator exploded at t = 0.3 s" in fail["last_log"], fail
    assert len(res) == 4 and res.time[-1] == pytest.approx(0.3)


def test_ctrl_c_keeps_complete_rows(tmp_path, integrator):
    scenario = write_loop(tmp_path, integrator, "long", "jacobi", step=1e-4, stop=1e4)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "drc_fmu.cli", "run", str(scenario), "-o", str(out), "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv = out / "long.csv"
    deadline = time.time() + 60
    while time.time() < deadline and (not csv.exists() or csv.stat().st_size < 20000):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr  # 128 + SIGINT, as a shell reports an interrupted program
    status = json.loads((out / "long.status.json").read_text())
    assert status["failure"]["status"] == "interrupted"
    assert status["failure"]["function"] == "between steps"  # not inside an FMU's doStep
    res = read_csv(csv)
    assert len(res) == status["steps"] + 1 > 100  # flushed on exit: nothing lost beyond the last step
    np.testing.assert_array_equal(res.time, np.arange(len(res)) * 1e-4)
    assert res.time[-1] == pytest.approx(status["t_end"])


def test_scenario_inputs_and_transforms_as_data(tmp_path, integrator):
    """[inputs] from a CSV next to the scenario (held samples), [transforms] a gain, a bias and seeded
    noise on a connected value: the recorded inputs and the integrators follow them exactly."""
    h, n = 0.1, 10
    (tmp_path / "signals").mkdir()
    (tmp_path / "signals" / "drive.csv").write_text("time,force\n0.0,1.0\n0.25,-2.0\n0.6,0.5\n2.0,0.5\n")
    (tmp_path / "sig.toml").write_text(f"""name = "sig"
step = {h}
stop_time = {n * h}
record = ["A.u", "A.y", "B.u", "B.y"]
[components.A]
fmu = "{integrator.as_posix()}"
[components.B]
fmu = "{integrator.as_posix()}"
[connections]
"A.y" = "B.u"
[inputs]
"A.u" = {{kind = "csv", file = "signals/drive.csv", column = "force", interpolation = "hold"}}
[transforms]
"B.u" = [{{kind = "gain", value = 2.0}}, {{kind = "constant", value = 0.5}}, {{kind = "noise", std = 0.1, seed = 3}}]
""")
    proc = cli("run", tmp_path / "sig.toml", "-o", tmp_path / "out", "-q")
    assert proc.returncode == 0, proc.stderr
    res = read_csv(tmp_path / "out" / "sig.csv")
    t = np.arange(n + 1) * h
    u_a = np.where(t < 0.25, 1.0, np.where(t < 0.6 - 1e-9, -2.0, 0.5))
    noise = 0.1 * np.random.default_rng(3).standard_normal(n + 1)
    a, b = [0.0], [0.0]
    u_b = []
    for k in range(n + 1):
        u_b.append(2.0 * a[k] + (0.5 + noise[k]))
        a.append(a[k] + h * u_a[k])
        b.append(b[k] + h * u_b[k])
    np.testing.assert_array_equal(res["A.u"], u_a)
    np.testing.assert_allclose(res["A.y"], a[:-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(res["B.u"], u_b, rtol=0, atol=1e-14)
    np.testing.assert_allclose(res["B.y"], b[:-1], rtol=0, atol=1e-14)
    status = json.loads((tmp_path / "out" / "sig.status.json").read_text())
    assert status["completed"]


def test_signal_mistakes_are_named_before_anything_runs(tmp_path, integrator):
    base = {"components": {"A": {"fmu": str(integrator)}, "B": {"fmu": str(integrator)}},
            "connections": {"A.y": "B.u"}, "step": 0.1, "stop_time": 1.0}
    from drc_cosim.scenario import load_scenario

    def build(**extra):
        return Master(load_scenario(dict(base, **extra)))
    with pytest.raises(UnknownNameError, match=r"unknown signal kind 'puls'. Did you mean 'pulse'"):
        build(inputs={"A.u": {"kind": "puls", "start": 0.0, "duration": 1.0, "amplitude": 1.0}})
    with pytest.raises(CosimError, match=r"kind 'gain' acts on a connected value; it belongs in \[transforms\]"):
        build(inputs={"A.u": {"kind": "gain", "value": 2.0}})
    with pytest.raises(CosimError, match=r"input B.u is driven twice \(A.y and input signal B.u\)"):
        build(inputs={"B.u": {"kind": "constant", "value": 1.0}})
    with pytest.raises(CosimError, match=r"inputs.A.y: A.y is a Real output; signals and transforms drive Real inputs"):
        build(inputs={"A.y": {"kind": "constant", "value": 1.0}})
    with pytest.raises(UnknownNameError, match=r"transform of 'A.u': nothing drives that input"):
        build(transforms={"A.u": {"kind": "tare"}})
    with pytest.raises(CosimError, match=r"a noise signal needs 'seed'"):
        build(transforms={"B.u": [{"kind": "noise", "std": 1e-6}]})
    (tmp_path / "short.csv").write_text("time,x\n0,1\n0.5,2\n")
    with pytest.raises(CosimError, match=r"covers 0 .. 0.5 s, the run needs 0 .. 1 s"):
        build(inputs={"A.u": {"kind": "csv", "file": str(tmp_path / "short.csv"), "column": "x"}})


def experiment(fmu, connections=(("A.y", "B.u"),), record="*", start_b=None, **kw):
    return Experiment([ComponentSpec("A", fmu, {"gain": 1.0}), ComponentSpec("B", fmu, start_b or {})],
                      list(connections), 0.1, 1.0, record=record, **kw)


def test_unknown_names_list_what_exists(integrator, tmp_path):
    with pytest.raises(UnknownNameError, match=r"no component 'C'.*Available components: A, B"):
        Master(experiment(integrator, [("C.y", "B.u")]))
    with pytest.raises(UnknownNameError, match=r"no variable 'yy'.*Did you mean 'y'.*fail_time, gain, u, x0, y"):
        Master(experiment(integrator, [("A.yy", "B.u")]))
    with pytest.raises(UnknownNameError, match=r"no variable 'gian'.*Did you mean 'gain'"):
        Master(experiment(integrator, start_b={"gian": 2.0}))
    with pytest.raises(UnknownNameError, match=r"no variable 'q'"):
        Master(experiment(integrator, record=["A.q"]))
    (tmp_path / "Other.fmu").write_bytes(b"")
    with pytest.raises(UnknownNameError, match=r"Integrator\.fmu not found.*Available FMUs in .*Other\.fmu"):
        Master(experiment(tmp_path / "Integrator.fmu"))


def test_bad_wiring_and_values_are_rejected_before_running(integrator):
    with pytest.raises(CosimError, match="A.u is a\\(n\\) input, not an output"):
        Master(experiment(integrator, [("A.u", "B.u")]))
    with pytest.raises(CosimError, match="B.y is a\\(n\\) output, not an input"):
        Master(experiment(integrator, [("A.y", "B.y")]))
    with pytest.raises(CosimError, match="connected twice"):
        Master(experiment(integrator, [("A.y", "B.u"), ("B.y", "B.u")]))
    with pytest.raises(ValueError, match="algorithm must be one of jacobi, gauss-seidel"):
        experiment(integrator, algorithm="newton")
    with pytest.raises(ValueError, match="whole number of steps"):
        Experiment([ComponentSpec("A", integrator)], [], 0.3, 1.0)


def test_record_star_is_every_input_and_output(integrator):
    m = Master(experiment(integrator))
    assert m.columns == ["A.u", "A.y", "B.u", "B.y"]
    assert Master(experiment(integrator, record=["B.*", "A.gain"])).columns == ["B.u", "B.y", "A.gain"]


def test_start_value_types_are_checked(integrator):
    with pytest.raises(CosimError, match="component 'B': gain is Real, got True"):
        Master(experiment(integrator, start_b={"gain": True}))
    with pytest.raises(CosimError, match="y is a\\(n\\) output, only parameters and inputs"):
        Master(experiment(integrator, start_b={"y": 1.0}))
