"""Reference bands (drc_cosim.reference, FMPy's cross-check band) and the assertion helpers of
drc_cosim.testing, on synthetic signals whose violations are known by construction."""

import json
import re

import numpy as np
import pytest

from drc_cosim.reference import BAND, SCENARIO_JSON, compare, load_reference
from drc_cosim.results import CsvWriter, Results
from drc_cosim.testing import assert_peak_below, assert_settles, assert_within_reference, set_artifact_dir

T = np.linspace(0.0, 2.0, 2001)                       # 1 ms grid [s]
STRAIN = 10e-6 * np.sin(2 * np.pi * 2.0 * T)          # +-10 ue, range 20 ue -> band +-2 ue (dy = 0.1)
Q = 0.7 * np.clip((T - 0.5) / 0.6, 0.0, 1.0)          # ramp 0 -> 0.7 rad over 0.5 .. 1.1 s


def results(strain=STRAIN, q=Q, t=T, name="synthetic"):
    res = Results(["time", "plant.strain_follower", "plant.q"], np.column_stack([t, strain, q]))
    res.name, res.units = name, {"plant.strain_follower": "1", "plant.q": "rad"}  # as a drc_cosim.api.Run has them
    return res


@pytest.fixture
def reference(tmp_path):
    folder = tmp_path / "reference"
    folder.mkdir()
    with CsvWriter(folder / "reference.csv", ["time", "plant.strain_follower", "plant.q"]) as w:
        for row in np.column_stack([T, STRAIN, Q]):
            w.write(row)
    (folder / SCENARIO_JSON).write_text(json.dumps({"units": {"plant.strain_follower": "1", "plant.q": "rad"},
                                                    "band": BAND}))
    return folder


def test_the_reference_itself_is_inside_its_band(reference):
    result = compare(results(), reference)
    assert result.ok and result.signals == ["plant.strain_follower", "plant.q"], str(result)
    assert "all inside" in str(result)


def test_a_bump_is_found_where_it_is_and_by_how_much(reference, tmp_path):
    crest = 1.125  # the sine's crest (10 ue): the band's top there is 10 + dy * range = 12 ue
    bump = STRAIN + np.where(np.abs(T - crest) <= 0.005, 5e-6, 0.0)  # +5 ue for 10 ms at the crest
    result = compare(results(bump), reference, plot_dir=tmp_path / "plots")
    assert not result.ok and [v.signal for v in result.violations] == ["plant.strain_follower"]
    v = result.violations[0]
    assert crest - 0.005 <= v.first_time <= crest and abs(v.worst_time - crest) <= 0.005
    assert v.excess == pytest.approx(15e-6 - 12e-6, abs=0.05e-6) and v.value == pytest.approx(v.upper + v.excess)
    assert v.samples == np.count_nonzero(bump != STRAIN)  # every bumped sample, no other
    assert v.plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = str(v)
    assert re.search(r"plant\.strain_follower left the reference band at t = 1\.12 s; farthest out at "
                     r"t = 1\.12\d* s: 15 µε, 3 µε outside the band \[-?[\d.]+ µε, 12 µε\] \(10 samples outside\)",
                     text), text
    assert f"plot: {v.plot}" in text


def test_band_settings_a_short_run_and_a_missing_signal(reference):
    shifted = STRAIN + 1.5e-6  # inside the default band (2 ue), outside a band of dy = 0.05 (1 ue)
    assert compare(results(shifted), reference, ["plant.strain_follower"]).ok
    tight = compare(results(shifted), reference, ["plant.strain_follower"], dy=0.05)
    assert len(tight.violations) == 1 and tight.band["dy"] == 0.05
    short = results(t=T[:1001], strain=STRAIN[:1001], q=Q[:1001])
    problems = compare(short, reference).problems
    assert len(problems) == 1 and "covers t = 0 .. 1 s, the reference 0 .. 2 s" in problems[0]
    res = Results(["time", "plant.q"], np.column_stack([T, Q]))
    assert compare(res, reference).problems == ["plant.strain_follower: in the reference but not recorded by this run"]
    with pytest.raises(Exception, match="band dx = 0: must be an integer >= 1"):
        compare(results(), reference, dx=0)


def test_a_missing_reference_says_how_to_record_one(tmp_path):
    with pytest.raises(Exception, match=r"no reference at .*nowhere \(reference.csv missing\); record one with "
                                        r"`drc-cosim reference record SCENARIO -o "):
        load_reference(tmp_path / "nowhere")


def test_peak_limit_message_names_signal_value_limit_time_and_plot(tmp_path):
    set_artifact_dir(tmp_path)
    res = results(strain=STRAIN * 1.23)  # peak 12.3 ue at t = 0.125 s (first crest of the 2 Hz sine)
    assert assert_peak_below(res, "plant.strain_follower", 13, unit="µε") == pytest.approx(12.3e-6)
    with pytest.raises(AssertionError) as e:
        assert_peak_below(res, "plant.strain_follower", 10, unit="µε")
    message = str(e.value)
    assert message.startswith("plant.strain_follower peak 12.3 µε > limit 10 µε at t = 0.125 s;"), message
    plot = tmp_path / "synthetic-plant.strain_follower-peak.png"
    assert f"plot: {plot}" in message and plot.read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(AssertionError, match=r"peak 12.3 µε > limit 10 µε at t = 1.125 s \(window t = 1 .. 2 s\); "
                                             r"over the limit from t = 1.076 s to 1.924 s \(396 samples\)$"):
        assert_peak_below(res, "plant.strain_follower", 10e-6, t_from=1.0, t_to=2.0, plot=False)  # SI limit, a window


def test_settling_message_says_when_and_how_far(tmp_path):
    set_artifact_dir(tmp_path)
    assert assert_settles(results(), "plant.q", 0.7, 1e-3, within=0.61, t_from=0.5) == pytest.approx(0.6, abs=1e-3)
    with pytest.raises(AssertionError, match=r"plant.q settles in 0.7 rad ± 0.001 rad 0.59\d* s after t = 0.5 s > "
                                             r"limit 0.5 s; last outside at t = 1.09\d* s \(0.001\d* rad off\); plot: "):
        assert_settles(results(), "plant.q", 0.7, 1e-3, within=0.5, t_from=0.5)
    drifting = Q + 0.01 * np.clip(T - 1.5, 0.0, None)  # leaves the band again at t = 1.6 s
    with pytest.raises(AssertionError, match=r"never settles in 0.7 rad ± 0.001 rad: still 0.005 rad off at the end"):
        assert_settles(results(q=drifting), "plant.q", 700, 1, within=1.0, t_from=0.5, unit="mrad", plot=False)


def test_reference_assertion_lists_every_violation(reference, tmp_path):
    set_artifact_dir(tmp_path)
    with pytest.raises(AssertionError) as e:
        assert_within_reference(results(STRAIN * 1.5, Q + 0.1), reference, plot=False)
    message = str(e.value)
    assert "2 signal(s) against the reference" in message and ": 2 failed" in message
    assert "plant.strain_follower left the reference band" in message and "plant.q left the reference band" in message
    assert "plot: " not in message
