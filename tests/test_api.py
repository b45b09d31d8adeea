"""The public API as a user calls it: ``drc_cosim.run`` on a scenario file, a bundled name or a
table, with overrides, results in memory (and streamed to a folder), with either master.

Every run here is ``isolate=True`` (a fresh child process), so the pythonfmu FMUs never load
into the pytest process and both masters can run in one session.
"""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import drc_cosim
from drc_cosim.results import read_csv

sys.path.insert(0, str(Path(__file__).resolve().parent / "fmus"))
from build_test_fmus import build as build_test_fmus  # noqa: E402

pytestmark = pytest.mark.fmu  # runs FMUs (in child processes)

H = 0.1


@pytest.fixture(scope="module")
def integrator(tmp_path_factory, export_cache) -> Path:
    return build_test_fmus(tmp_path_factory.mktemp("api_fmus"), export_cache)["CosimTestIntegrator"]


def loop(fmu: Path, **b_start) -> dict:
    """Two integrators in feedback (a harmonic oscillator, see test_master.py) as a scenario table."""
    return {"name": "loop", "step": H, "stop_time": 1.0, "record": ["A.y", "B.y"],
            "components": {"A": {"fmu": str(fmu), "start": {"gain": -1.0, "x0": 1.0}},
                           "B": {"fmu": str(fmu), "start": {"gain": 1.0, "x0": 0.5, **b_start}}},
            "connections": {"A.y": "B.u", "B.y": "A.u"}}


def test_a_table_runs_and_returns_signals_by_name(integrator, tmp_path):
    run = drc_cosim.run(loop(integrator), {"stop_time": 0.5}, output=tmp_path, isolate=True)
    assert run.completed and run.master == "fmpy" and run.steps == 5
    np.testing.assert_array_equal(run.time, np.arange(6) * H)
    # Jacobi exchange of explicit Euler integrators: x_k+1 = [[1, -h], [h, 1]] x_k
    x = np.array([1.0, 0.5])
    for k in range(6):
        np.testing.assert_allclose([run["A.y"][k], run["B.y"][k]], x, atol=1e-12)
        x = np.array([[1.0, -H], [H, 1.0]]) @ x
    assert list(run.signals) == ["A.y", "B.y"] and run.units == {"A.y": "", "B.y": ""}
    # streamed to the folder as the CLI does: the same numbers, and a status beside them
    np.testing.assert_array_equal(read_csv(run.csv).data, run.data)
    status = json.loads(run.status.read_text())
    assert status["completed"] and status["master"] == "fmpy" and status["stop_time"] == 0.5
    assert run.scenario["components"]["B"]["start"] == {"gain": 1.0, "x0": 0.5}


def test_a_failed_run_says_where_and_keeps_its_rows(integrator):
    run = drc_cosim.run(loop(integrator, fail_time=0.45), isolate=True)
    assert not run.completed and len(run) == 6 and run.time[-1] == pytest.approx(0.5)
    assert (run.failure.component, run.failure.function, run.failure.status) == ("B", "fmi2DoStep", "discard")
    with pytest.raises(drc_cosim.CosimError, match=r"loop \(fmpy\) stopped at t = 0.5 s \(step 5\) in component 'B'"):
        run.raise_for_failure()


def test_bad_input_raises_before_running(integrator):
    with pytest.raises(drc_cosim.CosimError, match="unknown key 'stoptime'; did you mean 'stop_time'"):
        drc_cosim.run(loop(integrator), {"stoptime": 2.0})
    with pytest.raises(drc_cosim.CosimError, match="no variable 'gian'.*Did you mean 'gain'"):
        drc_cosim.run(loop(integrator), assignments=["components.A.start.gian=2"])


def test_the_paper_run_is_the_same_on_both_masters(fmu_dir):
    runs = {m: drc_cosim.run("paper_b", {"stop_time": 1.5}, fmu_dir=fmu_dir, master=m, isolate=True)
            for m in ("fmpy", "libcosim")}
    f, lc = runs["fmpy"], runs["libcosim"]
    assert f.completed and lc.completed and f.columns == lc.columns and len(f) == len(lc) == 1501
    # libcosim's integer-ns time and its step sizes differ in the last ulps (see test_libcosim.py)
    for name, tol in (("plant.q", 1e-7), ("DRC.tau", 1e-7), ("plant.strain_follower", 1e-8)):
        assert np.max(np.abs(f[name])) > 100 * tol
        assert np.max(np.abs(f[name] - lc[name])) <= tol, name
    # the metrics of drc_cosim.metrics on the results: the crank moved 10-90 % of the paper move
    move = f.scenario["components"]["DRC"]["start"]
    rise = drc_cosim.metrics.rise_time(f.time, f["plant.q"], move["q_start"], move["q_end"])
    assert 0.2 < rise < move["t_motion"]
