"""drc_cosim.signals: exogenous signals and transforms as data, evaluated as the loop applies them."""

from __future__ import annotations

import numpy as np
import pytest

from drc_cosim.blocks import interconnect
from drc_cosim.errors import CosimError, UnknownNameError
from drc_cosim.signals import Chain, check, check_chain, evaluate


class Accumulator:
    inputs, outputs = ("u",), ("x",)

    def reset(self, t0=0.0):
        self.x = 0.0

    def output(self):
        return {"x": self.x}

    def step(self, t, h, inputs):
        self.x += h * inputs["u"]
        return {"x": self.x}

    def get_state(self):
        return self.x

    def set_state(self, state):
        self.x = state


class Source:
    """Outputs y = t (its time at the step's end): a known connected value."""

    inputs, outputs = (), ("y",)

    def reset(self, t0=0.0):
        self.y = t0

    def output(self):
        return {"y": self.y}

    def step(self, t, h, inputs):
        self.y = t + h
        return {"y": self.y}

    def get_state(self):
        return self.y

    def set_state(self, state):
        self.y = state


def test_noise_is_sample_k_of_the_seeded_generator_whatever_the_blocks():
    """Sample k at communication point k: equal to drawing one value per step from default_rng(seed)
    (what a per-step Python callable does), whether evaluated at once or in blocks."""
    spec = check({"kind": "noise", "std": 2e-6, "seed": [0, 1]}, "n")
    rng = np.random.default_rng([0, 1])
    one_by_one = np.array([2e-6 * rng.standard_normal() for _ in range(3000)])
    chain = Chain([spec], False, 0.0, 1e-3, 3000)
    blocks = np.concatenate([chain.values(0, 1024), chain.values(1024, 2048), chain.values(2048, 3000)])
    assert np.array_equal(blocks, one_by_one)
    assert np.array_equal(evaluate([spec], 0.0, 1e-3, 3000), one_by_one)
    assert np.array_equal(Chain([spec], False, 0.0, 1e-3, 3000).values(1500, 1600), one_by_one[1500:1600])


def test_edges_are_not_moved_by_round_off_of_the_grid():
    """t_k = k h is 0.30000000000000004 at k = 3 for h = 0.1: the step at 0.3 s still starts at k = 3, and a
    0.2 s pulse from 0.5 s covers exactly k = 5, 6."""
    t0, h, n = 0.0, 0.1, 11
    step = evaluate([{"kind": "step", "time": 0.3, "value": 1.0}], t0, h, n)
    pulse = evaluate([{"kind": "pulse", "start": 0.5, "duration": 0.2, "amplitude": 3.0}], t0, h, n)
    assert step.tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1]
    assert pulse.tolist() == [0, 0, 0, 0, 0, 3, 3, 0, 0, 0, 0]
    ms = evaluate([{"kind": "pulse", "start": 0.8, "duration": 0.02, "amplitude": 0.5}], 0.0, 1e-3, 1001)
    assert np.flatnonzero(ms).tolist() == list(range(800, 820))


def test_csv_linear_and_hold(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("time, x\n0.0, 0.0\n1.0, 10.0\n2.0, 0.0\n")
    linear = evaluate([{"kind": "csv", "file": str(path), "column": "x", "scale": 0.1}], 0.0, 0.25, 9)
    assert linear == pytest.approx([0, 0.25, 0.5, 0.75, 1.0, 0.75, 0.5, 0.25, 0.0], abs=1e-15)
    hold = evaluate([{"kind": "csv", "file": str(path), "column": "x", "interpolation": "hold"}], 0.0, 0.5, 5)
    assert hold.tolist() == [0.0, 0.0, 10.0, 10.0, 0.0]
    with pytest.raises(CosimError, match="covers 0 .. 2 s, the run needs 0 .. 3 s"):
        evaluate([{"kind": "csv", "file": str(path), "column": "x"}], 0.0, 0.5, 7)
    held = evaluate([{"kind": "csv", "file": str(path), "column": "x", "extrapolation": "hold"}], 0.0, 0.5, 7)
    assert held[-2:].tolist() == [0.0, 0.0]
    with pytest.raises(UnknownNameError, match="no column 'y'.*Available columns: time, x"):
        evaluate([{"kind": "csv", "file": str(path), "column": "y"}], 0.0, 0.5, 3)


def test_a_transform_chain_is_affine_in_order():
    """[constant 1, gain 2, tare, constant 0.5] on x: ((x + 1) 2) - ((x0 + 1) 2) + 0.5 = 2 (x - x0) + 0.5."""
    specs = check_chain([{"kind": "constant", "value": 1.0}, {"kind": "gain", "value": 2.0}, {"kind": "tare"},
                         {"kind": "constant", "value": 0.5}], "t", transform=True)
    chain = Chain(specs, True, 0.0, 0.1, 5)
    with pytest.raises(CosimError, match="before Chain.start"):
        chain.values(0, 5)
    chain.start(3.0)
    x = np.array([3.0, 4.0, -1.0, 0.0, 3.0])
    assert chain.a * x + chain.values(0, 5) == pytest.approx(2 * (x - 3.0) + 0.5, abs=1e-15)


def test_interconnect_takes_the_same_data_as_a_scenario_and_records_driven_inputs():
    """Source y = t -> Accumulator through [gain 3, tare, constant 1]: u_k = 3 t_k + 1 (y at start is 0);
    an exogenous data input on a second accumulator; the recorded inputs are what was applied."""
    h = 0.1
    out = interconnect({"s": Source(), "a": Accumulator(), "b": Accumulator()}, {"s.y": "a.u"}, step=h,
                       stop_time=1.0, transform={"a.u": [{"kind": "gain", "value": 3.0}, {"kind": "tare"},
                                                          {"kind": "constant", "value": 1.0}]},
                       exogenous={"b.u": {"kind": "step", "time": 0.5, "value": 2.0}},
                       record=["a.u", "a.x", "b.u", "b.x"])
    t = np.arange(11) * h
    assert out["a.u"] == pytest.approx(3 * t + 1, abs=1e-14)
    assert out["a.x"] == pytest.approx(np.concatenate([[0.0], np.cumsum(h * (3 * t[:-1] + 1))]), abs=1e-14)
    assert out["b.u"].tolist() == [0.0] * 5 + [2.0] * 6
    assert out["b.x"][-1] == pytest.approx(h * 2.0 * 5, abs=1e-14)
    # a callable transform gives the same numbers, but cannot be recorded
    same = interconnect({"s": Source(), "a": Accumulator()}, {"s.y": "a.u"}, step=h, stop_time=1.0,
                        transform={"a.u": lambda v: 3.0 * v - 0.0 + 1.0}, record=["a.x"])
    assert same["a.x"] == pytest.approx(out["a.x"], abs=1e-14)


@pytest.mark.parametrize("spec, transform, error, match", [
    ({"kind": "sine"}, False, UnknownNameError, r"unknown signal kind 'sine'"),
    ({"kind": "pulse", "start": 0.0, "duration": 0.0, "amplitude": 1.0}, False, CosimError,
     r"where.duration = 0.0: must be a number > 0"),
    ({"kind": "noise", "std": 1.0, "seed": -1}, False, CosimError, r"seed = -1: must be an integer >= 0"),
    ({"kind": "noise", "std": 1.0, "seed": 1, "sd": 2}, False, UnknownNameError,
     r"a noise signal has no key 'sd'.*Available keys of noise: mean, seed, std"),
    ({"kind": "tare"}, False, CosimError, r"kind 'tare' acts on a connected value"),
    ({"kind": "constant", "value": float("nan")}, True, CosimError, r"value = nan: must be a finite number"),
    ([], False, CosimError, r"must be a signal table or a non-empty list"),
    ("pulse", False, CosimError, r"must be a signal table or a non-empty list"),
])
def test_bad_signal_data_is_named(spec, transform, error, match):
    with pytest.raises(error, match=match):
        check_chain(spec, "where", transform)
