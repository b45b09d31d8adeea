"""The CI examples run as a user runs them: ``pytest examples/ci`` in a fresh process, with the
plugin the package installs, on freshly built FMUs, against a reference recorded by
``drc-cosim reference record``; the same tests pass on libcosim; a broken reference fails
with a message naming the signal, where and by how much, and a plot that exists."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from drc_cosim.results import CsvWriter, read_csv

pytestmark = pytest.mark.fmu  # subprocesses running FMUs

PROJECT = Path(__file__).resolve().parents[1]
EXAMPLES = PROJECT / "examples" / "ci"
SIGNALS = ["plant.q", "plant.strain_follower", "controller.tau"]


def run(*args, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *map(str, args)], cwd=PROJECT, capture_output=True, text=True,
                          timeout=timeout)


def pytest_examples(fmu_dir, references, artifacts, *extra) -> subprocess.CompletedProcess:
    return run("-m", "pytest", EXAMPLES, "-q", "-p", "no:cacheprovider", f"--cosim-fmu-dir={fmu_dir}",
               f"--cosim-reference-root={references}", f"--cosim-artifacts={artifacts}", *extra)


@pytest.fixture(scope="module")
def references(fmu_dir, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("references")
    args = ["-m", "drc_fmu.cli", "reference", "record", EXAMPLES / "scenario.toml", "--fmu-dir", fmu_dir,
            "-o", root / "reference"]
    for signal in SIGNALS:
        args += ["--signal", signal]
    proc = run(*args)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return root


def test_the_recorded_reference_holds_the_run_the_scenario_and_the_fmus(references):
    import json

    folder = references / "reference"
    res = read_csv(folder / "reference.csv")
    assert res.columns == ["time", *SIGNALS] and len(res) == 2501
    meta = json.loads((folder / "scenario.json").read_text())
    assert meta["scenario"]["name"] == "ci_closed_loop" and meta["units"]["plant.q"] == "rad"
    assert meta["scenario"]["components"]["controller"]["start"]["q_end"] > 0  # the preset, resolved
    fmus = json.loads((folder / "fmus.json").read_text())
    assert set(fmus) == {"controller", "plant"} and all(len(f["guid"]) >= 32 and len(f["sha256"]) == 64
                                                        for f in fmus.values())


@pytest.mark.parametrize("master, isolate", [("fmpy", False),
                                             pytest.param("libcosim", True, marks=pytest.mark.slow)])  # ~20 s
def test_the_examples_pass_on_both_masters(fmu_dir, references, tmp_path, master, isolate):
    # in one process (the default), and each run in its own child process (--cosim-isolate)
    proc = pytest_examples(fmu_dir, references, tmp_path / "artifacts", f"--cosim-master={master}",
                           *(["--cosim-isolate"] if isolate else []))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert re.search(r"\b7 passed\b", proc.stdout), proc.stdout


def test_a_broken_reference_fails_with_an_actionable_message(fmu_dir, references, tmp_path):
    broken = tmp_path / "broken"
    res = read_csv(references / "reference" / "reference.csv")
    (broken / "reference").mkdir(parents=True)
    for name in ("scenario.json", "fmus.json"):
        (broken / "reference" / name).write_bytes((references / "reference" / name).read_bytes())
    data = res.data.copy()
    data[:, res.columns.index("plant.strain_follower")] *= 1.3  # the change a reference test exists to catch
    with CsvWriter(broken / "reference" / "reference.csv", res.columns) as w:
        for row in data:
            w.write(row)
    proc = pytest_examples(fmu_dir, broken, tmp_path / "artifacts")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert re.search(r"\b1 failed, 6 passed\b", proc.stdout), proc.stdout
    match = re.search(r"plant\.strain_follower left the reference band at t = [\d.]+ s; farthest out at t = [\d.]+ s: "
                      r"-?[\d.]+ µε, [\d.]+ µε outside the band .*?; plot: (\S+\.png)", proc.stdout)
    assert match, proc.stdout
    assert Path(match.group(1)).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "plant.q left" not in proc.stdout and "controller.tau left" not in proc.stdout  # only what changed
