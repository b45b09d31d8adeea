"""The design command's library call: the correction from the linearized closed loop."""

import json

import numpy as np
import pytest

from drc_fmu.control import correction_design as cd
from drc_fmu.control.design import parameter_set

EXAMPLE = cd.__file__.rsplit("/drc_fmu/", 1)[0] + "/fmus/examples/two_axis_arm.json"


def test_the_truncated_plant_keeps_the_loops_band():
    full = cd.four_bar_plant(0.35).select("q_ref", ["strain_crank", "strain_follower"])
    small = cd.truncated(full, cd.CUTOFF)
    assert len(small.states) < len(full.states) / 3
    w = np.array([1.0, 10.0, 46.0, 100.0, 210.0])
    for out in ("strain_crank", "strain_follower"):
        np.testing.assert_allclose(small.frequency_response(w, "q_ref", out), full.frequency_response(w, "q_ref", out),
                                   rtol=2e-3)


def test_the_loop_without_correction_has_the_servos_documented_first_mode():
    plant = cd.truncated(cd.four_bar_plant(0.35).select("q_ref", ["strain_crank", "strain_follower"]), cd.CUTOFF)
    modes, zeta = cd._target_modes(plant, 2.5)
    assert modes[0] == pytest.approx(46.2, abs=0.1) and zeta == pytest.approx(0.058, abs=1e-3)


def test_the_correction_block_is_the_filter_behind_the_delay():
    block = cd.correction_block([[20.0, 0.0]], ("crank", "follower"), ("crank",), 35.0, 0.7, 10.0, 1.5e-3)
    from drc_fmu.control.correction import frequency_response

    w = np.array([5.0, 35.0, 120.0])
    got = block.frequency_response(w, "strain_crank", "dq_crank")
    want = 20.0 * frequency_response(w, 35.0, 0.7, 10.0) * np.exp(-1j * w * 1.5e-3)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_a_20_urad_per_ue_crank_correction_damps_the_first_mode_and_its_sign_matters():
    params = parameter_set("b")
    cases = [c for c in cd._four_bar_cases(params, [0.35], 2.5) if c.condition in ("nominal", "payload_20")]
    for gain, low, high in ((20.0, 0.13, 0.35), (-20.0, -1.0, 0.0)):
        for case in cases:
            row = cd.evaluate(case, gain * np.array([[1.0, 0.0]]), 35.0, 0.7, 10.0, 1.5e-3, params.gauges,
                              params.actuators, with_margins=gain > 0)
            assert low <= row["zeta"] <= high, (gain, case.condition, row["zeta"])
            if gain > 0:
                assert row["stable"] and cd._robust(row), row


@pytest.mark.slow
def test_design_of_the_four_bar_reaches_its_target_and_writes_preset_and_figure(tmp_path):
    result = cd.design(target_zeta=0.15, postures=2, preset="mine", directory=tmp_path,
                       figure=tmp_path / "design.png")
    assert result.reached and set(result.gains) == {"dq_gain_crank"}
    selection = [r for r in result.table if r["selection"]]
    assert len(selection) == 8 and min(r["zeta"] for r in selection) >= 0.15
    assert all(cd._robust(r) for r in selection)
    assert any(not r["selection"] for r in result.table)          # held-out conditions reported
    preset = json.loads((tmp_path / "mine.json").read_text())
    assert preset["dq_enabled"] and preset["dq_gain_crank"] == pytest.approx(result.gains["dq_gain_crank"], rel=1e-5)
    assert (tmp_path / "design.png").stat().st_size > 10_000
    assert "target zeta 0.15 reached" in result.lines()[0]


@pytest.mark.slow
def test_design_of_a_mechanism_given_to_build_drc():
    result = cd.design(EXAMPLE, target_zeta=0.1, zp=1.0)
    assert result.reached
    row = result.table[0]
    assert row["stable"] and row["zeta"] >= 0.1 > row["zeta_open"]
    assert set(result.gains) <= {f"dq_gain_{a}_{g}" for a in ("shoulder", "elbow") for g in ("root", "mid", "tip")}


@pytest.mark.parametrize("kw, text", [
    (dict(target_zeta=-0.1), "target_zeta = -0.1 rejected: must be in (0, 1)"),
    (dict(target_zeta=1.5), "target_zeta = 1.5 rejected"),
    (dict(zp=0.0), "zp = 0.0 rejected: must be in (0, inf)"),
    (dict(postures=0), "postures = 0 rejected"),
])
def test_bad_design_targets_are_refused(kw, text):
    with pytest.raises(ValueError, match=text.replace("(", r"\(").replace(")", r"\)")):
        cd.design(**kw)
