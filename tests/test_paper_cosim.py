"""The real FMUs co-simulated by the master on the paper's maneuver (section 4).

FMUs are built once per session (conftest ``fmu_dir``) and every co-simulation runs in
a subprocess (the CLI), since all pythonfmu FMUs of a process share one interpreter.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drc_cosim.metrics import dynamic_strain
from drc_fmu.paper.job import static_strain_tables
from drc_cosim.results import read_csv
from drc_fmu.control.motion import PAPER_MOVE

SCENARIOS = Path(__file__).resolve().parents[1] / "drc_fmu" / "paper" / "scenarios"
H = 1e-3


@pytest.fixture(scope="module")
def fmus(fmu_dir) -> Path:
    return fmu_dir   # both FMUs, built once per session (a build failure fails these tests: conftest)


def cosim(fmus: Path, out: Path, run: str, stop: float, *extra: str) -> tuple:
    proc = subprocess.run([sys.executable, "-m", "drc_fmu.cli", "run", str(SCENARIOS / f"paper_{run}.toml"),
                           "-o", str(out), "--fmu-dir", str(fmus), "-q", "--set", f"stop_time={stop}", *extra],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    name = "inner" if run == "inner" else f"drc_{run}"
    return read_csv(out / f"{name}.csv"), json.loads((out / f"{name}.status.json").read_text())


@pytest.fixture(scope="module")
def runs(fmus, tmp_path_factory):
    """inner loop alone for 2 s and DRC "b" for the full 4 s."""
    out = tmp_path_factory.mktemp("paper_runs")
    return {"inner": cosim(fmus, out, "inner", 2.0)[0], "b": cosim(fmus, out, "b", 4.0)[0]}


@pytest.mark.fmu
def test_drc_lowers_the_peak_dynamic_strain_of_both_gauges(runs):
    tables = static_strain_tables()
    window = {k: r.time <= 2.0 for k, r in runs.items()}
    for gauge in ("crank", "follower"):
        peaks = {k: np.abs(dynamic_strain(r[f"plant.strain_{gauge}"][window[k]], r["plant.q"][window[k]],
                                          *tables[gauge])).max() for k, r in runs.items()}
        assert peaks["b"] < 0.9 * peaks["inner"], (gauge, peaks)


@pytest.mark.fmu
def test_tau_is_zero_until_the_motion_starts_and_the_inner_loop_has_none(runs):
    b = runs["b"]
    before = b.time <= PAPER_MOVE.t_start
    assert np.all(b["DRC.tau"][before] == 0.0)
    assert np.abs(b["DRC.tau"]).max() > 1e-3  # and it does act during the motion
    assert np.all(runs["inner"]["DRC.tau"] == 0.0)
    # l = t - tau by definition
    np.testing.assert_allclose(b["DRC.l"], b.time - b["DRC.tau"], atol=1e-12)


@pytest.mark.fmu
def test_crank_ends_at_the_target(runs):
    b = runs["b"]
    assert abs(b["plant.q"][-1] - PAPER_MOVE.q_end) < 1e-3
    assert abs(b["DRC.q_ref"][-1] - PAPER_MOVE.q_end) < 1e-9  # the delayed reference has arrived by 4 s


def python_run(preset: str, drc_enabled: bool, steps: int, h: float = H) -> dict:
    """The same experiment over the Python blocks (no FMI at all), through the one coupling function."""
    from dataclasses import replace

    from drc_fmu.closed_loop import simulate
    from drc_fmu.control.design import parameter_set

    return simulate(replace(parameter_set(preset), drc_enabled=drc_enabled), stop_time=steps * h, h=h)


@pytest.mark.fmu
def test_master_equals_the_python_closed_loop(fmus, tmp_path):
    res, status = cosim(fmus, tmp_path, "b", 1.0)
    assert status["algorithm"] == "jacobi" and status["steps"] == 1000
    ref = python_run("b", True, 1000)
    np.testing.assert_array_equal(res.time, ref["time"])
    for name in ("DRC.q_ref", "DRC.tau", "plant.q"):
        np.testing.assert_allclose(res[name], ref[name], rtol=0, atol=1e-12, err_msg=name)
    for name in ("plant.strain_crank", "plant.strain_follower"):
        np.testing.assert_allclose(res[name], ref[name], rtol=0, atol=1e-15, err_msg=name)


@pytest.mark.fmu
def test_paper_job_summary_matches_its_own_csvs(paper_job):
    """The README's paper job (``drc-cosim paper -o results/paper``, run once per test run by conftest's
    ``paper_job``; its full 4 s, the numbers the README and docs/reproduction.md quote): every metric of its
    summary is the metric of the run's own CSV, and the runs are ordered as the paper's controllers."""
    import csv

    from drc_fmu.paper.job import load_paper, run_metrics_of

    out = paper_job / "results" / "paper"
    job, tables = load_paper(), static_strain_tables()
    with open(out / "summary.csv") as f:
        rows = {r["run"]: r for r in csv.DictReader(f)}
    assert list(rows) == ["inner", "drc_a", "drc_b", "drc_c", "drc_tuned"]
    for name, row in rows.items():
        res = read_csv(out / f"{name}.csv")
        assert res.time[-1] == 4.0   # the paper scenarios' stop time (paper_base.toml)
        again = run_metrics_of(res, job, tables)
        for key in ("rise_time", "peak_tau", "peak_crank", "rms_follower", "final_error"):
            assert float(row[key]) == again[key], (name, key)
    # every DRC controller lowers both peaks by a quarter at least; a higher gain (a > b > c) gives
    # a longer delay and less residual vibration (the peak reduction saturates near 35 %: docs/reproduction.md)
    for gauge in ("crank", "follower"):
        inner = float(rows["inner"][f"peak_{gauge}"])
        for name in ("drc_a", "drc_b", "drc_c"):
            assert float(rows[name][f"peak_{gauge}"]) < 0.75 * inner, (gauge, name)
        # measured from each run's own arrival, more gain looks like less residual vibration ...
        residuals = [float(rows[n][f"residual_{gauge}"]) for n in ("inner", "drc_c", "drc_b", "drc_a")]
        assert residuals == sorted(residuals, reverse=True), (gauge, residuals)
        # ... but over one window for all runs "a" (the longest delay) leaves more than "b"
        common = {n: float(rows[n][f"residual_common_{gauge}"]) for n in rows}
        assert common["drc_a"] > common["drc_b"] and common["drc_b"] < common["inner"], (gauge, common)
        assert len({rows[n]["window_start"] for n in rows}) == 1
    assert float(rows["drc_tuned"]["peak_crank"]) < 0.6 * float(rows["inner"]["peak_crank"])
    delays = [float(rows[n]["peak_tau"]) for n in ("drc_c", "drc_b", "drc_a")]
    assert delays == sorted(delays), delays
    assert float(rows["inner"]["peak_tau"]) == 0.0
    for fig in ("fig4_crank_angle", "fig5_tau_l", "fig6_crank_strain", "fig7_follower_strain"):
        data = (out / f"{fig}.png").read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert "| inner loop alone |" in (out / "summary.md").read_text()
    assert "| DRC b | yes |" in (out / "eigenvalues.md").read_text()


def test_paper_command_passes_its_fmu_folder_and_stop_time_to_the_job(tmp_path, monkeypatch):
    """``drc-cosim paper --fmu-dir DIR --stop-time T`` hands both to the job (the shared run above uses the
    default folder ./fmus and the scenarios' stop time, as the README does; tests/test_install.py runs the job
    with --stop-time in a fresh venv)."""
    import drc_fmu.paper.job
    from drc_fmu.cli import main

    seen = {}
    monkeypatch.setattr(drc_fmu.paper.job, "run_paper", lambda **kwargs: seen.update(kwargs) or 0)
    assert main(["paper", "-o", str(tmp_path / "p"), "--fmu-dir", str(tmp_path / "f"), "--stop-time", "2", "-q"]) == 0
    assert seen["fmu_dir"] == tmp_path / "f" and seen["stop_time"] == 2.0 and seen["out"] == tmp_path / "p"


# Two conditions of the comparison study, as the scenario data the study itself produces
# (drc_fmu.study.conditions.inputs / transforms / plant_start): torque pulses at the crank, and a gauge bias
# plus seeded noise on what the DRC reads.
STUDY_CONDITIONS = ("disturbance", "gauge_bias_noise")


@pytest.mark.fmu
@pytest.mark.parametrize("condition", STUDY_CONDITIONS)
def test_study_conditions_give_the_same_numbers_on_the_fmus_and_on_python_blocks(fmus, condition):
    """The shipped FMUs under the FMPy master and the Python blocks under `interconnect` meet the same
    condition from the same data: the same numbers (to the C law's agreement with the Python law, as in
    test_master_equals_the_python_closed_loop), and the condition did act."""
    import drc_cosim
    from drc_fmu.closed_loop import simulate
    from drc_fmu.control.design import parameter_set
    from drc_fmu.study import conditions

    c = conditions.CONDITIONS[condition]
    assert conditions.plant_start(c) == {}            # the nominal plant: the FMU's defaults
    data = {k: v for k, v in (("inputs", conditions.inputs(c)), ("transforms", conditions.transforms(c))) if v}
    assert len(data) == 1
    stop = 2.5
    run = drc_cosim.run(SCENARIOS / "paper_b.toml", {"stop_time": stop, **data}, fmu_dir=fmus,
                        isolate=True).raise_for_failure()
    key = next(iter(data))
    assert set(run.scenario[key]) == set(data[key])   # the resolved scenario says what drove the run
    ref = simulate(parameter_set("b"), stop_time=stop, exogenous=data.get("inputs"),
                   transform=data.get("transforms"), record=run.columns[1:])
    np.testing.assert_array_equal(run.time, ref["time"])
    for name in ("DRC.q_ref", "DRC.tau", "plant.q", "plant.motor_torque"):
        np.testing.assert_allclose(run[name], ref[name], rtol=0, atol=1e-12, err_msg=name)
    for name in ("plant.strain_crank", "plant.strain_follower"):
        np.testing.assert_allclose(run[name], ref[name], rtol=0, atol=1e-15, err_msg=name)
    nominal = python_run("b", True, int(round(stop / H)))
    if condition == "disturbance":   # 0.5 N.m for 20 ms moves the crank by more than 1e-4 rad
        assert np.abs(run["plant.q"] - nominal["plant.q"]).max() > 1e-4
    else:                            # the bias and noise reach the DRC's delay (by ~1e-4 s)
        assert np.abs(run["DRC.tau"] - nominal["DRC.tau"]).max() > 2e-5


def test_python_closed_loop_is_wired_as_the_paper_scenario():
    import tomllib

    from drc_fmu.closed_loop import CONNECTIONS

    with open(SCENARIOS / "paper_base.toml", "rb") as f:
        assert CONNECTIONS == tomllib.load(f)["connections"]
    run = python_run("b", True, 1000)
    assert run["DRC.tau"].max() > 0.05          # the loop is closed: the strains did drive the delay
    inner = python_run("b", False, 1000)
    assert np.all(inner["DRC.tau"] == 0.0) and np.array_equal(inner["time"], run["time"])


def test_tare_is_an_input_transform_of_the_drc():
    """Tared gauges: the DRC reads strain minus its rest value, so the static gravity strain drives no delay."""
    from drc_fmu.closed_loop import simulate
    from drc_fmu.control.design import parameter_set

    raw = simulate(parameter_set("b"), stop_time=1.0)
    tared = simulate(parameter_set("b"), stop_time=1.0, tare=True)
    assert np.array_equal(raw["plant.strain_crank"][:500], tared["plant.strain_crank"][:500])  # rest: same plant
    assert raw["DRC.tau"].max() > 1.5 * tared["DRC.tau"].max() > 0.0


@pytest.mark.fmu
def test_the_same_scenario_runs_twice_in_one_process(fmus, tmp_path):
    """pythonfmu FMUs segfault when instantiated again from a fresh unzip folder in the same process;
    the master unzips each FMU once per process (drc_cosim.component.unzipped)."""
    from helpers import run_driver

    proc = run_driver("repeat_scenario", "paper_b", "--fmu-dir", str(fmus), "--out", str(tmp_path), "--times", "3",
                      "--stop-time", "0.6", "--signal", "DRC.tau")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(out) == 3 and out[0] == out[1] == out[2] > 0.0


def test_static_strain_of_the_metrics_comes_from_the_runs_plant(tmp_path):
    from drc_fmu.paper.job import plant_parameters
    from drc_fmu.paper import SCENARIO_DIR

    scenario = tmp_path / "heavier.toml"
    scenario.write_text(f'extends = "{(SCENARIO_DIR / "paper_b.toml").as_posix()}"\n'
                        "[components.plant.start]\ngauge_crank = 0.3\nelements_crank = 2\npayload_mass = 0.2\n")
    params = plant_parameters(scenario)
    from drc_fmu.mechanics.fourbar import FourBarParams

    default_mesh = FourBarParams().elements
    assert (params.gauge_crank, params.elements, params.payload_mass) == (0.3, (2, *default_mesh[1:]), 0.2)
    default = static_strain_tables()["crank"][1]
    moved = static_strain_tables(params=params)["crank"][1]
    assert np.max(np.abs(moved - default)) > 1e-6   # 5 ue here: 5 % of the dynamic peak, not noise
