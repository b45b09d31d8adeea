"""The paper's summary table with the C DRC FMU equals the one with the Python DRC on the same plant, to 1e-9.

Each of the paper's four runs goes through the FMPy master with the built FMUs (the C DRC FMU and
the plant FMU, `fmu_dir`), and through the one coupling function (`drc_cosim.blocks.interconnect`)
with the Python DRC (`drc_fmu.control.drc`, parameters read back from the run's resolved DRC start
values) and the Python plant with the scenario's plant parameters. Both records go through the
paper job's own metrics (`drc_fmu.paper.job.run_metrics_of`).
"""

import numpy as np
import pytest

import drc_cosim
from drc_fmu.paper.job import load_paper, plant_parameters, run_metrics_of, static_strain_tables
from drc_cosim.blocks import interconnect
from drc_fmu.control.design import parameter_set
from drc_fmu.control.drc import DelayedReferenceControl
from drc_fmu.control.parameters import from_start_values
from drc_fmu.plant.model import Plant

pytestmark = [pytest.mark.fmu, pytest.mark.slow]

RTOL = 1e-9
ATOL = 1e-15     # for metrics that are ~0 (a final error of a few 1e-16 rad)


def python_run(run, job):
    """The same experiment in plain Python: Python DRC + Python plant, same step, wiring and record."""
    exp = run.experiment
    specs = {c.name: c for c in exp.components}
    drc = DelayedReferenceControl(from_start_values(parameter_set("b"), specs["DRC"].start))
    plant = Plant(params=plant_parameters(job["scenario"]))
    assert not specs["plant"].start, "this comparison assumes the plant FMU's defaults"
    wiring = {"DRC.q_ref": "plant.q_ref", "plant.strain_crank": "DRC.strain_crank",
              "plant.strain_follower": "DRC.strain_follower"}
    return interconnect({"DRC": drc, "plant": plant}, wiring, step=exp.step, stop_time=exp.stop_time,
                        record=[c for c in run.columns[1:]])


def test_paper_summary_with_the_c_drc_fmu_equals_the_python_drc(fmu_dir):
    job = load_paper()
    tables = None
    compared = 0
    for spec in job["runs"]:
        run = drc_cosim.run(spec["scenario"], fmu_dir=fmu_dir, isolate=True).raise_for_failure()
        ref = python_run(run, spec)
        np.testing.assert_allclose(run["DRC.tau"], ref["DRC.tau"], rtol=1e-9, atol=1e-12)
        tables = tables or static_strain_tables(params=plant_parameters(spec["scenario"]))
        got = run_metrics_of({c: run[c] for c in run.columns}, job, tables, spec["maneuver"])
        want = run_metrics_of(ref, job, tables, spec["maneuver"])
        assert set(got) == set(want)
        bad = {k: (got[k], want[k]) for k in want
               if not abs(got[k] - want[k]) <= max(ATOL, RTOL * abs(want[k]))}
        assert not bad, (spec["name"], bad)
        compared += len(want)
        if spec["name"] != "inner":
            assert got["peak_tau"] > 0.01
    assert compared >= 4 * 10
