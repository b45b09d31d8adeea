"""The paper job's set-up, without running it (the runs: test_readme_commands.py and test_install.py)."""

import csv

import numpy as np

from drc_fmu.control.parameters import PAPER_GAUGES
from drc_fmu.paper.job import load_paper, static_strain_tables, write_static_strain


def test_the_job_has_five_runs_of_one_move_and_the_drcs_gauges():
    job = load_paper()
    assert [r["name"] for r in job["runs"]] == ["inner", "drc_a", "drc_b", "drc_c", "drc_tuned"]
    assert set(job["signals"]["gauges"]) == set(PAPER_GAUGES)
    assert job["signals"]["gauges"]["crank"] == "plant.strain_crank"
    assert job["maneuver"] == {"q_start": 0.0, "q_end": 0.7, "t_start": 0.5, "t_motion": 0.6}


def test_static_strain_file_is_keyed_by_the_crank_angle_to_three_decimals(tmp_path):
    tables = static_strain_tables(q_grid=np.array([0.0, 0.35, 0.7]))
    path = write_static_strain(tables, tmp_path / "static_strain.csv")
    rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    assert rows[0] == ["q", "static_crank", "static_follower", "static_coupler"]
    assert [r[0] for r in rows[1:]] == ["0.000", "0.350", "0.700"]
    # gravity bends the horizontal crank so that its +y face stretches (docs/design.md §1)
    assert float(rows[1][1]) > 0 and abs(float(rows[3][1]) - tables["crank"][1][2]) == 0
