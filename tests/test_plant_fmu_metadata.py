"""What `fmpy info` and `fmpy simulate` show a user of the plant FMU: its description, its default
experiment and the output interval FMPy derives from it (fmpy's own command line, in a subprocess)."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description

from helpers import fmpy_cli

pytestmark = pytest.mark.fmu

EXAMPLE = "fmus/examples/q_ref_step.csv"


@pytest.fixture(scope="module")
def plant_fmu(fmu_dir):
    return fmu_dir / "FlexibleFourBar.fmu"


def test_description_is_the_documentation_pages_first_line(plant_fmu):
    import zipfile

    md = read_model_description(str(plant_fmu))
    page = zipfile.ZipFile(plant_fmu).read("documentation/index.html").decode()
    assert md.description and md.description.startswith("Flexible four-bar linkage")
    assert f"<p>{md.description}" in page                 # the page opens with the same sentence
    proc = fmpy_cli("info", str(plant_fmu))
    assert proc.returncode == 0 and md.description in proc.stdout and "Description        None" not in proc.stdout


def test_default_experiment_and_the_rows_fmpy_writes(plant_fmu, tmp_path):
    """stepSize = the 1 ms communication step; FMPy caps a run at 1000 output intervals, so over the
    default 2.5 s it writes every 4 ms, and every 1 ms with --output-interval 0.001."""
    experiment = read_model_description(str(plant_fmu)).defaultExperiment
    assert (float(experiment.startTime), float(experiment.stopTime), float(experiment.stepSize)) == (0.0, 2.5, 1e-3)
    for extra, interval in (((), 4e-3), (("--output-interval", "0.001"), 1e-3)):
        out = tmp_path / f"rows_{interval:g}.csv"
        proc = fmpy_cli("simulate", str(plant_fmu), "--input-file", EXAMPLE, "--output-file", str(out), *extra)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        data = np.genfromtxt(out, delimiter=",", names=True)
        assert np.allclose(np.diff(data["time"]), interval) and data["time"][-1] == pytest.approx(2.5)
        assert abs(data["q"][-1] - 0.7) < 1e-3            # the example is the paper's move


@pytest.mark.parametrize("model", ["DelayedReferenceControl", "FlexibleFourBar"])
def test_released_variables_keep_their_value_references(fmu_dir, model):
    """A tool that wired an FMU by valueReference (an SSP, a libcosim config, a C host) keeps working after
    an update: every variable of `tests/data/fmu_value_references.json` (the released FMUs' table) has the
    same valueReference, type and causality in the FMU built now. New variables are fine; they take the
    numbers after the released ones, so a new parameter is declared after the existing ones (the
    generator numbers variables in declaration order). Changing a released number is a breaking change for
    the CHANGELOG, and then this table is rewritten from the new build."""
    import json
    from pathlib import Path

    released = json.loads((Path(__file__).resolve().parent / "data" / "fmu_value_references.json")
                          .read_text(encoding="utf-8"))[model]
    built = {v.name: [int(v.valueReference), v.type, v.causality]
             for v in read_model_description(str(fmu_dir / f"{model}.fmu")).modelVariables}
    moved = {name: (was, built.get(name)) for name, was in released.items() if built.get(name) != was}
    assert not moved, f"{model}: released variables changed (released, now): {moved}"
    new = sorted(v[0] for n, v in built.items() if n not in released)
    assert not new or new[0] > max(v[0] for v in released.values()), f"{model}: new variables numbered among the released"
