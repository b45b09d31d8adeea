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
