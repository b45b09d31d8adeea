"""A second, independent master: libcosim (Open Simulation Platform, C++) runs the same
experiments as the project's FMPy master, from the same scenario files and FMUs.

Both use Jacobi exchange with the same step and the same FMUs. They differ in how they
represent time: libcosim counts integer nanoseconds and hands the FMU a step size
t_{k+1} - t_k computed in doubles (0.0010000000000000009 instead of 0.001 at some steps),
the FMPy master hands it exactly h. The plant's modified-Newton solver (tol 1e-9 m) turns
those ulps into differences at its tolerance level, so the stated tolerances are absolute
and physical: crank angle 1e-7 rad (the paper's encoder resolves 7.9e-5 rad), tau 1e-7 s,
strains 1e-8 (gauges resolve about 1e-6). Observed over the 2 s paper run (DRC "b"):
4.5e-9 rad, 5.1e-9 s, 4.9e-10 and 4.1e-10.

libcosim loads pythonfmu FMUs in-process, so every run happens in a fresh interpreter (a driver
module under tests/drivers/: probe_runs.py, paper_run.py).
"""

import pytest

from drc_fmu.control.motion import PAPER_MOVE
from helpers import PROJECT, driver_json

pytestmark = pytest.mark.fmu  # builds FMUs and runs them in subprocesses

PROBE = PROJECT / "tests" / "glue" / "glue_probe.py"
SCENARIO = PROJECT / "drc_fmu" / "paper" / "scenarios" / "paper_b.toml"
COMPARED = ("plant.q", "DRC.tau", "plant.strain_crank", "plant.strain_follower")
TOLERANCE = {"plant.q": 1e-7, "DRC.tau": 1e-7, "plant.strain_crank": 1e-8, "plant.strain_follower": 1e-8}


@pytest.fixture(scope="module")
def probe_fmu(tmp_path_factory, export_cache):
    from drc_fmu.fmi.build import BUILD_OPTIONS, PACKAGE_DIR, build_pythonfmu

    out = tmp_path_factory.mktemp("probe") / "GlueProbe.fmu"
    return build_pythonfmu(PROBE, out, cache=export_cache, project_files=[PACKAGE_DIR], **BUILD_OPTIONS)


def test_libcosim_exchanges_values_jacobi_style(probe_fmu):
    # a: y_a = 2 t; b integrates y_a as it was at the start of each step (Jacobi):
    # y_b(t_n) = h^2 n (n - 1); Gauss-Seidel would give h^2 n (n + 1)
    out = driver_json("probe_runs", "chain", str(probe_fmu))
    cols = out["columns"]
    for n, row in enumerate(out["data"]):
        assert row[cols.index("a.y")] == pytest.approx(0.2 * n, abs=1e-12)
        assert row[cols.index("b.y")] == pytest.approx(0.01 * n * (n - 1), abs=1e-12)
        assert row[cols.index("b.u")] == row[cols.index("a.y")]  # a connected input is recorded as its source


def test_libcosim_applies_start_values_and_rejects_bad_names(probe_fmu):
    out = driver_json("probe_runs", "start-values", str(probe_fmu))
    assert out["y"] == pytest.approx([0.0, 1.5, 3.0, 4.5, 6.0]) and out["completed"]
    assert "gian" in out["errors"][0] and "gain" in out["errors"][0]  # suggests the close match
    assert "w has 2 elements (w[1]..w[2]), got a list of 3 values" in out["errors"][2]  # drc_cosim.naming's check
    assert len(out["errors"]) == 4 and "output to an input" in out["errors"][3]


def test_both_masters_drive_an_input_with_the_same_signal_data(probe_fmu):
    """u = step(0.3 s) + 3 pulse(0.5 s, 0.2 s), held from t_k over each step; y_k+1 = y_k + 2 u_k h."""
    out = driver_json("probe_runs", "signals", str(probe_fmu))
    u = [0.0, 0.0, 0.0, 1.0, 1.0, 4.0, 4.0, 1.0, 1.0, 1.0, 1.0]
    y = [0.0]
    for value in u[:-1]:
        y.append(y[-1] + 2.0 * value * 0.1)
    for master in ("fmpy", "libcosim"):
        assert out[master]["u"] == u, master
        assert out[master]["y"] == pytest.approx(y, abs=1e-12), master
    assert "libcosim cannot apply transforms of connected values (transforms of b.u)" in out["refused"]
    assert "FMPy master" in out["refused"]


def test_an_fmu_is_a_block_in_the_python_loop(probe_fmu):
    """FmuBlock in `interconnect` beside a Python block: y_k+1 = y_k + 2 h t_k (Jacobi), the same after a
    reset (fmi2Reset), and get_state / set_state replay a stretch bit for bit."""
    out = driver_json("probe_runs", "fmu-block", str(probe_fmu))
    h = 0.1
    expected = [h * h * k * (k - 1) for k in range(11)]
    assert out["y"] == pytest.approx(expected, abs=1e-12)
    assert out["y_again"] == out["y"]
    assert out["replayed"] == out["after"] and out["after"][-1] > out["after"][0]
    assert "set_state needs a state taken by get_state of this instance, got str" in out["refused"]


@pytest.fixture(scope="module")
def paper_runs(fmu_dir):
    return {master: driver_json("paper_run", str(SCENARIO), "--fmu-dir", str(fmu_dir), "--stop", "2.0",
                                "--master", master, "--record", *COMPARED)
            for master in ("fmpy", "libcosim")}


def test_paper_scenario_agrees_between_fmpy_and_libcosim(paper_runs):
    import numpy as np

    f, lc = paper_runs["fmpy"], paper_runs["libcosim"]
    assert f["columns"] == lc["columns"]
    a, b = np.array(f["data"]), np.array(lc["data"])
    assert a.shape == b.shape == (2001, len(COMPARED) + 1)
    np.testing.assert_allclose(a[:, 0], b[:, 0], rtol=0, atol=1e-12)  # t0 + k h vs integer ns / 1e9
    for i, name in enumerate(COMPARED, start=1):
        assert np.max(np.abs(a[:, i])) > 100 * TOLERANCE[name], name  # the signal is not trivially small
        assert np.max(np.abs(a[:, i] - b[:, i])) <= TOLERANCE[name], name
    # the move happened in both: the crank reached the target and the DRC acted
    assert a[-1, 1] == pytest.approx(PAPER_MOVE.q_end, abs=5e-3)
    assert np.max(np.abs(b[:, 2])) > 1e-4
