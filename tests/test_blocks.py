"""The block interface and the one coupling function (drc_cosim.blocks), and the plant as a block."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drc_cosim.blocks import Block, interconnect
from drc_cosim.errors import CosimError, UnknownNameError
from drc_fmu.plant.model import INPUTS, OUTPUTS, Plant, simulate


class Accumulator:
    """x(t + h) = x(t) + h * u (explicit Euler): its output never depends on the current input."""

    inputs = ("u",)
    outputs = ("x",)

    def __init__(self, x0=0.0):
        self.x0 = x0
        self.reset()

    def reset(self, t0=0.0):
        self.x, self.u = self.x0, 0.0

    def output(self):
        return {"x": self.x}

    def step(self, t, h, inputs):
        self.u = inputs.get("u", self.u)
        self.x += h * self.u
        return {"x": self.x}

    def get_state(self):
        return (self.x, self.u)

    def set_state(self, state):
        self.x, self.u = state


def test_jacobi_and_gauss_seidel_follow_their_exchange_rules():
    """a.x -> b.u, b.x -> a.u (a rotation): Jacobi reads both at t_k, Gauss-Seidel gives b the new a.x."""
    blocks = {"a": Accumulator(1.0), "b": Accumulator(0.0)}
    wiring = {"a.x": "b.u", "b.x": "a.u"}
    h, n = 0.1, 5
    jac = interconnect(blocks, wiring, step=h, stop_time=n * h)
    gs = interconnect(blocks, wiring, step=h, stop_time=n * h, algorithm="gauss-seidel")
    a, b = 1.0, 0.0
    for k in range(n):
        a, b = a + h * b, b + h * a                       # both from t_k
        assert (jac["a.x"][k + 1], jac["b.x"][k + 1]) == pytest.approx((a, b), abs=1e-15)
    a, b = 1.0, 0.0
    for k in range(n):
        a = a + h * b
        b = b + h * a                                     # b reads a at t_k+1
        assert (gs["a.x"][k + 1], gs["b.x"][k + 1]) == pytest.approx((a, b), abs=1e-15)
    assert np.array_equal(jac["time"], np.arange(n + 1) * h) and list(jac) == ["time", "a.x", "b.x"]


def test_exogenous_transform_and_record():
    seen = []

    def drive(t):
        seen.append(t)
        return 2.0

    out = interconnect({"a": Accumulator()}, {}, step=0.25, stop_time=1.0,
                       exogenous={"a.u": drive}, transform={"a.u": lambda v: 3.0 * v}, record=["a.x"])
    assert seen == [0.0, 0.25, 0.5, 0.75]                 # sampled at each t_k, held over the step
    assert out["a.x"].tolist() == [0.0, 1.5, 3.0, 4.5, 6.0] and list(out) == ["time", "a.x"]


@pytest.mark.parametrize("kwargs, error, match", [
    (dict(connections={"c.x": "a.u"}), UnknownNameError, r"connection c.x -> a.u: no component 'c'"),
    (dict(connections={"a.x": "a.v"}), UnknownNameError, r"a has no input 'v'. Available inputs of a: u"),
    (dict(connections={"a.x": "a.u"}, exogenous={"a.u": math.sin}), CosimError,
     r"input a.u is driven twice \(a.x and input signal a.u\)"),
    (dict(algorithm="newton"), ValueError, "algorithm = 'newton'"),
    (dict(step=0.0), ValueError, "step = 0.0 s must be > 0"),
    (dict(stop_time=1.05), ValueError, "whole number of steps"),
    (dict(record=["a.u"]), UnknownNameError, "cannot record a.u: not a block output"),
    (dict(exogenous={"a.u": math.sin}, record=["a.u"]), CosimError, "cannot record a.u: it is driven through a Python"),
    (dict(transform={"a.u": math.sin}), UnknownNameError, "transform of 'a.u': nothing drives that input"),
    (dict(connections={"ax": "a.u"}), CosimError, "'ax' is not of the form 'component.variable'"),
    (dict(exogenous={"a.u": {"kind": "pulse", "start": 0.1}}), CosimError,
     r"inputs.a.u: a pulse signal needs 'duration'"),
])
def test_wiring_mistakes_are_named(kwargs, error, match):
    args = dict(connections={}, step=0.1, stop_time=1.0) | kwargs
    connections = args.pop("connections")
    with pytest.raises(error, match=match):
        interconnect({"a": Accumulator()}, connections, **args)


def test_the_plant_is_a_block_equal_to_its_own_stepping_loop():
    plant = Plant("linear")
    assert isinstance(plant, Block) and plant.inputs == INPUTS and plant.outputs == OUTPUTS
    alone = simulate(Plant("linear"), lambda t: 0.05 * min(t, 0.1) / 0.1, 0.3, torque_disturbance=0.01)
    coupled = interconnect({"plant": plant}, {}, step=1e-3, stop_time=0.3,
                           exogenous={"plant.q_ref": lambda t: 0.05 * min(t, 0.1) / 0.1,
                                      "plant.torque_disturbance": lambda t: 0.01})
    for name in OUTPUTS:
        assert np.array_equal(coupled[f"plant.{name}"], alone[name]), name


def test_plant_inputs_by_name_held_when_left_out():
    a, b = Plant("linear"), Plant("linear")
    for k in range(20):
        a.step(k * 1e-3, 1e-3, {"q_ref": 0.02, "torque_disturbance": 0.1})
        b.step(k * 1e-3, 1e-3, {"q_ref": 0.02, "torque_disturbance": 0.1} if k == 0 else {})
    assert a.output() == b.output()
    with pytest.raises(KeyError, match="unknown plant input.*q_reff.*the inputs are q_ref, torque_disturbance"):
        a.step(0.02, 1e-3, {"q_reff": 0.0})
    with pytest.raises(TypeError, match="mapping by name"):
        a.step(0.02, 1e-3, 0.0)


def test_plant_reset_and_state_round_trip():
    plant = Plant()
    rest = plant.output()
    saved = plant.get_state()
    first = [plant.step(k * 1e-3, 1e-3, {"q_ref": 1e-3 * k})["strain_follower"] for k in range(30)]
    plant.set_state(saved)
    assert first == [plant.step(k * 1e-3, 1e-3, {"q_ref": 1e-3 * k})["strain_follower"] for k in range(30)]
    plant.reset(2.0)
    assert plant.time == 2.0 and plant.output() == rest
    out = plant.output()
    out["q"] = 99.0                                        # output() is a copy
    assert plant.output()["q"] == rest["q"]


def test_closed_loop_composes_the_tare_with_a_users_transform():
    """`closed_loop.simulate` is `interconnect` on CONNECTIONS; with tare and a gauge bias the DRC reads
    (strain - rest strain) + bias, the tare first."""
    from drc_fmu.closed_loop import CONNECTIONS, simulate
    from drc_fmu.control.design import parameter_set
    from drc_fmu.control.drc import DelayedReferenceControl

    bias = 1e-5
    run = simulate(parameter_set("b"), Plant("linear"), stop_time=1.2, tare=True,
                   transform={"DRC.strain_crank": lambda v: v + bias})
    rest = Plant("linear").output()
    by_hand = interconnect({"DRC": DelayedReferenceControl(parameter_set("b")), "plant": Plant("linear")},
                           CONNECTIONS, step=1e-3, stop_time=1.2,
                           transform={"DRC.strain_crank": lambda v: (v - rest["strain_crank"]) + bias,
                                      "DRC.strain_follower": lambda v: v - rest["strain_follower"]})
    assert run.keys() == by_hand.keys()
    for name in run:
        assert np.array_equal(run[name], by_hand[name]), name
    assert np.abs(run["DRC.tau"]).max() > 0.0
