"""drc_cosim.naming and drc_cosim.errors: the one implementation of scalar names, record lists and suggestions."""

import numpy as np
import pytest

from drc_cosim.errors import CosimError, UnknownNameError, close_matches
from drc_cosim.naming import expand_start, record_names, scalar_values, split_name

VARIABLES = {"gain": 1, "w[1]": 2, "w[2]": 3, "w[3]": 4, "x0": 5, "u": 6, "y": 7}


def test_a_list_fills_the_vector_scalars_and_must_match_its_size():
    assert scalar_values("w", [1.0, 2.0, 3.0], VARIABLES) == [("w[1]", 1.0), ("w[2]", 2.0), ("w[3]", 3.0)]
    assert scalar_values("w", np.array([1.0, 2.0, 3.0]), VARIABLES)[2] == ("w[3]", 3.0)
    assert scalar_values("w[2]", 5.0, VARIABLES) == [("w[2]", 5.0)]
    with pytest.raises(CosimError, match=r"component 'A': w has 3 elements \(w\[1\]..w\[3\]\), got a list of 2"):
        scalar_values("w", [1.0, 2.0], VARIABLES, "A")
    with pytest.raises(CosimError, match="got a list of 4"):
        scalar_values("w", [1.0] * 4, VARIABLES)
    with pytest.raises(UnknownNameError, match=r"no vector ww\[1..n\]. Did you mean 'w'\? Available vectors: w, wx\."):
        scalar_values("ww", [1.0], {"w[1]": 0, "wx[1]": 0, "y": 0})


def test_expand_start_keeps_the_order_and_passes_scalars_through():
    out = expand_start({"gain": 2.0, "w": [1, 2, 3], "unknown_scalar": 1.0}, VARIABLES)
    assert list(out) == ["gain", "w[1]", "w[2]", "w[3]", "unknown_scalar"]  # existence is the caller's check


def test_record_names_expand_wildcards_in_component_order():
    io = {"B": ["u", "y"], "A": ["y"]}
    checked = []
    assert record_names("*", io, checked.append) == ["B.u", "B.y", "A.y"]
    assert record_names(["A.*", "B.y", "A.y", "B.gain"], io, checked.append) == ["A.y", "B.y", "B.gain"]
    assert checked == ["B.y", "A.y", "B.gain"]  # single names go through the master's lookup
    with pytest.raises(UnknownNameError, match="record 'C.\\*': no component 'C'.*Available components: A, B"):
        record_names(["C.*"], io, checked.append)


def test_split_name_needs_component_and_variable():
    assert split_name("plant.gauge.x") == ("plant", "gauge.x")
    for bad in ("plant", ".q", "plant."):
        with pytest.raises(CosimError, match="not of the form 'component.variable'"):
            split_name(bad)


def test_suggestions_catch_case_typos_and_stems():
    assert close_matches("stoptime", ["stop_time", "step", "start_time"])[0] == "stop_time"
    assert close_matches("a", ["A", "B"]) == ["A"]
    assert close_matches("start_values", ["fmu", "preset", "start"]) == ["start"]
    assert close_matches("zzz", ["fmu", "preset", "start"]) == []
