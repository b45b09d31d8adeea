"""The one parameter declaration (drc_fmu.params) and what is generated from it: checks, messages,
scalar names, FMU variables (drc_fmu.fmi.variables)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from drc_fmu.fmi.variables import Var, parameter_vars
from drc_fmu.mechanics.fourbar_params import MAX_ELEMENTS_PER_LINK, FourBarParams
from drc_fmu.params import Param, check, declared, errors, from_scalars, scalars, spec, table
from drc_fmu.plant.model import INPUT_SIGNALS, OUTPUT_SIGNALS, PlantOptions
from drc_fmu.plant.servo import ServoGains


@dataclass(frozen=True)
class Probe:
    gain: float = spec(2.0, unit="1/s", low=0.0, low_open=True, description="a gain")
    fraction: float = spec(0.5, low=0.0, high=1.0, high_open=True, description="a fraction")
    weights: np.ndarray = spec((1.0, 2.0), unit="kg", size=2, low=0.0, description="weights")
    mesh: tuple = spec((1, 2, 3), low=1, high=9, entries=("a", "b", "c"), description="elements")
    mode: str = spec("x", choices=("x", "y"), description="a mode")
    on: bool = spec(True, description="a switch")
    count: int = spec(0, low=0, description="a count")


def test_vector_defaults_are_fresh_arrays_and_integer_vectors_stay_tuples():
    a, b = Probe(), Probe()
    assert isinstance(a.weights, np.ndarray) and a.weights is not b.weights
    assert a.mesh == (1, 2, 3) and isinstance(a.mesh, tuple)
    assert hash(FourBarParams()) == hash(FourBarParams())   # usable as a dict key (static strain tables)


def test_declared_gives_units_ranges_kinds_and_scalar_names():
    p = table(Probe)
    assert (p["gain"].unit, p["gain"].range_text(), p["gain"].kind) == ("1/s", "(0, inf)", float)
    assert p["fraction"].range_text() == "[0, 1)"
    assert p["mesh"].kind is int and p["mesh"].scalar_names() == ["mesh_a", "mesh_b", "mesh_c"]
    assert p["weights"].scalar_names() == ["weights[1]", "weights[2]"]
    assert (p["mode"].kind, p["on"].kind, p["count"].kind) == (str, bool, int)
    # an instance's values become the defaults (what an FMU built from it starts with)
    assert table(Probe(gain=3.0))["gain"].default == 3.0


@pytest.mark.parametrize("field, value, message", [
    ("gain", 0.0, "gain = 0.0 1/s rejected: must be in (0, inf)"),
    ("gain", math.nan, "gain = nan 1/s rejected: must be a finite number in (0, inf)"),
    ("gain", "fast", "gain = 'fast' 1/s rejected: must be a number in (0, inf)"),
    ("fraction", 1.0, "fraction = 1.0 rejected: must be in [0, 1)"),
    ("weights", np.array([1.0, -1.0]), "weights[2] = -1.0 kg rejected: must be in [0, inf)"),
    ("weights", np.array([1.0]), "weights must have 2 entries ([0, inf) each), got array([1.])"),
    ("mesh", (1, 0, 3), "mesh_b = 0 rejected: must be in [1, 9]"),
    ("mesh", (1, 2.5, 3), "mesh_b = 2.5 rejected: must be an integer in [1, 9]"),
    ("mesh", (True, 2, 3), "mesh_a = True rejected: must be an integer in [1, 9]"),
    ("mode", "z", "mode = 'z' rejected: must be one of 'x', 'y'"),
    ("on", 1, "on = 1 rejected: must be true or false"),
    ("count", math.inf, "count = inf rejected: must be a finite number in [0, inf)"),
])
def test_a_bad_value_is_named_with_its_value_and_range(field, value, message):
    bad = dataclasses.replace(Probe(), **{field: value})
    assert errors(bad) == [message]
    with pytest.raises(ValueError, match="^" + message.replace("(", r"\(").replace(")", r"\)")
                       .replace("[", r"\[").replace("]", r"\]")):
        check(bad)


def test_every_bad_value_is_reported_at_once():
    bad = Probe(gain=-1.0, mode="z", count=-2)
    assert [m.split(" = ")[0] for m in errors(bad)] == ["gain", "mode", "count"]
    good = Probe()
    assert check(good) is good


def test_scalars_and_from_scalars_are_inverse():
    probe = Probe(gain=3.0, weights=np.array([4.0, 5.0]), mesh=(2, 3, 4), mode="y", on=False, count=7)
    flat = scalars(probe)
    assert flat == {"gain": 3.0, "fraction": 0.5, "weights[1]": 4.0, "weights[2]": 5.0, "mesh_a": 2, "mesh_b": 3,
                    "mesh_c": 4, "mode": "y", "on": False, "count": 7}
    back = from_scalars(Probe, flat)
    assert back.mesh == (2, 3, 4) and back.weights.tolist() == [4.0, 5.0] and (back.mode, back.on) == ("y", False)
    # missing scalars keep the defaults; an FMU's Real 2.0 for an Integer becomes the int 2
    partial = from_scalars(Probe, {"mesh_b": 5.0, "weights[2]": 9})
    assert partial.mesh == (1, 5, 3) and isinstance(partial.mesh[1], int) and partial.weights.tolist() == [1.0, 9.0]


def test_four_bar_declaration_covers_every_field_once():
    names = [p.name for p in declared(FourBarParams)]
    assert names == [f.name for f in dataclasses.fields(FourBarParams)]
    mesh = table(FourBarParams)["elements"]
    assert (mesh.low, mesh.high, mesh.scalar_names()) == (
        1, MAX_ELEMENTS_PER_LINK, ["elements_crank", "elements_coupler", "elements_follower"])
    assert FourBarParams().validate() == FourBarParams()
    with pytest.raises(ValueError, match=r"EI = -1.0 N.m2 rejected.*elements_follower = 41 rejected"):
        FourBarParams(EI=-1.0, elements=(1, 2, 41)).validate()


def test_var_is_a_param_with_a_causality():
    param = table(ServoGains)["Kpv"]
    var = Var.from_param(param)
    assert isinstance(var, Param) and var.causality == "parameter" and var.start == param.default
    assert (var.name, var.unit, var.low, var.low_open, var.description) == (
        param.name, param.unit, param.low, param.low_open, param.description)
    assert var.check(-1.0) == "must be in (0, inf)" and var.range_text() == "(0, inf)"
    plain = Var("u", "input", 0.0, unit="rad", low=-1.0, high=1.0)   # the positional form still works
    assert (plain.start, plain.kind, plain.scalar_names()) == (0.0, float, ["u"])
    with pytest.raises(ValueError, match="causality"):
        Var("u", "state", 0.0)


def test_plant_fmu_variables_come_from_the_declarations():
    from drc_fmu.fmi.build import FMUS, _load_class

    cls = _load_class(FMUS["FlexibleFourBar"], "FlexibleFourBar")
    by_name = {v.name: v for v in cls.VARIABLES}
    # parameters in declaration order, except those added since the first release: after all others, in
    # the order they were added (their valueReferences stay clear of the released ones)
    added = ["curvature_stiffening"]
    parameters = parameter_vars(FourBarParams, ServoGains, PlantOptions)
    expected = [*(Var.from_param(p, "input") for p in INPUT_SIGNALS),
                *(Var.from_param(p, "output") for p in OUTPUT_SIGNALS),
                *(v for v in parameters if v.name not in added),
                *sorted((v for v in parameters if v.name in added), key=lambda v: added.index(v.name))]
    assert list(cls.VARIABLES) == expected
    assert len(by_name) == len(cls.VARIABLES)     # no name twice
    mesh = by_name["elements_follower"]
    assert (mesh.kind, mesh.low, mesh.high, mesh.start) == (int, 1, MAX_ELEMENTS_PER_LINK,
                                                            FourBarParams().elements[2])
    assert by_name["model"].choices == ("nonlinear", "linear") and by_name["feedforward"].kind is bool
    assert cls.description == (cls.__doc__ or "").strip().splitlines()[0]
