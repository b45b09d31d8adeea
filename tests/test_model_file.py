"""build-drc's model files: every mistake reported with the file, the key and what was expected."""

import json
from pathlib import Path

import numpy as np
import pytest

from drc_fmu.control.model_file import load_model, modal_model

EXAMPLE = Path(__file__).resolve().parents[1] / "fmus" / "examples" / "two_axis_arm.json"


def write(tmp_path, data, name="arm.json"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def example():
    return json.loads(EXAMPLE.read_text())


def test_malformed_json_names_the_file_and_the_line(tmp_path):
    path = write(tmp_path, '{\n  "gauges": ["a"],\n  "actuators": ["x"]\n  "M_ER": [1.0]\n}')
    with pytest.raises(ValueError, match=r"arm.json: not valid JSON \(line 4, column 3: Expecting ','"):
        load_model(path)


@pytest.mark.parametrize("change, text", [
    (lambda d: d["M_ER"][1].__setitem__(0, "x"), "arm.json: M_ER must be numbers; 'x' is not a number"),
    (lambda d: d["gains"].__setitem__("mid", "fast"), "arm.json: gains must be numbers; 'fast' is not a number"),
    (lambda d: d["parameters"].__setitem__("q_end", [0.8, "y"]),
     "arm.json: parameters.q_end must be numbers; 'y' is not a number"),
    (lambda d: d["parameters"].__setitem__("I_cut", "slow"), "I_cut = 'slow' rad/s rejected: must be a number"),
    (lambda d: d["modes"].__setitem__("omega", [37.7, "z", 119.4]), "modes.omega must be numbers; 'z'"),
    (lambda d: d.__setitem__("gauges", ["root", "mid", "root"]),
     "arm.json: gauges has duplicate names 'root': each needs its own name"),
    (lambda d: d.__setitem__("actuators", []), "arm.json: actuators is an empty list: give at least one "
                                               "actuated joint name"),
    (lambda d: d.__setitem__("M_ER", [[0.0, 0.0]] * 3), "arm.json: M_ER is zero everywhere: the joints' motion "
                                                         "does not couple"),
    (lambda d: d["parameters"].__setitem__("psi", 0.0), "psi = 0.0 rejected: must be in (0, inf)"),
    (lambda d: d["modes"].__setitem__("S", [[1.0, 0.0, 0.0]]), "modes.S be n x e = 3 x 3"),
    (lambda d: d.__setitem__("strain_maps", {"accel": [[[0.0, 0.0]] * 3]}), "either as strain_maps or through modes"),
])
def test_a_bad_entry_is_refused_naming_file_key_and_value(tmp_path, change, text):
    data = example()
    change(data)
    with pytest.raises(ValueError) as info:
        load_model(write(tmp_path, data))
    assert text in str(info.value)


def test_the_example_bakes_the_modal_models_maps_and_gives_the_design_its_model(tmp_path):
    params = load_model(EXAMPLE)
    data = example()
    M, w, S = np.array(data["M_ER"]), np.array(data["modes"]["omega"]), np.array(data["modes"]["S"])
    np.testing.assert_allclose(params.maps.accel[0], -(S / w ** 2) @ M, rtol=1e-14)
    model = modal_model(EXAMPLE)
    assert model["servo"] == {"omega": 188.495559215, "zeta": 0.9} and model["zeta"].tolist() == [0.01] * 3
    # explicit tables instead of modes: the same controller
    del data["modes"]
    data["strain_maps"] = {"accel": params.maps.accel.tolist(), "static": params.maps.static.tolist()}
    again = load_model(write(tmp_path, data))
    assert np.array_equal(again.maps.accel, params.maps.accel) and modal_model(write(tmp_path, data)) is None
