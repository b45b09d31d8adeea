"""SSP 1.0 export of a scenario: schema-valid, self-contained, and it runs in libcosim with
the parameters bound in the .ssd. FMPy's own SSP runner ignores those bindings (checked
here, so the day FMPy starts honouring them the test says so), and the project's
workaround passes them explicitly.
"""

import xml.etree.ElementTree as ET
import zipfile

import numpy as np
import pytest

from helpers import PROJECT, run_json

pytestmark = pytest.mark.fmu  # builds FMUs and runs them in subprocesses

PROBE = PROJECT / "tests" / "glue" / "glue_probe.py"
SCENARIO = PROJECT / "cosim" / "scenarios" / "paper_b.toml"
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"


@pytest.fixture(scope="module")
def probe_ssp(tmp_path_factory):
    from pythonfmu.builder import FmuBuilder

    from cosim.ssp import export
    from drc_fmu.fmi.build import BUILD_OPTIONS, PACKAGE_DIR

    folder = tmp_path_factory.mktemp("probe_ssp")
    fmu = folder / "GlueProbe.fmu"
    FmuBuilder.build_FMU(PROBE, dest=fmu, project_files=[PACKAGE_DIR], **BUILD_OPTIONS)
    return export({"components": {"a": {"fmu": fmu, "start": {"gain": 2.0, "u": 1.0, "w": [3.0, 4.0], "on": False}},
                                  "b": {"fmu": fmu, "start": {"gain": 0.5}}},
                   "connections": {"a.y": "b.u"}, "step": 0.1, "stop_time": 1.0, "name": "probe"},
                  folder / "probe.ssp")


def test_export_is_schema_valid_and_self_contained(probe_ssp):
    from cosim.ssp import validate

    assert validate(probe_ssp) == []
    with zipfile.ZipFile(probe_ssp) as z:
        names = set(z.namelist())
        ssv = ET.fromstring(z.read("resources/a.ssv"))
    assert names == {"SystemStructure.ssd", "resources/a.ssv", "resources/b.ssv", "resources/GlueProbe.fmu"}
    values = {p.get("name"): p[0] for p in ssv.iter(f"{SSV}Parameter")}
    assert values["gain"].get("value") == "2.0" and values["w[2]"].get("value") == "4.0"
    assert values["on"].tag == f"{SSV}Boolean" and values["on"].get("value") == "false"


def test_validation_reports_a_broken_ssd(probe_ssp, tmp_path):
    from cosim.ssp import validate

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


# libcosim and FMPy each get their own interpreter: with pythonfmu FMUs loaded by both in one
# process, the process can abort at exit ("corrupted double-linked list", seen once in ~10 runs)
BINDINGS_LIBCOSIM = """
import json
from cosim import ssp
lc = ssp.run_libcosim(r"{path}", 0.1)
print(json.dumps({{"lc_time": lc.time.tolist(), "lc_a": lc["a.y"].tolist()}}))
"""
BINDINGS_FMPY = """
import json
from cosim import ssp
ignored = ssp.run_fmpy(r"{path}", 0.1, 1.0, apply_bindings=False)
bound = ssp.run_fmpy(r"{path}", 0.1, 1.0)
print(json.dumps({{"ignored": ignored["a.y"].tolist(), "bound": bound["a.y"].tolist(),
                  "bound_b_u": bound["b.u"].tolist()}}))
"""


def test_libcosim_applies_the_bindings_fmpy_ignores_them_and_the_workaround_fixes_it(probe_ssp):
    out = {**run_json(BINDINGS_LIBCOSIM.format(path=probe_ssp)), **run_json(BINDINGS_FMPY.format(path=probe_ssp))}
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


PAPER = """
import json, numpy as np
from cosim.scenario import load_scenario
exp = load_scenario(r"{scenario}", fmu_dir=r"{fmu_dir}", overrides={{"stop_time": 1.5}})
names = ["plant.q", "DRC.tau", "plant.strain_crank", "plant.strain_follower"]
if "{master}" == "libcosim":
    from cosim import ssp
    path = ssp.export(exp, r"{out}")
    errors = ssp.validate(path)
    data = ssp.run_libcosim(path, exp.step, record=names).data
elif "{master}" == "fmpy_ssp":
    from cosim import ssp
    res = ssp.run_fmpy(r"{out}", exp.step, exp.stop_time)
    errors, data = [], np.column_stack([res["time"], res["DRC.q_ref"], res["plant.strain_crank"]])
else:
    from cosim.master import run
    exp.record = names
    errors, data = [], np.asarray(run(exp, log_sink=None).data)
print(json.dumps({{"errors": errors, "data": data.tolist()}}))
"""


def test_paper_scenario_ssp_runs_in_libcosim_like_the_fmpy_master(fmu_dir, tmp_path):
    if not all((fmu_dir / f"{m}.fmu").exists() for m in ("DelayedReferenceControl", "FlexibleFourBar")):
        pytest.skip("both FMUs are needed for the paper scenario")
    args = dict(scenario=SCENARIO, fmu_dir=fmu_dir, out=tmp_path / "paper_b.ssp")
    out = run_json(PAPER.format(master="libcosim", **args))
    ref = np.array(run_json(PAPER.format(master="fmpy", **args))["data"])
    assert out["errors"] == []
    lc = np.array(out["data"])
    np.testing.assert_allclose(lc[:, 0], ref[1:, 0], atol=1e-12)  # libcosim rows start after step 1
    # FMPy's own SSP runner, given the bindings by the workaround, runs the same loop; its row
    # labelled t holds the values at t + h, and it only records connectors (no plant.q)
    fs = np.array(run_json(PAPER.format(master="fmpy_ssp", **args))["data"])
    assert fs.shape[0] >= lc.shape[0]
    assert np.max(np.abs(fs[: lc.shape[0], 2] - lc[:, 3])) <= 1e-8
    assert np.max(np.abs(fs[:, 2])) > 1e-4
    # libcosim vs the FMPy master differ at the plant solver's tolerance (see test_libcosim.py)
    for i, tol in enumerate((1e-7, 1e-7, 1e-8, 1e-8), start=1):
        assert np.max(np.abs(ref[:, i])) > 100 * tol
        assert np.max(np.abs(lc[:, i] - ref[1:, i])) <= tol
