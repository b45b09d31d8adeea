"""Both FMUs pass two independent checkers: `fmpy validate` and fmu-manipulation-toolbox's
`fmutool -check` (FMI 2.0 XSD plus semantic rules: causality/variability/initial/start
combinations, unique names, ModelStructure outputs). A deliberately broken copy must fail
the same checks, so a passing check means something.
"""

import re
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile

import pytest

from helpers import fmpy_cli

pytestmark = pytest.mark.fmu

MODELS = ("DelayedReferenceControl", "FlexibleFourBar")


@pytest.fixture(params=MODELS)
def fmu(request, fmu_dir):
    return fmu_dir / f"{request.param}.fmu"   # built by conftest's fmu_dir, which fails the suite otherwise


def fmutool_check(path):
    proc = subprocess.run([sys.executable, "-m", "fmu_manipulation_toolbox.cli.fmutool", "-input", str(path),
                           "-check"], capture_output=True, text=True, timeout=300)
    return proc.returncode, proc.stdout + proc.stderr


def broken_copy(src, dst):
    """`src` with its first input declared variability="fixed", which FMI 2.0 forbids for inputs."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                text, n = re.subn(r'causality="input" variability="continuous"', 'causality="input" variability="fixed"',
                                  text, count=1)
                assert n == 1, "the FMU has no continuous input to break"
                data = text.encode()
            zout.writestr(item, data)
    return dst


def test_fmpy_validate_passes(fmu):
    proc = fmpy_cli("validate", str(fmu))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "No problems found" in proc.stdout


def test_fmutool_check_passes(fmu):
    rc, out = fmutool_check(fmu)
    assert rc == 0, out
    assert "compliant with FMI-2.0" in out and "No semantic error" in out, out
    assert "ERROR" not in out, out


def test_checkers_reject_a_broken_copy(fmu, tmp_path):
    bad = broken_copy(fmu, tmp_path / fmu.name)
    rc, out = fmutool_check(bad)
    assert rc != 0 and "variability='fixed' cannot be combined" in out, out
    proc = fmpy_cli("validate", str(bad))
    assert proc.returncode != 0, proc.stdout + proc.stderr



def test_plant_outputs_declare_no_direct_feedthrough(fmu_dir):
    """<ModelStructure>: every output of the plant is listed with dependencies="" (description.model_description:
    outputs are states of the plant's integrator, changed only by fmi2DoStep)."""
    with zipfile.ZipFile(fmu_dir / "FlexibleFourBar.fmu") as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    variables = list(root.iter("ScalarVariable"))
    outputs = {str(i + 1) for i, sv in enumerate(variables) if sv.get("causality") == "output"}
    unknowns = {u.get("index"): u.get("dependencies") for u in root.iterfind("ModelStructure/Outputs/Unknown")}
    assert set(unknowns) == outputs and len(outputs) >= 5
    assert all(deps == "" for deps in unknowns.values()), unknowns
