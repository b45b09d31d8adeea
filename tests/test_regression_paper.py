"""The paper's summary table is what it was before the refactor (v0.1): to 1e-12 by the Python model,
to the integrator's resolution by the compiled step.

`tests/data/paper_summary_v0.1.csv` is the ``summary.csv`` of ``drc-cosim paper`` before the
architecture refactor: the four runs of the paper (inner loop alone = DRC "b" with
``drc_enabled = false``; DRC "a", "b", "c") on the plant mesh of that time, elements =
(1, 2, 2), 4 s at 1 ms, Jacobi, with the metric definitions of that time (the residual
vibration measured from each run's *own* arrival of the delayed reference). This test
recomputes it from today's code -- the plain-Python closed loop (`drc_fmu.closed_loop`), and
the FMU path through the master -- with those definitions written out here from the
low-level metrics (`drc_cosim.metrics`: static_strain, dynamic_strain, peak_abs, rms,
residual_peak, rise_time, settling_time, settle_instant), so that later changes of the
default mesh or of the summary's metrics do not move the reference.

The Python model (`Plant(kernel=False)`, the oracle) reproduces it to 1e-12. The compiled step
(the default) rounds differently, and the quasi-Newton iterations, which stop at a 1e-8 m position
correction, then take one iteration more or less here and there: the summary moves by up to
`NEWTON_ATOL` (measured: 1.4e-7 s on tau and the settling time, 4.7e-9 rad on the final error,
9e-10 on a residual strain, 1.2e-7 N.m on the torque peak). The Python model moves as much when one
coordinate of its initial state is nudged by one ulp (tests/test_plant_kernel.py), so this is the
resolution of the integrator, not a difference of the models.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from drc_cosim import metrics as m
from drc_fmu.closed_loop import simulate
from drc_fmu.control.design import parameter_set
from drc_fmu.control.motion import PAPER_MOVE
from drc_fmu.mechanics.fourbar import FourBar, FourBarParams
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS
from drc_fmu.plant.model import Plant

DATA = Path(__file__).resolve().parent / "data" / "paper_summary_v0.1.csv"
SCENARIOS = Path(__file__).resolve().parents[1] / "drc_fmu" / "paper" / "scenarios"

RUNS = {"inner": ("b", False), "drc_a": ("a", True), "drc_b": ("b", True), "drc_c": ("c", True)}
STOP_TIME, STEP = 4.0, 1e-3     # the paper scenario of v0.1 (paper_base.toml)
BAND, REACH_TOL = 1e-3, 1e-6    # settling band [rad], arrival of the delayed reference [rad] (v0.1)

RTOL = 1e-12
# Absolute floors for values that are ~0 (an exact 0 or a difference of near-equal numbers), one per
# unit: 1e-15 rad is ~1e-9 encoder counts, 1e-15 s far below the 1 ms step, 1e-18 strain = 1e-12 ue.
ATOL = {"rise_time": 1e-15, "settling_time": 1e-15, "final_error": 1e-15, "peak_tau": 1e-15,
        "peak_torque": 1e-15}
STRAIN_ATOL = 1e-18
NEWTON_ATOL = {"rise_time": 1e-6, "settling_time": 1e-6, "final_error": 2e-8, "peak_tau": 1e-6,
               "peak_torque": 1e-6}
"""The integrator's resolution [s, s, rad, s, N.m]: 1 us (1e-3 of the step) on times, twice the Newton
position tolerance on the angle, 1e-6 N.m on the torque; strains `NEWTON_STRAIN_ATOL` (2 nanostrain)."""
NEWTON_STRAIN_ATOL = 2e-9
NEWTON_RTOL = 1e-9


def baseline() -> dict[str, dict[str, float]]:
    with open(DATA, newline="") as f:
        return {row["run"]: {k: float(v) for k, v in row.items() if k not in ("run", "label")}
                for row in csv.DictReader(f)}


def static_tables(params: FourBarParams) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """v0.1's static gravity strain tables: -0.1 .. 0.8 rad every 0.01 rad, from the plant model."""
    grid = np.arange(-0.1, 0.8 + 1e-9, 0.01)
    model = FourBar(params=params)
    eps = np.array([model.strains(q, model.static_equilibrium(q)[0]) for q in grid])
    return {"crank": (grid, eps[:, 0]), "follower": (grid, eps[:, 1])}


def v01_metrics(t, q, q_ref, tau, torque, strains: dict, tables: dict) -> dict[str, float]:
    """The summary columns of v0.1 (drc_fmu.paper.metrics.run_metrics of that time, per run's own arrival)."""
    q_start, q_end, t_start = PAPER_MOVE.q_start, PAPER_MOVE.q_end, PAPER_MOVE.t_start
    arrival = m.settle_instant(t, q_ref, q_end, REACH_TOL)
    out = {"rise_time": m.rise_time(t, q, q_start, q_end),
           "settling_time": m.settling_time(t, q, q_end, t_start, BAND),
           "final_error": float(q[-1] - q_end),
           "peak_tau": m.peak_abs(tau),
           "peak_torque": m.peak_abs(torque)}
    for gauge, strain in strains.items():
        dyn = m.dynamic_strain(strain, q, *tables[gauge])
        out[f"peak_{gauge}"] = m.peak_abs(dyn)
        out[f"rms_{gauge}"] = m.rms(t, dyn, t_start)
        out[f"residual_{gauge}"] = m.residual_peak(t, dyn, arrival)
    return out


def metrics_of(res: dict, tables: dict) -> dict[str, float]:
    """`v01_metrics` of a record named as the master's CSV (``time``, ``plant.q``, ``DRC.tau``...)."""
    return v01_metrics(np.asarray(res["time"]), np.asarray(res["plant.q"]), np.asarray(res["DRC.q_ref"]),
                       np.asarray(res["DRC.tau"]), np.asarray(res["plant.motor_torque"]),
                       {g: np.asarray(res[f"plant.strain_{g}"]) for g in ("crank", "follower")}, tables)


def assert_matches(name: str, got: dict, want: dict, rtol: float, atol_of=None, strain_atol=STRAIN_ATOL) -> None:
    assert set(got) == set(want), (name, sorted(set(got) ^ set(want)))
    bad = []
    for key, value in want.items():
        atol = (atol_of or ATOL).get(key, strain_atol)
        if not abs(got[key] - value) <= max(atol, rtol * abs(value)):
            bad.append(f"{key}: {got[key]!r} != v0.1 {value!r} (rel {abs(got[key] - value) / abs(value):.2e})")
    assert not bad, f"{name}: " + "; ".join(bad)


PARAMS = FourBarParams(elements=PAPER_ELEMENTS, geometric_stiffness=False, curvature_stiffening=False)
"""v0.1's plant: its mesh, no geometric stiffness and no curvature stiffening (linear elasticity about the
rigid linkage)."""


@pytest.fixture(scope="module")
def tables():
    return static_tables(PARAMS)


# slow: four 2.5 s closed-loop runs of the nonlinear plant, ~0.4 s each, 1.6 s of the quick
# maths subset's 10 s budget (-m "not fmu and not slow"); the full suite runs them
@pytest.mark.slow
@pytest.mark.parametrize("run", list(RUNS))
def test_python_closed_loop_reproduces_the_v01_summary(run, tables):
    preset, enabled = RUNS[run]
    res = simulate(replace(parameter_set(preset), drc_enabled=enabled), Plant(params=PARAMS, kernel=False),
                   stop_time=STOP_TIME, h=STEP)
    assert res["time"][-1] == STOP_TIME and res["time"].size == 4001
    assert_matches(run, metrics_of(res, tables), baseline()[run], RTOL)


@pytest.mark.parametrize("run", list(RUNS))
def test_compiled_plant_reproduces_the_v01_summary(run, tables):
    preset, enabled = RUNS[run]
    plant = Plant(params=PARAMS, kernel=True)
    res = simulate(replace(parameter_set(preset), drc_enabled=enabled), plant, stop_time=STOP_TIME, h=STEP)
    assert_matches(run, metrics_of(res, tables), baseline()[run], NEWTON_RTOL, NEWTON_ATOL, NEWTON_STRAIN_ATOL)


def test_geometric_stiffness_moves_the_v01_summary_by_a_few_percent():
    """The default plant (geometric stiffness on) against v0.1's, each with its own static strain tables: the
    links' axial forces shift the first mode by -0.4 % at the paper's posture; in the inner loop's run
    (measured) the crank's peak strain moves by +0.3 %, the follower's by -1.0 %, the crank's residual
    vibration (a phase-sensitive figure) by +3 %: a different model, far outside the Newton resolution
    (1e-9) at which the flag off reproduces v0.1 above."""
    params = replace(PARAMS, geometric_stiffness=True)      # curvature stiffening off: its own test below
    preset, enabled = RUNS["inner"]
    res = simulate(replace(parameter_set(preset), drc_enabled=enabled), Plant(params=params, kernel=True),
                   stop_time=STOP_TIME, h=STEP)
    got, want = metrics_of(res, static_tables(params)), baseline()["inner"]
    change = {key: got[key] / want[key] - 1.0 for key in ("peak_crank", "peak_follower", "residual_crank")}
    assert 1e-3 < change["peak_crank"] < 1e-2, change
    assert -2e-2 < change["peak_follower"] < -5e-3, change
    assert 1e-2 < change["residual_crank"] < 6e-2, change


CURVATURE_CHANGE = {
    "v0.1 plant": {"rise_time": 6.7e-6, "settling_time": 1.5e-4, "peak_tau": 4.4e-4, "peak_torque": 2.7e-5,
                   "peak_crank": 5.1e-4, "rms_crank": 5.7e-4, "residual_crank": 6.2e-4, "peak_follower": 1.9e-4,
                   "rms_follower": 3.6e-4, "residual_follower": 5.0e-4},
    "geometric stiffness on": {"rise_time": 7.2e-6, "settling_time": 1.5e-4, "peak_tau": 4.0e-4,
                               "peak_torque": 2.3e-5, "peak_crank": 5.1e-4, "rms_crank": 5.9e-4,
                               "residual_crank": 1.2e-3, "peak_follower": 2.8e-4, "rms_follower": 3.8e-4,
                               "residual_follower": 6.4e-4},
}
"""Measured: the largest relative change over the four runs of each summary number when curvature stiffening
is switched on (compiled plant, each model with its own static strain tables), on v0.1's plant and on it with
geometric stiffness; final_error moves by at most 8e-9 rad (encoder count 7.9e-5 rad), peak_tau of the inner
loop is 0 in both. Strains fall by a few 1e-4 (the loaded links are ~2e-4 stiffer in bending)."""


def test_curvature_stiffening_moves_the_v01_summary_by_a_few_1e_4():
    """The v0.1 plant with curvature stiffening on against v0.1 (what the flag off reproduces above to 1e-9):
    the inner loop's and DRC b's strains drop by 5e-5 .. 2e-3 relative, times and torques move by < 5e-4
    (`CURVATURE_CHANGE`): a real, small change of the model, far above the Newton resolution."""
    params = replace(PARAMS, curvature_stiffening=True)
    tables = static_tables(params)
    for run in ("inner", "drc_b"):
        preset, enabled = RUNS[run]
        res = simulate(replace(parameter_set(preset), drc_enabled=enabled), Plant(params=params, kernel=True),
                       stop_time=STOP_TIME, h=STEP)
        got, want = metrics_of(res, tables), baseline()[run]
        for key in ("peak_crank", "rms_crank", "rms_follower"):
            assert -2e-3 < got[key] / want[key] - 1.0 < -5e-5, (run, key, got[key] / want[key] - 1.0)
        for key in ("rise_time", "settling_time", "peak_torque"):
            assert abs(got[key] / want[key] - 1.0) < 5e-4, (run, key)
        assert abs(got["final_error"] - want["final_error"]) < 2e-8


def test_baseline_is_the_whole_table():
    """The reference itself: four runs, every column, and what the paper claims (DRC lowers the peaks)."""
    rows = baseline()
    assert list(rows) == list(RUNS)
    for gauge in ("crank", "follower"):
        assert all(rows[r][f"peak_{gauge}"] < 0.75 * rows["inner"][f"peak_{gauge}"] for r in ("drc_a", "drc_b", "drc_c"))


def read_record(path: Path) -> dict[str, np.ndarray]:
    """A master CSV (header of names, full-precision rows) as ``{name: column}``."""
    with open(path) as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {name: data[:, i] for i, name in enumerate(names)}


@pytest.mark.fmu
def test_fmu_path_reproduces_the_v01_summary(fmu_dir, tmp_path, tables):
    """The four paper scenarios through the FMPy master and both FMUs, the plant set to v0.1's: mesh
    (1, 2, 2), no geometric stiffness, no curvature stiffening."""
    mesh = [f"--set=components.plant.start.elements_{link}={n}"
            for link, n in zip(("crank", "coupler", "follower"), PAPER_ELEMENTS)]
    mesh.append("--set=components.plant.start.geometric_stiffness=false")
    mesh.append("--set=components.plant.start.curvature_stiffening=false")
    want = baseline()
    for run in RUNS:
        scenario = SCENARIOS / f"paper_{run.removeprefix('drc_')}.toml"
        proc = subprocess.run([sys.executable, "-m", "drc_fmu.cli", "run", str(scenario), "-o", str(tmp_path),
                               "--fmu-dir", str(fmu_dir), "-q", *mesh], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        res = read_record(tmp_path / f"{run}.csv")
        assert res["time"][-1] == STOP_TIME
        # the FMU's plant runs the compiled step when its package has the kernel
        assert_matches(run, metrics_of(res, tables), want[run], NEWTON_RTOL, NEWTON_ATOL, NEWTON_STRAIN_ATOL)
