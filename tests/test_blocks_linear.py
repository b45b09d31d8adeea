"""drc_cosim.linear: LinearBlock, connect, loop_transfer and margins on cases solved by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drc_cosim.errors import CosimError, UnknownNameError
from drc_cosim.linear import LinearBlock, connect, loop_transfer, margins


def mass_spring(m=2.0, c=0.6, k=8.0) -> LinearBlock:
    """m x'' + c x' + k x = F; output the position."""
    return LinearBlock([[0.0, 1.0], [-k / m, -c / m]], [[0.0], [1.0 / m]], [[1.0, 0.0]],
                       states=["x", "v"], inputs=["F"], outputs=["x"])


def p_controller(kp) -> LinearBlock:
    """F = kp (r - y): no state, pure feed-through."""
    return LinearBlock(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[kp, -kp]],
                       states=[], inputs=["r", "y"], outputs=["F"])


def lag(name="y") -> LinearBlock:
    """1 / (s + 1)."""
    return LinearBlock([[-1.0]], [[1.0]], [[1.0]], states=["x"], inputs=["u"], outputs=[name])


def gain(k) -> LinearBlock:
    return LinearBlock(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[k]], states=[], inputs=["u"],
                       outputs=["y"])


WIRING = {"plant.x": "ctrl.y", "ctrl.F": "plant.F"}


def test_closed_loop_poles_and_dc_gain_of_a_p_controlled_mass_spring():
    m, c, k, kp = 2.0, 0.6, 8.0, 10.0
    cl = connect({"plant": mass_spring(m, c, k), "ctrl": p_controller(kp)}, WIRING)
    # m s^2 + c s + (k + kp) = 0
    expected = np.roots([m, c, k + kp])
    assert np.allclose(np.sort_complex(cl.eigenvalues()), np.sort_complex(expected), rtol=1e-13)
    assert cl.states == ("plant.x", "plant.v") and cl.inputs == ("ctrl.r",)
    assert cl.outputs == ("plant.x", "ctrl.F")
    # static: (k + kp) x = kp r, F = kp (r - x)
    dc = cl.dc_gain()
    assert dc[0, 0] == pytest.approx(kp / (k + kp), rel=1e-13)
    assert dc[1, 0] == pytest.approx(kp * k / (k + kp), rel=1e-13)
    assert cl.D[1, 0] == kp and cl.D[0, 0] == 0.0        # the controller's feed-through reaches F at once
    assert cl.is_stable()


def test_frequency_response_and_selection():
    sys = connect({"a": lag("y"), "b": lag("z")}, {"a.y": "b.u"})   # two lags in series
    w = np.array([0.1, 1.0, 7.0])
    h = sys.frequency_response(w, "a.u", "b.z")
    assert np.allclose(h, 1.0 / (1j * w + 1.0) ** 2, rtol=1e-13)
    full = sys.frequency_response(w)
    assert full.shape == (3, 2, 1) and np.allclose(full[:, 0, 0], 1.0 / (1j * w + 1.0), rtol=1e-13)
    sub = sys.select(outputs=["b.z"])
    assert sub.outputs == ("b.z",) and sub.states == sys.states


def test_algebraic_loop_through_feed_through_is_solved_or_refused():
    # y_a = 2 (w + y_b), y_b = 3 y_a  ->  y_a = 2 w / (1 - 6)
    a = LinearBlock(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[2.0, 2.0]], states=[],
                    inputs=["w", "u"], outputs=["y"])
    cl = connect({"a": a, "b": gain(3.0)}, {"a.y": "b.u", "b.y": "a.u"})
    assert cl.D[:, 0] == pytest.approx([-0.4, -1.2], rel=1e-14)
    with pytest.raises(CosimError, match="algebraic loop"):
        connect({"g": gain(1.0)}, {"g.y": "g.u"})


def test_third_order_loop_margins_match_the_hand_solution():
    """L = K / (s + 1)^3, K = 4: phase crossover at sqrt(3) rad/s with |L| = K / 8, so GM = 2;
    gain crossover where (1 + w^2)^(3/2) = K, PM = 180 - 3 atan(w_c)."""
    K = 4.0
    blocks = {"a": lag(), "b": lag(), "c": lag(), "k": gain(-K)}      # negative feedback: u = -K y
    wiring = {"a.y": "b.u", "b.y": "c.u", "c.y": "k.u", "k.y": "a.u"}
    L = loop_transfer(blocks, wiring, at="a.u")
    assert L.inputs == ("a.u",) and L.outputs == ("k.y",)
    w = np.array([0.3, 2.0])
    assert np.allclose(L.frequency_response(w, "a.u", "k.y"), K / (1j * w + 1) ** 3, rtol=1e-13)
    mg = margins(L)
    assert mg.gain_margin == pytest.approx(2.0, rel=1e-10)
    assert mg.gain_margin_frequency == pytest.approx(math.sqrt(3.0), rel=1e-10)
    assert mg.gain_margin_db == pytest.approx(20 * math.log10(2.0), rel=1e-10)
    wc = math.sqrt(K ** (2 / 3) - 1.0)
    assert mg.phase_margin_frequency == pytest.approx(wc, rel=1e-10)
    assert mg.phase_margin == pytest.approx(180.0 - 3.0 * math.degrees(math.atan(wc)), rel=1e-9)
    # sensitivity peaks against a dense evaluation of the polynomials
    s = 1j * np.linspace(1e-3, 10.0, 400001)
    den = (s + 1) ** 3 + K
    assert mg.sensitivity_peak == pytest.approx(np.abs((s + 1) ** 3 / den).max(), rel=1e-9)
    assert mg.complementary_peak == pytest.approx(np.abs(K / den).max(), rel=1e-9)
    # the textbook bounds Ms >= GM / (GM - 1) and Ms >= 1 / (2 sin(PM / 2))
    assert mg.sensitivity_peak >= 2.0 and mg.sensitivity_peak >= 1 / (2 * math.sin(math.radians(mg.phase_margin) / 2))
    assert mg.closed_loop_stable
    # breaking at any other wire gives the same loop; K = 10 > 8 is unstable
    assert margins(loop_transfer(blocks, wiring, at="c.y")).gain_margin == pytest.approx(2.0, rel=1e-10)
    unstable = margins(loop_transfer({**blocks, "k": gain(-10.0)}, wiring, at="k.u"))
    assert unstable.gain_margin == pytest.approx(0.8, rel=1e-10) and not unstable.closed_loop_stable
    assert unstable.phase_margin < 0.0


def test_integrator_loop_has_no_gain_margin():
    """L = K / (s (s + 1)): PM = 90 - atan(w_c) with w_c^2 sqrt(1 + w_c^2)... |L| = 1, GM infinite."""
    K = 5.0
    plant = LinearBlock([[0.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]], states=["q", "w"],
                        inputs=["u"], outputs=["q"])
    L = margins(loop_transfer({"p": plant, "k": gain(-K)}, {"p.q": "k.u", "k.y": "p.u"}, at="p.u"))
    wc = math.sqrt((-1 + math.sqrt(1 + 4 * K * K)) / 2)             # w^4 + w^2 = K^2
    assert L.phase_margin_frequency == pytest.approx(wc, rel=1e-10)
    assert L.phase_margin == pytest.approx(90.0 - math.degrees(math.atan(wc)), rel=1e-9)
    assert L.gain_margin == math.inf and math.isnan(L.gain_margin_frequency) and L.closed_loop_stable


def test_break_at_a_source_that_drives_two_inputs():
    """One output fanned out to two lags summed back: L = -(2 / (s + 1)) * (-1)."""
    add = LinearBlock(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), [[-1.0, -1.0]], states=[],
                      inputs=["a", "b"], outputs=["y"])
    blocks = {"s": add, "p": lag(), "q": lag()}
    wiring = {"s.y": ["p.u", "q.u"], "p.y": "s.a", "q.y": "s.b"}
    L = loop_transfer(blocks, wiring, at="s.y")
    w = np.array([0.5, 3.0])
    assert np.allclose(L.frequency_response(w, "s.y", "s.y"), 2.0 / (1j * w + 1), rtol=1e-13)
    one = loop_transfer(blocks, wiring, at="p.u")                  # only one of the two wires cut
    assert one.outputs == ("s.y",)
    expected = (1 / (1j * w + 1)) / (1 + 1 / (1j * w + 1))          # the other wire stays closed
    assert np.allclose(one.frequency_response(w, "p.u", "s.y"), expected, rtol=1e-13)


def test_names_and_shapes_are_checked():
    blocks = {"plant": mass_spring(), "ctrl": p_controller(1.0)}
    with pytest.raises(UnknownNameError, match=r"plant has no output 'pos'.*Available outputs of plant: x"):
        connect(blocks, {"plant.pos": "ctrl.y"})
    with pytest.raises(UnknownNameError, match=r"no component 'plnt'.*Did you mean 'plant'"):
        connect(blocks, {"plnt.x": "ctrl.y"})
    with pytest.raises(CosimError, match=r"input ctrl.y is driven twice \(plant.x and ctrl.F\)"):
        connect(blocks, [("plant.x", "ctrl.y"), ("ctrl.F", "ctrl.y")])
    with pytest.raises(CosimError, match="'ctrl.y' is driven by a connection"):
        connect(blocks, WIRING, inputs=["ctrl.y"])
    with pytest.raises(UnknownNameError, match="neither a connected input nor a connection source"):
        loop_transfer(blocks, WIRING, at="ctrl.r")
    with pytest.raises(ValueError, match=r"B has shape \(2, 2\), expected \(2, 1\)"):
        LinearBlock(np.eye(2), np.ones((2, 2)), np.ones((1, 2)), states=["a", "b"], inputs=["u"], outputs=["y"])
    with pytest.raises(ValueError, match="state name 'a' appears twice"):
        LinearBlock(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), states=["a", "a"], inputs=["u"], outputs=["y"])
    with pytest.raises(ValueError, match="A has non-finite entries"):
        LinearBlock([[math.nan]], [[1.0]], [[1.0]], states=["a"], inputs=["u"], outputs=["y"])
    with pytest.raises(CosimError, match="one input and one output"):
        margins(connect(blocks, WIRING))
    assert mass_spring().A.flags.writeable is False
