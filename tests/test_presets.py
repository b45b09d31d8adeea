"""Preset search path: the user folder first, then the bundled presets; writing never into the package."""

import json

import pytest

from drc_fmu.control import presets
from drc_fmu.control.design import parameter_set


def test_search_path_user_folder_first_then_bundled(tmp_path, monkeypatch):
    monkeypatch.setenv("DRC_COSIM_PRESETS", str(tmp_path))
    assert presets.search_path() == [tmp_path, presets.BUNDLED_DIR]
    assert presets.find("tuned") == presets.BUNDLED_DIR / "tuned.json"
    # a user's preset of the same name wins over the bundled one
    (tmp_path / "tuned.json").write_text(json.dumps({"base": "b", "psi": 2e-3}))
    assert presets.find("tuned") == tmp_path / "tuned.json"
    assert parameter_set("tuned").psi == 2e-3
    assert presets.names()[:3] == ["a", "b", "c"] and "tuned" in presets.names()


def test_write_goes_to_the_user_folder_and_reads_back(tmp_path, monkeypatch):
    monkeypatch.setenv("DRC_COSIM_PRESETS", str(tmp_path / "mine"))
    path = presets.write("fast", {"base": "b", "gain_scale": 0.96, "I_cut": 0.2}, comment="test")
    assert path == tmp_path / "mine" / "fast.json"
    assert presets.load("fast") == {"base": "b", "gain_scale": 0.96, "I_cut": 0.2}
    assert presets.start_values("DelayedReferenceControl.fmu", "fast")["I_cut"] == 0.2
    with pytest.raises(ValueError, match="paper's controllers"):
        presets.write("b", {"base": "b"})
    with pytest.raises(ValueError, match="plain file name"):
        presets.write("../x", {"base": "b"})


def test_unknown_and_malformed_presets_are_reported_with_the_file(tmp_path, monkeypatch):
    monkeypatch.setenv("DRC_COSIM_PRESETS", str(tmp_path))
    with pytest.raises(LookupError, match="preset 'nope' not found in .*; presets are a, b, c"):
        presets.start_values("DRC", "nope")
    (tmp_path / "broken.json").write_text('{"base": "b",\n "psi": }')
    with pytest.raises(ValueError, match=r"broken.json: not valid JSON \(line 2"):
        presets.load("broken")
    (tmp_path / "corr.json").write_text(json.dumps({"base": "b", "dq_enabled": True, "dq_gain_crank": 20.0}))
    assert parameter_set("corr").dq_enabled and parameter_set("corr").array("dq_gain").tolist() == [[20.0, 0.0]]
