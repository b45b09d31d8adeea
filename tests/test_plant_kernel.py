"""The compiled plant step (`drc_fmu.plant.kernel`) against its Python oracle (`Plant(kernel=False)`).

Three levels of agreement, each with its reason:

- the model evaluation (Newton residual, quasi-Newton iteration matrix, outputs) on drawn states
  and meshes: 1e-12 relative to the largest entry (it is the same arithmetic, rounded in another
  order);
- one communication step from the same state, on drawn states, meshes, servo options, step
  lengths and inputs: 1e-10 relative (`STEP_RTOL`: the iteration matrix is ill-conditioned, so
  rounding differences of 1e-16 in the residual come out at up to ~1e-11 in a step's positions,
  velocities and strains, and at ~2e-8 in the accelerations of the stiff modes, `ACC_RTOL`);
- whole runs (the paper's move): the quasi-Newton iterations stop when the position correction
  falls below 1e-8 m, so two implementations whose roundings differ take, once in a while, one
  iteration more or less, and the runs then differ at that resolution. The oracle itself does
  the same when one coordinate of its initial state moves by one ulp (measured below). Runs are
  compared to 1e-4 of each output's peak, or 3x the oracle's own spread when one coordinate of its
  initial state moves by one ulp (the coupler strain on the (1, 2, 2) mesh: 2.3e-4 of its 1e-5 peak
  for both), far below the integrator's accuracy against the Radau reference (1 %).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drc_fmu import native
from drc_fmu.control.motion import MotionLaw
from drc_fmu.mechanics.fourbar import FourBarParams
from drc_fmu.mechanics.fourbar_params import PAPER_ELEMENTS
from drc_fmu.plant import kernel
from drc_fmu.plant.model import OUTPUTS, SERVO_FIELDS, Plant, simulate
from drc_fmu.plant.servo import ServoGains

SETTINGS = settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FLOORS = {"q": 1.0, "qd": 1.0, "strain_crank": 1e-4, "strain_follower": 1e-4, "strain_coupler": 1e-4,
          "motor_torque": 10.0, "follower_angle": 1.0}
"""Scales below which an output is compared absolutely [rad, rad/s, 1, N.m, rad]: at rest q and qd
are rounding noise (1e-16 rad, 1e-13 rad/s), the torque's change is that noise times the speed
gain (~10 N.m.s/rad), and the elastic displacements carry noise relative to the largest of them,
which the crank gauge reads as ~1e-4 (its static strain is 2e-4): a small gauge reading (the
coupler's 8e-6) is as noisy in absolute terms as a large one."""
STEP_RTOL = 1e-10
"""One step's outputs, positions and velocities: seen up to ~1e-11 relative (the iteration matrix's
condition number, 1e6-1e7, times the rounding of the residual)."""
VIOLENT_RTOL = 1e-9
"""One violent step (see `test_a_violent_step_from_the_same_state_agrees_with_the_oracle`): seen up to 2e-11."""
NEWTON_RTOL = 1e-8
"""Two converged Newton solutions of one step that iterated differently: the position tolerance is
1e-8 m (rad), so outputs agree to ~1e-8 of their scale (seen: 3e-12 in the case hypothesis found,
mesh (1, 2, 2), q0 = 0, steps of 0.7, 0.7 and 1 ms after 5 ms of the move: 21 against 39 iterations)."""
ACC_RTOL = 1e-7
"""The step-end accelerations of the stiff modes come straight out of the iteration matrix, so the
same rounding shows there at up to ~2e-8 relative (and in the positions they give at 1e-16)."""
MESHES = st.tuples(st.integers(1, 3), st.integers(1, 4), st.integers(1, 8))
WORKING_MESHES = st.tuples(st.integers(1, 3), st.integers(2, 4), st.integers(2, 8))
"""From the paper's (1, 2, 2) up. Coarser links (one element) make the crank root's mode so stiff that
a small speed step from rest needs step halving and ~30 iterations per step: a violent case."""


def relative(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.abs(a - b).max() / max(np.abs(a).max(), 1e-300))


def plant_pair(**kwargs) -> tuple[Plant, Plant]:
    oracle, compiled = Plant(kernel=False, **kwargs), Plant(kernel=True, **kwargs)
    assert not oracle.uses_kernel and compiled.uses_kernel
    return oracle, compiled


@st.composite
def states(draw):
    """A mesh and a plausible state: crank angle in the working range, elastic displacements and
    rates of the size a violent move produces, accelerations up to those of the stiff modes."""
    mesh = draw(MESHES)
    plant = Plant(params=FourBarParams(elements=mesh, geometric_stiffness=draw(st.booleans()),
                                       curvature_stiffening=draw(st.booleans())), kernel=True)
    n = plant.model.n_dof
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x = plant.get_state()["x"].copy()
    x[:-1] += rng.normal(size=n - 1) * 10.0 ** draw(st.floats(-6, -3))
    x[-1] = draw(st.floats(-2.5, 2.5))
    v = rng.normal(size=n) * 10.0 ** draw(st.floats(-2, 1))
    acc = rng.normal(size=n) * 10.0 ** draw(st.floats(-1, 3))
    return plant, x, v, acc


@SETTINGS
@given(case=states(), load=st.floats(-5.0, 5.0), h=st.sampled_from([1e-3, 5e-4, 2e-3]))
def test_model_evaluation_agrees_with_the_python_model(case, load, h):
    plant, x, v, acc = case
    k, model, integ = plant._kernel, plant.model, plant.integrator
    mass, force = model.evaluate(x[-1], v[-1], x[:-1], v[:-1])
    force = force.copy()
    force[-1] += load
    assert relative(force - mass @ acc, k.residual(x, v, acc, load)) < 1e-12
    damping, stiffness = model.tangent(x[-1], v[-1], x[:-1], v[:-1])
    scale = (1.0 - integ.alpha_f) / (1.0 - integ.alpha_m)
    matrix = mass + (h * integ.gamma * scale) * damping + (h * h * integ.beta * scale) * stiffness
    assert relative(matrix, k.iteration_matrix(x, v, h)) < 1e-12


@pytest.mark.parametrize("term", ["geometric_stiffness", "curvature_stiffening"])
@SETTINGS
@given(mesh=MESHES, seed=st.integers(0, 2**32 - 1), q=st.floats(-2.5, 2.5), scale=st.floats(-6, -3))
def test_the_nonlinear_elastic_terms_agree_on_their_own_scale(term, mesh, seed, q, scale):
    """The geometric terms (1e-4 of the largest entries of the residual and the iteration matrix at the
    paper's deflections) and the curvature stiffening (~1e-4 of the bending stiffness) are small, so
    `test_model_evaluation_agrees_with_the_python_model` cannot see a wrong one: here the difference
    between the model with and without one of them (the other on), kernel against oracle, relative to
    that difference itself."""
    rng = np.random.default_rng(seed)
    pair = [Plant(params=FourBarParams(elements=mesh, **{term: flag}), kernel=True) for flag in (True, False)]
    n = pair[0].model.n_dof
    x = pair[0].get_state()["x"].copy()
    x[:-1] += rng.normal(size=n - 1) * 10.0 ** scale
    x[-1] = q
    v, acc = rng.normal(size=n), rng.normal(size=n) * 100.0
    oracle, kernel_, mats, kmats = [], [], [], []
    for plant in pair:
        mass, force = plant.model.evaluate(x[-1], v[-1], x[:-1], v[:-1])
        oracle.append(force - mass @ acc)
        kernel_.append(plant._kernel.residual(x, v, acc))
        damping, stiffness = plant.model.tangent(x[-1], v[-1], x[:-1], v[:-1])
        integ = plant.integrator
        scale = (1.0 - integ.alpha_f) / (1.0 - integ.alpha_m)
        mats.append(mass + (1e-3 * integ.gamma * scale) * damping + (1e-6 * integ.beta * scale) * stiffness)
        kmats.append(plant._kernel.iteration_matrix(x, v, 1e-3))
    want = oracle[0] - oracle[1]
    assert np.abs(want).max() > 0.0
    # the residuals differ by the term's force alone; rounding of the whole residual (1e-16 of it)
    # shows in the difference at ~1e-16 * |residual| / |difference|
    floor = 1e-14 * np.abs(oracle[0]).max()
    assert np.abs((kernel_[0] - kernel_[1]) - want).max() <= 1e-9 * np.abs(want).max() + floor
    want = mats[0] - mats[1]
    floor = 1e-14 * np.abs(kmats[0]).max()
    assert np.abs((kmats[0] - kmats[1]) - want).max() <= 1e-9 * np.abs(want).max() + floor


@st.composite
def step_cases(draw, violent=False):
    """Servo options, meshes, a state in motion and a few communication steps (lengths that split
    into internal steps, reference changes, disturbances). Moderate: the reference goes on along a move (0.5 rad in 0.2 s, twice the paper's speed) with
    offsets up to 0.1 mrad, within the default torque limit; a jump of 10 mrad in one sample from
    rest already asks the drive for a 10 rad/s speed step, which takes four step halvings. Violent:
    jumps of up to 0.3 rad per step into a torque limit near the gravity load (2.5 N.m),
    or no servo at all (the crank released from its holding torque, whipping at ~6e3 rad/s^2)."""
    mesh = draw(MESHES if violent else WORKING_MESHES)
    geometric = (draw(st.booleans()), draw(st.booleans()))   # geometric stiffness, curvature stiffening
    gains = ServoGains(feedforward=draw(st.booleans()), encoder_lines=draw(st.sampled_from([0, 20000, 500])),
                       ripple_amplitude=draw(st.sampled_from([0.0, 0.05])), ripple_periods=6.0,
                       torque_limit=draw(st.sampled_from([10.0, 2.5] if violent else [10.0])))
    servo = draw(st.sampled_from([gains, False])) if violent else gains   # no servo: the crank is released
    q0 = draw(st.floats(-1.0, 1.5))
    offset = 0.3 if violent else 1e-4          # rad
    steps = draw(st.lists(st.tuples(st.sampled_from([1e-3, 2.5e-3, 4e-3, 7e-4]), st.floats(-1.0, 1.0),
                                    st.floats(-5.0, 5.0) if violent else st.floats(-0.5, 0.5)),
                          min_size=1, max_size=3))
    steps = [(dt, offset * fraction, torque) for dt, fraction, torque in steps]
    warm = draw(st.integers(0, 15))
    return (mesh, geometric), servo, q0, steps, warm


def newton_counts(plant: Plant) -> tuple[int, int, int]:
    """(integrator steps, Newton iterations, matrix refreshes) so far."""
    if plant.uses_kernel:
        return tuple(int(c) for c in plant._kernel.info[4:7])
    stats = plant.integrator.stats
    return stats["steps"], stats["iterations"], stats["refreshes"]


def one_step_agreement(case, rtol, acc_rtol, same_path=True):
    """Step oracle and kernel from the same state; compare to `rtol` when both took the same Newton
    path (iterations, refreshes, halvings); a violent step may not (`same_path=False`), and then
    agrees to the integrator's accuracy only (a halved step is another discretization)."""
    (mesh, geometric), servo, q0, steps, warm = case
    oracle, compiled = plant_pair(params=FourBarParams(elements=mesh, geometric_stiffness=geometric[0],
                                                       curvature_stiffening=geometric[1]), servo=servo, q0=q0)
    law = MotionLaw(q_start=q0, q_end=q0 + 0.5, t_start=0.0, t_motion=0.2)
    for k in range(warm):   # a state in motion, with an iteration matrix
        oracle.step(k * 1e-3, 1e-3, {"q_ref": law.at(k * 1e-3)[0]})
    t = warm * 1e-3
    for dt, dq, torque in steps:
        compiled.set_state(oracle.get_state())
        base = oracle.crank[0] if same_path is False else law.at(t + dt)[0]
        q_ref = min(max(base + dq, -2.7), 2.7)
        inputs = {"q_ref": q_ref, "torque_disturbance": torque}
        before = newton_counts(oracle), newton_counts(compiled)
        want, got = oracle.step(t, dt, inputs), compiled.step(t, dt, inputs)
        paths = [tuple(a - b for a, b in zip(newton_counts(p), c)) for p, c in zip((oracle, compiled), before)]
        if paths[0] != paths[1] and same_path and paths[0][0] == paths[1][0]:
            # the same internal steps, but a slowly converging one (~10 iterations on a matrix from
            # another step length) refreshed its matrix at another iteration in one of the two: a
            # threshold met within rounding. Both converged: the same answer to the Newton resolution.
            for name in OUTPUTS:
                scale = max(abs(want[name]), FLOORS[name])
                assert abs(want[name] - got[name]) <= NEWTON_RTOL * scale, (name, paths, want[name], got[name])
            t += dt
            continue
        if paths[0] != paths[1]:
            assert not same_path, f"the integrators took different internal steps {paths}"
            for name in ("q", "follower_angle"):   # a released or saturated crank, h against h/2
                assert abs(want[name] - got[name]) <= 1e-2, (name, paths)
            t += dt
            continue
        for name in OUTPUTS:
            scale = max(abs(want[name]), FLOORS[name])
            assert abs(want[name] - got[name]) <= rtol * scale, (name, want[name], got[name])
        a, b = oracle.get_state(), compiled.get_state()
        for name in ("x", "v"):   # SI: m and rad, per s
            assert np.abs(a[name] - b[name]).max() <= rtol * max(np.abs(a[name]).max(), 1.0), name
        for name in ("acc", "a"):   # see ACC_RTOL
            assert np.abs(a[name] - b[name]).max() <= acc_rtol * max(np.abs(a[name]).max(), 1.0), name
        for name in SERVO_FIELDS:
            assert abs(a[name] - b[name]) <= rtol * max(abs(a[name]), 10.0), name   # N.m, rad/s, rad
        t += dt


@SETTINGS
@given(case=step_cases())
def test_one_step_from_the_same_state_agrees_with_the_oracle(case):
    """Every option of the servo, split communication steps, the reference ramp and the disturbance."""
    one_step_agreement(case, STEP_RTOL, ACC_RTOL)


@SETTINGS
@given(case=step_cases(violent=True))
def test_a_violent_step_from_the_same_state_agrees_with_the_oracle(case):
    """Reference jumps into the torque limit (saturation, anti-windup, step halving): the Newton
    iterations run longer from worse predictors, and rounding grows to ~2e-11 (`VIOLENT_RTOL`);
    rarely a correction lands on the tolerance and one path halves a step the other does not."""
    one_step_agreement(case, VIOLENT_RTOL, 100 * ACC_RTOL, same_path=False)


@pytest.fixture(scope="module")
def paper_runs():
    law = MotionLaw()
    reference = lambda t: law.at(t)[0]
    out = {}
    for mesh in (PAPER_ELEMENTS, (1, 2, 7)):
        params = FourBarParams(elements=mesh)
        oracle = simulate(Plant(params=params, kernel=False), reference, 2.5)
        compiled = simulate(Plant(params=params, kernel=True), reference, 2.5)
        nudged = Plant(params=params, kernel=False)
        nudged.integrator.x[3] *= 1.0 + 2.0 ** -52
        out[mesh] = oracle, compiled, simulate(nudged, reference, 2.5)
    return out


@pytest.mark.parametrize("mesh", [PAPER_ELEMENTS, (1, 2, 7)])
def test_paper_move_agrees_to_the_newton_resolution(paper_runs, mesh):
    oracle, compiled, nudged = paper_runs[mesh]
    for name in OUTPUTS:
        # or within 3x the oracle's own spread under a one-ulp nudge: the coupler gauge (peak 1e-5) reads
        # the Newton resolution at 2.3e-4 of its peak on (1, 2, 2) with geometric stiffness, kernel and nudged
        # oracle alike
        assert relative(oracle[name], compiled[name]) < max(1e-4, 3.0 * relative(oracle[name], nudged[name])), name


def test_the_oracle_itself_is_reproducible_only_to_its_newton_resolution(paper_runs):
    """One ulp on one coordinate of the initial state moves a whole run far more than rounding
    would: this is the floor of any comparison of whole runs (why the test above is not at 1e-12)."""
    oracle, _, nudged = paper_runs[(1, 2, 7)]
    spread = max(relative(oracle[name], nudged[name]) for name in ("qd", "motor_torque"))
    assert 1e-11 < spread < 1e-4


def test_state_is_plain_data_and_restores_bit_for_bit():
    law = MotionLaw(t_start=0.0, t_motion=0.3)
    plant = Plant(kernel=True)
    for k in range(40):
        plant.step(k * 1e-3, 1e-3, {"q_ref": law.at(k * 1e-3)[0]})
    state = plant.get_state()
    for name, value in state.items():
        assert isinstance(value, (float, str)) or (isinstance(value, np.ndarray) and value.dtype == np.float64), name
    run = lambda: [plant.step_vector(0.04 + k * 1e-3, 1e-3, law.at(0.04 + k * 1e-3)[0], 0.0).copy()
                   for k in range(60)]
    first = run()
    plant.set_state(state)
    assert np.array_equal(np.array(first), np.array(run()))
    other = Plant(kernel=False)   # the same state runs in the other implementation
    other.set_state(state)
    again = other.step_vector(0.04, 1e-3, law.at(0.04)[0], 0.0)
    for i, name in enumerate(OUTPUTS):
        assert abs(again[i] - first[0][i]) <= STEP_RTOL * max(abs(first[0][i]), FLOORS[name]), name


@pytest.mark.parametrize("field, value, match", [
    ("x", np.zeros(3), r"'x' has shape \(3,\), expected \(31,\)"),
    ("acc", np.full(31, np.nan), "'acc' has non-finite"),
    ("time", "soon", "'time' = 'soon' is not a number"),
    ("drive_torque", math.inf, "'drive_torque' = inf is not finite"),
    ("iteration_step", -1e-3, "'iteration_step' = -0.001 s must be >= 0"),
    ("model", "linear", "'model' = 'linear' does not match"),
    ("q_ref_last", 3.1, r"q_ref_last = 3.1 rad rejected: must be in \[-2.7569, 2.7569\] rad"),
])
def test_set_state_names_a_bad_field(field, value, match):
    plant = Plant(kernel=True)
    state = plant.get_state()
    state[field] = value
    with pytest.raises(ValueError, match=match):
        plant.set_state(state)
    state.pop(field)
    with pytest.raises(ValueError, match=f"'{field}' "):
        plant.set_state(state)


def test_no_numpy_warning_from_a_violent_or_refused_run():
    """A released crank (Newton diverges, steps are halved) and a refused input, both paths, warnings as errors."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for use in (False, True):
            plant = Plant(servo=False, h=2e-3, q0=0.2, kernel=use)
            for k in range(60):
                plant.step(k * 2e-3, 2e-3, {"q_ref": 0.2})
            assert np.isfinite(plant.crank[0]) and plant.crank[0] < 0.2
            with pytest.raises(ValueError, match=r"q_ref = 3.1 rad rejected: must be in \[-2.7569, 2.7569\] rad"):
                plant.step(0.12, 1e-3, {"q_ref": 3.1})


def test_a_linkage_that_stops_assembling_is_an_assembly_error():
    """Servo off and a huge torque: the crank is driven through the toggle within the step. Without geometric
    stiffness: with it, the links' axial forces near the toggle (strains of 0.7 %, far beyond the material's)
    can hold the crank just short of it, which is not the path under test. Without curvature stiffening:
    400 N.m whips the links into elastic slopes far beyond the model's validity, where the fourth-order
    term dominates and Newton fails within two steps (a ConvergenceError, oracle and kernel alike), before
    any toggle."""
    plant = Plant(params=FourBarParams(geometric_stiffness=False, curvature_stiffening=False), servo=False,
                  kernel=True)
    with pytest.raises(ValueError, match="does not assemble|toggle|converge|diverged"):
        for k in range(200):
            plant.step(k * 1e-3, 1e-3, {"torque_disturbance": 400.0})


def test_kernel_switches(monkeypatch, tmp_path):
    monkeypatch.setenv(kernel.DISABLE_ENV, "1")
    assert not Plant().uses_kernel
    assert Plant(kernel=True).uses_kernel          # an explicit request wins
    monkeypatch.delenv(kernel.DISABLE_ENV)
    assert Plant().uses_kernel and not Plant("linear").uses_kernel
    # no library anywhere and no compiler: kernel=True fails clearly, the default warns once and runs Python
    monkeypatch.setattr(kernel, "_LIB", None)
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path / "empty-cache"))
    monkeypatch.setattr(native.shutil, "which", lambda name: None)
    monkeypatch.setenv("CC", "")
    with pytest.raises(native.NativeBuildError, match="no C compiler"):
        Plant(kernel=True)
    from drc_fmu.plant import model as plant_model
    monkeypatch.setattr(plant_model, "_WARNED", [])
    with pytest.warns(RuntimeWarning, match=r"compiled plant step is unavailable .*DRC_COSIM_NO_KERNEL=1"):
        fallback = Plant()
    assert not fallback.uses_kernel
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert not Plant().uses_kernel              # once per process


def test_compile_library_writes_the_named_file(tmp_path):
    path = kernel.compile_library(tmp_path)
    assert path.parent == tmp_path
    assert path.name == native.library_filename(kernel.STEM, kernel.SOURCES, kernel.FLAGS)
