"""Planner-input mode: the plan comes from the user's planner through q_plan / qd_plan inputs.

The plan history (`drc_fmu.control.plan_history`): Hermite between samples, first-order
extrapolation into the future (tau < 0), rest before the first sample, an error beyond the
buffer. Then a machine cycle: five consecutive rest-to-rest moves of the paper's four-bar
written by a planner block, each damped as the same move run alone; the C FMU replays the
loop's record to 1e-12.
"""

import dataclasses
import math

import numpy as np
import pytest

from drc_cosim.blocks import interconnect
from drc_fmu.control.design import parameter_set
from drc_fmu.control.drc import DelayedReferenceControl, PlanHistoryError
from drc_fmu.control.motion import PAPER_MOVE, MotionLaw, MoveSequence
from drc_fmu.control.plan_history import PlanHistory
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS, FourBarParams
from drc_fmu.plant.model import Plant


# ------------------------------------------------------------ the history
def test_hermite_reproduces_a_cubic_plan_and_its_derivative():
    q = lambda t: 0.3 + 0.5 * t - 2.0 * t ** 2 + 1.5 * t ** 3
    qd = lambda t: 0.5 - 4.0 * t + 4.5 * t ** 2
    h = PlanHistory(1, 100)
    times = np.cumsum([0.0, 0.01, 0.03, 0.02, 0.05])
    h.reset(times[0], [q(times[0])])
    for t in times:
        h.append(t, [q(t)], [qd(t)])
    for l in np.linspace(times[0], times[-1], 37)[:-1]:
        (qq,), (bb,) = h.at(l)
        assert qq == pytest.approx(q(l), abs=1e-14) and bb == pytest.approx(qd(l), abs=1e-13)
        assert h.beta(l) == [bb]


def test_the_future_is_extrapolated_and_the_past_before_the_first_sample_is_rest():
    h = PlanHistory(2, 10)
    h.reset(0.0, [0.1, -0.2])
    assert h.at(-1.0) == ([0.1, -0.2], [0.0, 0.0])         # before the run: at rest at q_start
    h.append(0.0, [0.1, -0.2], [1.0, 2.0])                 # the planner's value at t0 replaces the seed
    h.append(0.5, [0.6, 0.8], [1.0, 2.0])
    q, beta = h.at(0.75)                                   # tau < 0: ahead of the latest sample
    assert q == pytest.approx([0.85, 1.3]) and beta == [1.0, 2.0]
    assert h.at(-0.3) == ([0.1, -0.2], [0.0, 0.0])


def test_beyond_the_buffer_is_an_error_naming_the_cause():
    h = PlanHistory(1, 4)
    h.reset(0.0, [0.0])
    for k in range(1, 8):
        h.append(0.1 * k, [0.1 * k], [1.0])
    assert h.dropped and h.oldest_time == pytest.approx(0.4)
    assert h.at(0.45)[0] == [pytest.approx(0.45)]
    with pytest.raises(PlanHistoryError, match=r"before the oldest sample kept \(history = 4 samples\)"):
        h.at(0.39)
    with pytest.raises(PlanHistoryError, match="time must not go backwards"):
        h.append(0.65, [0.0], [0.0])


def planner_params(**kw):
    return dataclasses.replace(parameter_set("b"), plan="input", **kw)


def test_a_delay_longer_than_the_history_stops_the_step_and_keeps_the_state():
    c = DelayedReferenceControl(planner_params(history=50, gains=np.array([400.0, -400.0])))
    law = PAPER_MOVE
    with pytest.raises(PlanHistoryError, match="tau outgrew the buffer"):
        for k in range(1500):
            t = k * 1e-3
            q, qd = law.at(t)
            state = c.get_state()
            c.step(t, 1e-3, {"strain_crank": -2e-4, "strain_follower": 2e-4, "q_plan": q, "qd_plan": qd})
    assert c.get_state()[:5] == state[:5]
    assert c.output()["tau"] > 0.049                       # 50 samples of 1 ms: the delay reached them


def test_planner_mode_with_drc_off_outputs_the_planners_samples():
    c = DelayedReferenceControl(planner_params(drc_enabled=False))
    for k in range(1200):
        t = k * 1e-3
        q, qd = PAPER_MOVE.at(t)
        out = c.step(t, 1e-3, {"strain_crank": 1e-4, "strain_follower": 0.0, "q_plan": q, "qd_plan": qd})
        # at t + h only the sample at t is known: its first-order prediction
        assert out["q_ref"] == pytest.approx(q + qd * 1e-3, abs=1e-15) and out["tau"] == 0.0


@pytest.mark.parametrize("bad, text", [(dict(q_plan=math.nan), "q_plan = nan rad rejected"),
                                       (dict(qd_plan=math.inf), "qd_plan = inf rad/s rejected")])
def test_bad_planner_values_are_refused(bad, text):
    c = DelayedReferenceControl(planner_params())
    inputs = {"strain_crank": 0.0, "strain_follower": 0.0, "q_plan": 0.0, "qd_plan": 0.0, **bad}
    with pytest.raises(ValueError, match=text):
        c.step(0.0, 1e-3, inputs)


# ----------------------------------------------------------- machine cycle
class Planner:
    """The user's planner as a block: q_plan, qd_plan of a `MoveSequence` at each communication point."""

    inputs = ()
    outputs = ("q_plan", "qd_plan")

    def __init__(self, sequence):
        self.sequence = sequence
        self.reset()

    def reset(self, t0=0.0):
        self.t = t0

    def output(self):
        return dict(zip(self.outputs, self.sequence.at(self.t)))

    def step(self, t, h, inputs):
        self.t = t + h
        return self.output()

    def get_state(self):
        return self.t

    def set_state(self, state):
        self.t = state


class TaredPlant:
    """The four-bar with gravity-compensated gauges: each strain minus its static value at the crank angle.

    Raw gauges carry the static gravity strain, which the DRC integrates into delay with the sign of
    beta (docs/drc.md): a forward move is slowed, the return move sped up. A machine cycle wants the
    dynamic strain only, so the tare follows the posture (a table from the plant's own model).
    """

    def __init__(self, plant: Plant):
        self.plant, self.inputs, self.outputs = plant, plant.inputs, plant.outputs
        grid = np.linspace(-0.05, 0.75, 81)
        static = np.array([plant.model.strains(q, plant.model.static_equilibrium(q)[0])[:2] for q in grid])
        self._tare = (grid, static)

    def _tared(self, out):
        grid, static = self._tare
        out = dict(out)
        out["strain_crank"] -= float(np.interp(out["q"], grid, static[:, 0]))
        out["strain_follower"] -= float(np.interp(out["q"], grid, static[:, 1]))
        return out

    def reset(self, t0=0.0):
        self.plant.reset(t0)

    def output(self):
        return self._tared(self.plant.output())

    def step(self, t, h, inputs):
        return self._tared(self.plant.step(t, h, inputs))

    def get_state(self):
        return self.plant.get_state()

    def set_state(self, state):
        self.plant.set_state(state)


WIRING = {"planner.q_plan": "DRC.q_plan", "planner.qd_plan": "DRC.qd_plan", "DRC.q_ref": "plant.q_ref",
          "plant.strain_crank": "DRC.strain_crank", "plant.strain_follower": "DRC.strain_follower"}
RECORD = ["planner.q_plan", "planner.qd_plan", "plant.strain_crank", "plant.strain_follower", "DRC.tau", "DRC.q_ref"]
DWELL = 1.0          # s at rest between moves
MOVE = PAPER_MOVE.t_motion


def cycle(moves: MoveSequence, q0: float, enabled: bool):
    plant = TaredPlant(Plant(params=FourBarParams(elements=PAPER_ELEMENTS), q0=q0))
    drc = DelayedReferenceControl(planner_params(q_start=q0, drc_enabled=enabled))
    stop = moves.moves[-1].t_end + DWELL
    return interconnect({"planner": Planner(moves), "DRC": drc, "plant": plant}, WIRING, step=1e-3,
                        stop_time=round(stop, 9), record=RECORD)


def per_move(res, start):
    """Peak dynamic strain during the move and the largest after it, per gauge, for the move starting at `start`."""
    t = res["time"]
    during = (t >= start) & (t < start + MOVE + 0.3)
    after = (t >= start + MOVE + 0.3) & (t < start + MOVE + DWELL)
    return {g: (np.abs(res[f"plant.strain_{g}"][during]).max(), np.abs(res[f"plant.strain_{g}"][after]).max())
            for g in ("crank", "follower")}


@pytest.fixture(scope="module")
def five_moves():
    moves = MoveSequence.back_and_forth(PAPER_MOVE.q_start, PAPER_MOVE.q_end, 5, PAPER_MOVE.t_start, MOVE, DWELL)
    return moves, cycle(moves, PAPER_MOVE.q_start, True), cycle(moves, PAPER_MOVE.q_start, False)


@pytest.mark.slow        # ~10 s: 20 s of nonlinear plant; kept out of the 10 s maths subset
def test_five_consecutive_moves_are_each_damped_like_a_single_one(five_moves):
    moves, on, off = five_moves
    # the same move alone, from rest, DRC on; without the DRC the moves are independent (the inner
    # loop has no memory beyond a vibration that has died out), so the cycle's DRC-off run is the
    # denominator of both ratios
    single = {}
    for direction, (a, b) in {"out": (PAPER_MOVE.q_start, PAPER_MOVE.q_end),
                              "back": (PAPER_MOVE.q_end, PAPER_MOVE.q_start)}.items():
        alone = MoveSequence((MotionLaw(q_start=a, q_end=b, t_start=PAPER_MOVE.t_start, t_motion=MOVE),))
        single[direction] = per_move(cycle(alone, a, True), PAPER_MOVE.t_start)
    for i, law in enumerate(moves.moves):
        with_drc, without = per_move(on, law.t_start), per_move(off, law.t_start)
        reference = single["out" if i % 2 == 0 else "back"]
        for gauge in ("crank", "follower"):
            peak, rest = (with_drc[gauge][j] / without[gauge][j] for j in (0, 1))
            peak1, rest1 = (reference[gauge][j] / without[gauge][j] for j in (0, 1))
            assert peak < 1.0, (i, gauge, peak)                     # the DRC lowers every move's peak
            assert abs(peak - peak1) < 0.05, (i, gauge, peak, peak1)
            assert abs(rest - rest1) < 0.15, (i, gauge, rest, rest1)
    # the delay of one move has leaked away (I_cut) before the next starts: each starts from tau ~ 0
    t = on["time"]
    for law in moves.moves[1:]:
        assert abs(on["DRC.tau"][np.searchsorted(t, law.t_start)]) < 0.01


@pytest.mark.fmu
def test_the_c_fmu_in_planner_mode_replays_the_cycle(five_moves, tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from drc_fmu.fmi.native_build import build_fmu

    _, on, _ = five_moves
    fmu = build_fmu(planner_params(), tmp_path / "Planner.fmu", quiet=True)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "x")),
                  modelIdentifier="Planner", instanceName="DRC")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    inputs = [vr[n] for n in ("strain_crank", "strain_follower", "q_plan", "qd_plan")]
    columns = np.column_stack([on["plant.strain_crank"], on["plant.strain_follower"], on["planner.q_plan"],
                               on["planner.qd_plan"]])
    tau, q_ref = [0.0], [s.getReal([vr["q_ref"]])[0]]
    for k in range(len(on["time"]) - 1):
        s.setReal(inputs, columns[k].tolist())
        s.doStep(k * 1e-3, 1e-3)
        got = s.getReal([vr["tau"], vr["q_ref"]])
        tau.append(got[0])
        q_ref.append(got[1])
    s.terminate()
    s.freeInstance()
    assert np.max(np.abs(on["DRC.tau"])) > 0.01
    np.testing.assert_allclose(tau, on["DRC.tau"], rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(q_ref, on["DRC.q_ref"], rtol=1e-12, atol=1e-300)


@pytest.mark.fmu
def test_the_c_fmu_refuses_a_delay_beyond_its_history_at_the_same_step(tmp_path):
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    from drc_fmu.fmi.native_build import build_fmu

    params = planner_params(history=50, gains=np.array([400.0, -400.0]))
    fmu = build_fmu(params, tmp_path / "Short.fmu", quiet=True)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu), str(tmp_path / "x")), modelIdentifier="Short",
                  instanceName="DRC")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    c = DelayedReferenceControl(params)
    names = ("strain_crank", "strain_follower", "q_plan", "qd_plan")
    for k in range(1500):
        t = k * 1e-3
        values = [-2e-4, 2e-4, *PAPER_MOVE.at(t)]
        try:
            c.step(t, 1e-3, dict(zip(names, values)))
        except PlanHistoryError:
            break
        s.setReal([vr[n] for n in names], values)
        s.doStep(t, 1e-3)
    before = s.getReal([vr["tau"], vr["q_ref"]])
    s.setReal([vr[n] for n in names], values)
    with pytest.raises(FMICallException):
        s.doStep(t, 1e-3)
    assert s.getReal([vr["tau"], vr["q_ref"]]) == before == [c.output()["tau"], c.output()["q_ref"]]
    s.freeInstance()
