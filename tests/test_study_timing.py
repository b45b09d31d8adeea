"""The idle-core estimate scales the sample's mean CPU per run to the study's run counts."""

import pytest

from drc_fmu.study.timing import estimate


def test_estimate_scales_each_stage_and_divides_by_the_cores():
    runs = [{"stage": "one", "cpu": 0.2}, {"stage": "one", "cpu": 0.4}, {"stage": "two", "cpu": 1.0}]
    e = estimate(runs, n_one=100, n_two=10, cores=2)
    assert e["cpu_per_run_one"] == pytest.approx(0.3) and e["cpu_per_run_two"] == pytest.approx(1.0)
    assert e["sweep_cpu"] == pytest.approx(100 * 0.3 + 10 * 1.0)
    assert e["sweep_wall_idle"] == pytest.approx(20.0)
