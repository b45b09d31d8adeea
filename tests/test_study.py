"""The comparison study on a handful of runs: its results, its resumption, its Dask path.

The default study (thousands of runs) is not run here: `drc-cosim compare` runs it. These tests
read the tiny study (17 runs, two stages), run once per test run on a two-worker LocalCluster
(tests/conftest.py ``tiny_study``, shared with the README's ``compare`` step), and check what a
physicist would expect of its numbers, then that an interrupted results file is resumed
without re-running what it holds, and that the sweep's plain-Python plant is the plant FMU.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from drc_fmu.study import design
from drc_fmu.study.runner import point_id, run_point
from drc_fmu.study.sweep import read_records, run_sweep

pytestmark = pytest.mark.fmu   # Dask worker processes, and an FMU in the last test


@pytest.fixture(scope="module")
def tiny(tiny_study):
    result = json.loads((tiny_study.parents[1] / "result.json").read_text())   # beside out/study: conftest
    records = read_records(tiny_study / "runs.jsonl")
    return tiny_study, result, {(r["label"], r["condition"]): r for r in records}


def test_tiny_study_results_are_physical(tiny):
    _, result, rec = tiny
    s = design.tiny_study()
    # stage one: 3 open-loop families x 2 durations x 2 conditions + 3 DRC configurations on the selection
    # set; stage two: the selected configuration and DRC b on the report set
    assert result["runs"] == len(rec) == 3 * 2 * 2 + 3 + 2
    assert all(r["error"] is None for r in rec.values())
    nominal = {lab: r for (lab, c), r in rec.items() if c == "nominal"}
    inner, slow = nominal["trapezoid T=0.60"], nominal["trapezoid T=0.80"]
    # the planned trapezoid arrives a few ms after its planned end (servo lag); 0.2 s longer, ~0.17 s later
    assert 0.0 < inner["added_time"] < 0.03
    assert 0.12 < slow["added_time"] - inner["added_time"] < 0.2
    # a slower move and a ZV shaper both lower the peak; the shaper designed on this mode kills the residual
    assert slow["peak_crank"] < 0.7 * inner["peak_crank"]
    assert nominal["zv T=0.60"]["residual_rms_common_crank"] < 0.3 * inner["residual_rms_common_crank"]
    # the residual decays at the first mode's zeta omega (0.06 x 48.8 rad/s at the end posture)
    assert 2.3 < inner["decay_crank"] < 3.3
    # the open-loop planners never delay: tau = 0; the DRC does
    assert inner["peak_tau"] == 0.0 and rec[("drc b", "EI_-20")]["peak_tau"] > 0.1
    # EI -20 %: a softer arm bends more under the same move, the nominal ZV is mistuned, the robust SI is not
    soft = {lab: r for (lab, c), r in rec.items() if c == "EI_-20"}
    assert soft["trapezoid T=0.60"]["peak_crank"] > inner["peak_crank"]
    assert soft["zv T=0.60"]["residual_rms_common_crank"] > 2 * nominal["zv T=0.60"]["residual_rms_common_crank"]
    assert soft["si-band T=0.60"]["residual_rms_common_crank"] < 0.6 * soft["zv T=0.60"]["residual_rms_common_crank"]
    # held out: only the selected configuration (and the reference) ran on the report condition
    drc_report = {lab for (lab, c) in rec if c == "EI_-20" and lab.startswith("drc")}
    assert drc_report == {result["selected"]["drc"]["label"], "drc b"}
    assert set(s.selection) == {"nominal"}


def test_interrupted_sweep_resumes_only_the_missing_runs(tiny, tmp_path):
    out, _, rec = tiny
    points = design.stage_one(design.tiny_study())
    lines = (out / "runs.jsonl").read_text().splitlines()
    ids = {point_id(m, c) for m, c in points}
    first = [line for line in lines if json.loads(line)["id"] in ids]
    partial = tmp_path / "runs.jsonl"
    # three finished runs and a fourth torn mid-write, as a killed sweep leaves the file
    partial.write_text("\n".join(first[:3]) + "\n" + first[3][: len(first[3]) // 2])
    kept = {json.loads(line)["id"] for line in first[:3]}
    records = run_sweep(points, partial, plain=True, quiet=True)
    got = [r["id"] for r in read_records(partial)]
    assert len(got) == len(points) and set(got) == ids
    assert set(got[:3]) == kept                       # nothing finished was re-run
    # the resumed runs are the same numbers: runs are deterministic
    for r in records:
        assert r["peak_crank"] == rec[(r["label"], r["condition"])]["peak_crank"]
    assert len(run_sweep(points, partial, plain=True, quiet=True)) == len(points)
    assert len(read_records(partial)) == len(points)


def test_compare_command_writes_tables_figures_and_a_verdict(tiny, capsys, tmp_path, monkeypatch):
    """Resuming every run: the analysis, its tables and the two figures, drawn in this process (no cluster is
    started for a call with nothing to run and two figures) and the same PNG bytes as the shared run's."""
    import shutil

    import dask.distributed

    from drc_fmu.cli import main

    def no_cluster(*args, **kwargs):
        raise AssertionError("a LocalCluster was started although every run was in the results file")

    monkeypatch.setattr(dask.distributed, "LocalCluster", no_cluster)

    shared, result, rec = tiny
    out = tmp_path / "study"   # the shared folder is only read: the command resumes a copy of its runs
    out.mkdir()
    shutil.copy2(shared / "runs.jsonl", out / "runs.jsonl")
    assert main(["compare", "-o", str(out), "--study", "tiny", "--workers", "1", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert f"compare: {len(rec)} runs (0 failed); this call ran 0" in text
    assert result["ran"] == len(rec) and result["failed"] == 0   # the shared run ran them all
    # one report condition and no noise or pulse conditions: the verdict must not pass for the goal's
    assert "PARTIAL study (no model_noisy, initial_vibration, disturbance, noise_floor" in text
    assert "headline (best on the selection set nominal): drc " in text
    goal = (out / "goal.md").read_text()
    assert "model: residual RMS crank factor" in goal
    summary = json.loads((out / "summary.json").read_text())
    assert summary["selection"] == ["nominal"] and summary["report"] == ["EI_-20"]
    for name in ("pareto_nominal.png", "pareto_EI_-20.png", "table.csv", "conditions.csv", "selection.csv"):
        assert (out / name).stat().st_size > 1000 or name.endswith(".csv")
    for name in ("pareto_nominal.png", "pareto_EI_-20.png"):
        assert (out / name).read_bytes() == (shared / name).read_bytes(), name   # the shared run drew it on workers


def test_a_failing_point_is_recorded_not_raised():
    r = run_point({"family": "nonsense", "t_motion": 0.6}, "nominal")
    assert r["error"].startswith("ValueError: method family = 'nonsense' must be one of trapezoid")
    assert "peak_crank" not in r


@pytest.mark.parametrize("method", [{"family": "drc", "t_motion": 0.6, "preset": "b"},
                                    {"family": "corr-cycloidal", "t_motion": 0.7, "dq_gain_crank": 20.0},
                                    {"family": "drc-zvd", "t_motion": 0.6, "preset": "b"}],
                         ids=lambda m: m["family"])
def test_the_studys_c_law_gives_the_python_laws_records(method, monkeypatch):
    """The study runs its DRC controllers with the C law (`loop.drc_block`); a run's record is the Python
    law's bit for bit (every metric), here under gauge noise and model error, where the correction acts."""
    from drc_fmu.control.drc import DelayedReferenceControl
    from drc_fmu.control.native_law import NativeControl
    from drc_fmu.study import loop
    from drc_fmu.study.methods import reference_block

    fast = run_point(method, "EI_-20+noise")
    block, _, _ = reference_block(method)
    assert isinstance(block, NativeControl)
    monkeypatch.setattr(loop, "drc_block", DelayedReferenceControl)
    oracle = run_point(method, "EI_-20+noise")
    assert fast["error"] is None and oracle["error"] is None, (fast["error"], oracle["error"])
    metrics = [k for k in oracle if k not in ("wall", "cpu")]
    assert len(metrics) > 15 and {k: fast[k] for k in metrics} == {k: oracle[k] for k in metrics}


def test_study_plant_is_the_plant_fmu(fmu_dir):
    """The sweep's plain-Python plant vs the plant FMU driven step by step through FMPy's FMU2Slave
    with the same reference: the FMU runs the same Python, so they are bit-identical. (The DRC FMU
    is C; its own tests hold it to 1e-12 of the Python law, so a closed-loop FMU comparison would
    need that tolerance; the study's loop uses the Python DRC.)"""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from drc_fmu.study.loop import plant_block, run_loop
    from drc_fmu.study.methods import reference_block

    ref, _, _ = reference_block({"family": "zv", "t_motion": 0.6})
    py = run_loop(ref, plant_block(), False, 1.5)
    path = str(fmu_dir / "FlexibleFourBar.fmu")
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    names = ("q", "strain_crank", "strain_follower", "motor_torque")
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName="study_plant")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    rows = [fmu.getReal([vr[n] for n in names])]
    for k in range(len(py["time"]) - 1):
        fmu.setReal([vr["q_ref"]], [py["DRC.q_ref"][k]])
        fmu.doStep(py["time"][k], 1e-3)
        rows.append(fmu.getReal([vr[n] for n in names]))
    fmu.terminate()
    fmu.freeInstance()
    rows = np.array(rows)
    for i, name in enumerate(names):
        assert np.max(np.abs(py[f"plant.{name}"])) > 0
        assert np.array_equal(rows[:, i], py[f"plant.{name}"]), name


def test_tune_is_deterministic_and_its_preset_reproduces_the_run(tmp_path):
    from drc_fmu.control import design

    from drc_fmu.study import tune

    grid = {"gain_scale": (0.48, 0.96), "psi": (1e-3,), "I_cut": (0.15,), "gauge_ratio": (1.0,)}
    first = tune.tune(results=tmp_path / "a.jsonl", grid=grid, rounds=1, plain=True, quiet=True)
    again = tune.tune(results=tmp_path / "b.jsonl", grid=grid, rounds=1, plain=True, quiet=True)
    params, record, baseline, j = first
    assert (params, j) == (again[0], again[3])
    # the stated objective: the worse gauge's peak relative to the inner loop, within the budget
    assert j == max(record[f"peak_{g}"] / baseline[f"peak_{g}"] for g in ("crank", "follower"))
    assert record["added_time"] <= 0.15 and record["peak_tau"] <= 0.5 and j < 0.65
    path = tune.write_preset("trial", params, record, baseline, "peak", 0.15, 0.5, directory=tmp_path)
    preset = json.loads(path.read_text())
    assert preset["base"] == "b" and set(preset) >= {"gain_scale", "psi", "I_cut", "k_follower"}
    # the preset's arguments give the parameters of the tuned run, so `run`, `paper` and the FMU builds
    # that read a preset get exactly this controller
    args = {k: v for k, v in preset.items() if not k.startswith("_") and k != "base"}
    from drc_fmu.study.methods import drc_parameters

    from_preset = design.fmu_start_values(design.parameter_set("b", **args))
    tuned = design.fmu_start_values(drc_parameters(record["method"]))
    assert from_preset.keys() == tuned.keys()
    numbers = [k for k, v in tuned.items() if isinstance(v, float)]
    assert numbers and {k: from_preset[k] for k in numbers} == pytest.approx({k: tuned[k] for k in numbers}, rel=1e-9)
    assert {k: from_preset[k] for k in tuned if k not in numbers} == {k: v for k, v in tuned.items() if k not in numbers}
