"""drc_fmu.paper.report: summary.csv keeps every digit in SI, summary.md prints each column to what it means."""

from __future__ import annotations

import csv

import pytest

from drc_fmu.paper.report import (STRAIN_UNIT, SUMMARY_COLUMNS, Column, column, format_cell, format_change,
                          format_value, markdown_table, read_summary, write_summary)

# The paper summary before the refactor (tests/data/paper_summary_v0.1.csv), two rows of it.
ROWS = [
    {"name": "inner", "label": "inner loop alone", "rise_time": 0.34483839124142057,
     "settling_time": 0.6089294363050197, "final_error": -1.3290689160339042e-07, "peak_tau": 0.0,
     "peak_crank": 0.00015026693807198554, "rms_crank": 3.4063330985036236e-05,
     "residual_crank": 6.141415763078641e-05, "peak_follower": 7.292563566739378e-06,
     "rms_follower": 1.6453805952421487e-06, "residual_follower": 3.439540011166533e-06,
     "peak_torque": 2.9080909709676996},
    {"name": "drc_b", "label": "DRC b", "rise_time": 0.3699, "settling_time": float("nan"),
     "final_error": -8.808e-08, "peak_tau": 0.15145, "peak_crank": 9.802e-05, "rms_crank": 2.334e-05,
     "residual_crank": 2.964e-05, "peak_follower": 5.066e-06, "rms_follower": 1.108e-06,
     "residual_follower": 1.61e-06, "peak_torque": 2.305, "reference_arrival": 1.2512},
]


def test_each_kind_of_value_is_printed_in_its_unit_and_precision():
    assert format_value(0.34483839124142057, column("rise_time")) == "0.345"
    assert format_value(0.00015026693807198554, column("peak_crank")) == "150.3"
    assert format_value(7.292563566739378e-06, column("peak_follower")) == "7.3"
    assert format_value(-1.3290689160339042e-07, column("final_error")) == "-0.13"
    assert format_value(2.9080909709676996, column("peak_torque")) == "2.91"
    assert format_value(float("nan"), column("settling_time")) == "n/a"
    assert format_value(None, column("settling_time")) == "n/a"


def test_a_value_that_rounds_to_zero_has_no_sign():
    assert format_value(-1e-9, column("final_error")) == "0.00"
    assert format_value(-0.0, column("peak_tau")) == "0.000"
    assert format_value(-4e-8, column("peak_crank")) == "0.0"


def test_changes_against_the_baseline_in_whole_percent():
    assert format_change(9.802e-05, 0.00015026693807198554) == "(-35 %)"
    assert format_change(1.2, 1.0) == "(+20 %)"
    assert format_change(1.0, 0.0) == "" and format_change(float("nan"), 1.0) == ""
    assert format_cell("peak_crank", 9.802e-05, 0.00015026693807198554) == "98.0 (-35 %)"
    assert format_cell("peak_tau", 0.15145, 0.0) == "0.151"  # times carry no change


def test_strain_columns_use_one_unit_spelling():
    strains = [c for c in SUMMARY_COLUMNS if c.scale == 1e6 and c.unit != "µrad"]
    assert strains and all(c.unit == STRAIN_UNIT and c.header.endswith(f"[{STRAIN_UNIT}]") for c in strains)
    with pytest.raises(KeyError, match="peak_crank"):
        column("peak_crankk")


def test_markdown_table_rows_and_columns(tmp_path):
    table = markdown_table(ROWS)
    head, rule, inner, drc = table.splitlines()
    assert head.startswith("| run | peak dyn. crank [µε] | peak dyn. follower [µε] |")
    assert rule == "|---" * (head.count("|") - 1) + "|"
    assert inner.startswith("| inner loop alone | 150.3 | 7.3 | 34.1 | 1.6 |")
    assert "61.4" not in table  # the per-run residual (own arrival) flatters the slower run: CSV only
    assert "-0.13 |" in inner and "-0.0001329" not in table
    assert drc.startswith("| DRC b | 98.0 (-35 %) | 5.1 (-31 %) | 23.3 (-31 %) | 1.1 (-33 %) |")
    assert "| n/a |" in drc
    assert "reference_arrival" not in table  # no column declared for it: CSV only


def test_write_summary_keeps_full_precision_si_in_the_csv(tmp_path):
    table = write_summary(ROWS, tmp_path)
    with open(tmp_path / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["run"] for r in rows] == ["inner", "drc_b"]
    for key in ("rise_time", "final_error", "peak_crank", "peak_torque"):
        assert float(rows[0][key]) == ROWS[0][key]  # repr round trip: every bit
    assert rows[1]["settling_time"] == "nan" and rows[0]["reference_arrival"] == "nan"
    assert float(rows[1]["reference_arrival"]) == 1.2512
    md = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert table in md and f"{STRAIN_UNIT} = microstrain" in md


def test_a_column_added_by_another_owner_appears_in_both_tables(tmp_path, monkeypatch):
    added = Column("added_time", "added time", "s", 1.0, 3)
    monkeypatch.setattr("drc_fmu.paper.report.SUMMARY_COLUMNS", [*SUMMARY_COLUMNS, added])
    rows = [dict(ROWS[0], added_time=0.0), dict(ROWS[1], added_time=0.15149)]
    table = write_summary(rows, tmp_path)
    assert table.splitlines()[0].endswith("| added time [s] |")
    assert table.splitlines()[3].endswith("| 0.151 |")
    with open(tmp_path / "summary.csv") as f:
        assert float(list(csv.DictReader(f))[1]["added_time"]) == 0.15149


def test_read_summary_gives_back_the_rows_for_a_table_of_chosen_columns(tmp_path):
    write_summary(ROWS, tmp_path)
    rows = read_summary(tmp_path / "summary.csv")
    assert rows[0]["peak_crank"] == ROWS[0]["peak_crank"] and rows[1]["label"] == "DRC b"
    table = markdown_table(rows, [column("peak_crank"), column("peak_tau")])
    assert table.splitlines()[0] == "| run | peak dyn. crank [µε] | peak tau [s] |"
    assert table.splitlines()[3] == "| DRC b | 98.0 (-35 %) | 0.151 |"
