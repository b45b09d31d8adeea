"""SSP 1.0 export of a scenario: schema-valid, self-contained, and it runs in libcosim and in ecos with
the parameters bound in the .ssd (one ParameterSet name for the system). FMPy's own SSP runner ignores those bindings (checked
here, so the day FMPy starts honouring them the test says so), and the project's
workaround passes them explicitly.
"""

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from helpers import PROJECT, driver_json

pytestmark = pytest.mark.fmu  # builds FMUs and runs them in subprocesses

PROBE = PROJECT / "tests" / "glue" / "glue_probe.py"
SCENARIO = PROJECT / "drc_fmu" / "paper" / "scenarios" / "paper_b.toml"
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"


@pytest.fixture(scope="module")
def probe_ssp(tmp_path_factory, export_cache):
    from drc_cosim.ssp import export
    from drc_fmu.fmi.build import BUILD_OPTIONS, PACKAGE_DIR, build_pythonfmu

    folder = tmp_path_factory.mktemp("probe_ssp")
    fmu = build_pythonfmu(PROBE, folder / "GlueProbe.fmu", cache=export_cache, project_files=[PACKAGE_DIR],
                          **BUILD_OPTIONS)
    return export({"components": {"a": {"fmu": fmu, "start": {"gain": 2.0, "u": 1.0, "w": [3.0, 4.0], "on": False}},
                                  "b": {"fmu": fmu, "start": {"gain": 0.5}}},
                   "connections": {"a.y": "b.u"}, "step": 0.1, "stop_time": 1.0, "name": "probe"},
                  folder / "probe.ssp")


def test_export_is_schema_valid_and_self_contained(probe_ssp):
    from drc_cosim.ssp import validate

    assert validate(probe_ssp) == []
    with zipfile.ZipFile(probe_ssp) as z:
        names = set(z.namelist())
        ssv = ET.fromstring(z.read("resources/a.ssv"))
    assert names == {"SystemStructure.ssd", "resources/a.ssv", "resources/b.ssv", "resources/GlueProbe.fmu"}
    values = {p.get("name"): p[0] for p in ssv.iter(f"{SSV}Parameter")}
    assert values["gain"].get("value") == "2.0" and values["w[2]"].get("value") == "4.0"
    assert values["on"].tag == f"{SSV}Boolean" and values["on"].get("value") == "false"


def test_validation_reports_a_broken_ssd(probe_ssp, tmp_path):
    from drc_cosim.ssp import validate

    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(probe_ssp) as zin, zipfile.ZipFile(bad, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                data = data.replace(b'kind="output"', b'kind="sideways"', 1)
            zout.writestr(item, data)
    errors = validate(bad)
    assert errors and all(e.startswith("SystemStructure.ssd:") for e in errors)
    assert any("sideways" in e for e in errors)


def test_libcosim_applies_the_bindings_fmpy_ignores_them_and_the_workaround_fixes_it(probe_ssp):
    # libcosim and FMPy each in their own interpreter (tests/drivers/probe_runs.py)
    out = {**driver_json("probe_runs", "ssp-libcosim", str(probe_ssp)),
           **driver_json("probe_runs", "ssp-fmpy", str(probe_ssp))}
    # libcosim: gain 2 and u 1 from a.ssv, so y_a = 2 t (rows after each step, t = 0.1 .. 1.0)
    assert out["lc_time"] == pytest.approx([0.1 * k for k in range(1, 11)])
    assert out["lc_a"] == pytest.approx([0.2 * k for k in range(1, 11)])
    # FMPy as shipped: the bindings never reach the FMU; default gain 1 and u 0 leave y_a = 0
    assert out["ignored"] == [0.0] * len(out["ignored"])
    # with the bindings passed as FMPy's parameter_set the same values arrive; FMPy labels the
    # values after the step t -> t + h with t, hence 0.2 (k + 1)
    n = len(out["bound"])
    assert out["bound"] == pytest.approx([0.2 * (k + 1) for k in range(n)])
    assert out["bound_b_u"] == out["bound"]


RECORD = ("plant.q", "DRC.tau", "plant.strain_crank", "plant.strain_follower")


def paper(master, fmu_dir, ssp):
    """The paper scenario over 1.5 s through `master` (tests/drivers/paper_run.py)."""
    return driver_json("paper_run", str(SCENARIO), "--fmu-dir", str(fmu_dir), "--stop", "1.5", "--master", master,
                       "--record", *RECORD, "--ssp", str(ssp))


def test_paper_scenario_ssp_runs_in_libcosim_like_the_fmpy_master(fmu_dir, tmp_path):
    ssp = tmp_path / "paper_b.ssp"
    out = paper("libcosim-ssp", fmu_dir, ssp)
    ref = np.array(paper("fmpy", fmu_dir, ssp)["data"])
    assert out["errors"] == []
    lc = np.array(out["data"])
    np.testing.assert_allclose(lc[:, 0], ref[1:, 0], atol=1e-12)  # libcosim rows start after step 1
    # FMPy's own SSP runner, given the bindings by the workaround, runs the same loop; its row
    # labelled t holds the values at t + h, and it only records connectors (no plant.q)
    fs = np.array(paper("fmpy-ssp", fmu_dir, ssp)["data"])
    assert fs.shape[0] >= lc.shape[0]
    assert np.max(np.abs(fs[: lc.shape[0], 2] - lc[:, 3])) <= 1e-8
    assert np.max(np.abs(fs[:, 2])) > 1e-4
    # libcosim vs the FMPy master differ at the plant solver's tolerance (see test_libcosim.py)
    for i, tol in enumerate((1e-7, 1e-7, 1e-8, 1e-8), start=1):
        assert np.max(np.abs(ref[:, i])) > 100 * tol
        assert np.max(np.abs(lc[:, i] - ref[1:, i])) <= tol


# -- bindings on both components: ecos, libcosim and the FMPy master agree ----------------------------

def bindings(engine: str, *args: str) -> dict:
    """A run of tests/drivers/ssp_bindings.py (its docstring), in its own interpreter."""
    return {k: np.array(v) for k, v in driver_json("ssp_bindings", engine, *args, "--stop", "1.5").items()}


def _renamed_sets(src, dst) -> None:
    """`src` with every ParameterSet named after its component: the export's old naming."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith(".ssv"):
                component = item.filename.rpartition("/")[2][:-len(".ssv")]
                data = data.replace(b'name="drc_b"', f'name="{component}"'.encode(), 1)
            zout.writestr(item, data)


def test_bindings_on_both_components_reach_ecos_libcosim_and_the_master(fmu_dir, tmp_path):
    import ctypes

    try:
        ctypes.CDLL("libtbb.so.12")
    except OSError as exc:
        pytest.fail(f"ecos needs the system library libtbb12 ({exc}): run 'bash .ci/setup' (the README's test "
                    "command does)")
    ssp = tmp_path / "bindings.ssp"
    assert driver_json("ssp_bindings", "export", str(ssp), "--fmu-dir", str(fmu_dir), "--stop", "1.5") == {"errors": []}
    with zipfile.ZipFile(ssp) as z:
        names = {ET.fromstring(z.read(n)).get("name") for n in z.namelist() if n.endswith(".ssv")}
    assert names == {"drc_b"}, "one ParameterSet name for the whole system"
    ours = bindings("master", "--fmu-dir", str(fmu_dir))
    plain = bindings("master", "--fmu-dir", str(fmu_dir), "--no-bindings")
    assert np.max(np.abs(ours["DRC.q_ref"] - plain["DRC.q_ref"])) > 0.05  # the bindings change the run
    ecos = bindings("ecos", str(ssp))
    lc = bindings("libcosim", str(ssp))
    np.testing.assert_allclose(ecos["time"], ours["time"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(lc["time"], ours["time"], rtol=0, atol=1e-12)
    for name in ("DRC.q_ref", "DRC.tau", "plant.q"):
        np.testing.assert_array_equal(ecos[name], ours[name], err_msg=f"ecos vs the FMPy master: {name}")
        # libcosim differs from the FMPy master at the plant solver's tolerance (see test_libcosim.py)
        assert np.max(np.abs(lc[name] - ours[name])) <= 1e-7, name
    # sets named after their components: ecos applies none of them and silently runs the defaults
    old = tmp_path / "per_component.ssp"
    _renamed_sets(ssp, old)
    assert np.max(np.abs(bindings("ecos", str(old))["DRC.q_ref"] - ours["DRC.q_ref"])) > 0.05
