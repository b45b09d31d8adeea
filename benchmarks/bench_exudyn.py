"""The project's plant against Exudyn on the same flexible four-bar and the same crank move.

    python benchmarks/bench_exudyn.py [--elements 8] [--seconds 1.0] [--repeat 3] [--json FILE]

The mechanism is the paper four-bar of `FourBarParams` (lengths, EI, EA, mass per length, the
lumped masses at B and C, gravity, the stiffness-proportional damping ``lam``) with two changes
that make the two models the same physics: no mass-proportional damping (``eta = 0``: in the ERLS
model it damps the elastic coordinates relative to the rigid motion, which Exudyn's absolute
coordinates cannot express) and no lumped inertia at the follower root (``inertia_D = 0``, 0.06 %
of the follower's inertia about D). The move is the paper's (0 -> 0.7 rad in 0.6 s), started at
t = 0 here (the plant rests before it), then residual vibration up to ``--seconds``, 1 ms steps.

What each side solves:

- **the project**: `Plant` at mesh (1, 2, 7) with its servo (P-PI drive at 1 ms) tracking the
  move, stepped by the compiled kernel (`Plant.step_vector`). The plant has no kinematically
  prescribed crank; its servo-driven crank is the closest equivalent (a harder problem: the drive
  is solved too). Its crank angle and speed at the 1 ms instants define the move everyone else gets.
- **Exudyn**: ANCF Cable2D elements (Euler-Bernoulli, cubic Hermite: the Exudyn element whose
  curvature, hence gauge strain, is best resolved) at ``--elements`` per link, revolute joints at
  B, C, D, the crank root clamped at A with its angle *prescribed* to the project's crank angle (a
  slope constraint set once per step to the angle at the step's end; between the 1 ms samples a
  cubic Hermite of angle and speed), generalized-alpha with the plant's spectral radius 0.85, from
  the static equilibrium at q = 0. Timed with Exudyn's dense and sparse solvers; the faster counts.
- **reference**: the same Exudyn model converged, 4x the elements at 1/4 of the step, given the
  same crank motion: the crank strain the mechanism has under that motion. Its own resolution is
  stated (against 2x the elements at 1/2 the step), and the model-form difference between the two
  codes is checked on the static crank strain (the project's ERLS at (6, 8, 21) against it).
  Why not the project's Radau reference: at rtol 1e-9 it takes ~600 right-hand-side calls per
  1 ms sample (70 s CPU for 0.2 s at (1, 2, 7)), out of reach on a converged mesh.

Readings besides the default model (geometric stiffness and curvature stiffening on): without curvature
stiffening, and without both (the model of earlier releases); the same comparison at half the step
(0.5 ms, both codes: at 1 ms both carry an integration error of ~0.26 % of the peak that no mesh removes,
the gravity-free runs show it), and the target asked again there.

Crank strain error: max over the 1 ms samples of |strain - reference| / max |reference - reference at
rest| (the strain change the move causes; and the RMS ratio). Times are process CPU time of the stepping only (model building, Exudyn's static
solve and assembly excluded), best of ``--repeat``, in this one process. Without exudyn the
project's side runs and the script says so (exit 0); ``pip install exudyn==1.13.6`` to compare.

One file of ~520 lines on purpose: the Exudyn model, the project's run and the comparison are read
together when a figure is questioned, and the script runs without the package installed.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402  (after the BLAS thread setting)

from drc_fmu.control.motion import MotionLaw  # noqa: E402
from drc_fmu.mechanics.fourbar import FourBar, FourBarParams  # noqa: E402
from drc_fmu.plant.integrators import DEFAULT_RHO_INF  # noqa: E402
from drc_fmu.plant.model import Plant  # noqa: E402

STEP = 1e-3
LAW = MotionLaw()
SHIFT = LAW.t_start
"""The move starts at t = 0 here: the plant rests before the law's own start, so nothing is lost."""

PARAMS = FourBarParams(eta=0.0, inertia_D=0.0)
PROJECT_MESH = (1, 2, 7)


def reference_angle(t: float) -> float:
    return LAW.at(t + SHIFT)[0]


def strain_error(strain: np.ndarray, reference: np.ndarray) -> dict:
    """Errors of a crank strain history against the reference [1], relative to what the move does.

    ``max_error_of_peak``: max |strain - reference| / max |reference - reference(0)| (the peak of the
    strain change from rest, dynamic and posture; the static gravity strain at rest is not counted
    as signal); ``rms_error_of_rms``: RMS of the error / RMS of the reference's change from rest.
    """
    diff = strain - reference
    change = reference - reference[0]
    peak = np.max(np.abs(change))
    moving = np.arange(diff.size) * STEP < LAW.t_motion   # during the move / residual vibration after it
    return {"max_error_of_peak": float(np.max(np.abs(diff)) / peak),
            "rms_error_of_rms": float(np.sqrt(np.mean(diff ** 2)) / np.sqrt(np.mean(change ** 2))),
            "max_error_of_peak_during_move": float(np.max(np.abs(diff[moving])) / peak),
            "max_error_of_peak_after_move": float(np.max(np.abs(diff[~moving])) / peak) if (~moving).any() else 0.0}


# -- the project ------------------------------------------------------------------------------------

def run_project(seconds: float, repeat: int, mesh=PROJECT_MESH, params: FourBarParams = PARAMS,
                h: float = STEP) -> tuple[dict, float]:
    """Crank angle, speed and strain at the 1 ms instants (from t = 0); CPU seconds per 1 ms step (the plant's
    internal step `h`: servo sample and generalized-alpha step, ``STEP / h`` of them per 1 ms)."""
    plant = Plant(params=FourBarParams(**{**params.__dict__, "elements": tuple(mesh)}), kernel=True, h=h)
    steps = int(round(seconds / STEP))
    refs = [reference_angle(k * STEP) for k in range(1, steps + 1)]
    best, record = math.inf, None
    for _ in range(repeat):
        plant.reset()
        rows = np.empty((steps + 1, 7))
        rows[0] = plant.output_vector()
        step = plant.step_vector
        start = time.process_time()
        for k, q in enumerate(refs):
            rows[k + 1] = step(k * STEP, STEP, q, 0.0)
        best = min(best, time.process_time() - start)
        record = rows
    run = {"t": STEP * np.arange(steps + 1), "q": record[:, 0], "qd": record[:, 1], "strain_crank": record[:, 2]}
    return run, best / steps


# -- Exudyn -----------------------------------------------------------------------------------------

class ExudynFourBar:
    """The four-bar in Exudyn: ANCF Cable2D links, crank angle prescribed at A (see the module docstring)."""

    def __init__(self, elements: int, crank_angle, h: float, seconds: float, sparse: bool = False,
                 tolerance: float = 1e-8, params: FourBarParams = PARAMS, absolute_tolerance: float | None = None):
        import exudyn as exu
        from exudyn.itemInterface import (CoordinateConstraint, LoadMassProportional, MarkerBodyMass,
                                          MarkerNodeCoordinate, MarkerNodePosition, MassPoint2D, NodePoint2D,
                                          NodePoint2DSlope1, NodePointGround, ObjectANCFCable2D,
                                          RevoluteJoint2D, SensorBody)

        self.exu, self.h, self.seconds, self.loaded = exu, h, seconds, params.gravity > 0.0
        p = params
        self.sc = exu.SystemContainer()
        mbs = self.mbs = self.sc.AddSystem()
        kin = FourBar(params=params).kinematics(0.0)
        D = np.array([-p.frame, 0.0])
        links = ((np.zeros(2), p.crank, kin.phi[0]), (kin.B, p.coupler, kin.phi[1]), (D, p.follower, kin.phi[2]))
        ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
        ground_marker = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
        gravity = [0.0, -p.gravity, 0.0]
        self.first_node, self.last_node, self.element_objects = [], [], []
        for origin, length, phi in links:
            direction = np.array([math.cos(phi), math.sin(phi)])
            nodes = [mbs.AddNode(NodePoint2DSlope1(referenceCoordinates=[*(origin + k / elements * length * direction),
                                                                         *direction]))
                     for k in range(elements + 1)]
            objects = []
            for a, b in zip(nodes[:-1], nodes[1:]):
                element = mbs.AddObject(ObjectANCFCable2D(
                    nodeNumbers=[a, b], length=length / elements, massPerLength=p.rho_a,
                    bendingStiffness=p.EI, axialStiffness=p.EA,
                    bendingDamping=p.lam * p.EI, axialDamping=p.lam * p.EA))
                objects.append(element)
                mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=element)),
                                                 loadVector=gravity))
            self.first_node.append(nodes[0])
            self.last_node.append(nodes[-1])
            self.element_objects.append(objects)
        crank, coupler, follower = range(3)

        def coordinate(node, index):
            return mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=node, coordinate=index))

        def position(node):
            return mbs.AddMarker(MarkerNodePosition(nodeNumber=node))

        # A: root position fixed; D: pinned; B, C: pins between the link ends
        a_node, d_node = self.first_node[crank], self.first_node[follower]
        for node in (a_node, d_node):
            for index in (0, 1):
                mbs.AddObject(CoordinateConstraint(markerNumbers=[ground_marker, coordinate(node, index)],
                                                   offset=0.0))
        mbs.AddObject(RevoluteJoint2D(markerNumbers=[position(self.last_node[crank]), position(self.first_node[coupler])]))
        mbs.AddObject(RevoluteJoint2D(markerNumbers=[position(self.last_node[coupler]), position(self.last_node[follower])]))
        # lumped masses at B and C: mass points pinned to the joint
        for node, mass in ((self.last_node[crank], p.mass_B), (self.last_node[follower], p.mass_C)):
            if mass > 0.0:
                point = mbs.AddNode(NodePoint2D(referenceCoordinates=list(mbs.GetNodeOutput(
                    node, exu.OutputVariableType.Position, exu.ConfigurationType.Reference)[:2])))
                body = mbs.AddObject(MassPoint2D(nodeNumber=point, mass=mass))
                mbs.AddLoad(LoadMassProportional(markerNumber=mbs.AddMarker(MarkerBodyMass(bodyNumber=body)),
                                                 loadVector=gravity))
                mbs.AddObject(RevoluteJoint2D(markerNumbers=[position(node), position(point)]))
        # the prescribed crank angle at A: slope r'_y = tan(q) r'_x (the root of the crank clamped at angle q).
        # The constraint acts on the nodal displacements d (reference slope (1, 0) along the crank at q = 0):
        # tan(q) d_x' - d_y' = -tan(q); factor and offset are set once per step to the angle at the step's end.
        self.angle = crank_angle
        self.slope_object = mbs.AddObject(CoordinateConstraint(markerNumbers=[coordinate(a_node, 3), coordinate(a_node, 2)],
                                                        factor1=0.0, offset=0.0))
        # the crank gauge: surface strain on the +y face = -half thickness * curvature (bending, as the ERLS rows)
        gauge = p.gauge_crank * p.crank
        index = min(int(gauge / (p.crank / elements)), elements - 1)
        self.gauge_element = self.element_objects[crank][index]
        self.gauge_local = gauge - index * p.crank / elements
        self.sensor = mbs.AddSensor(SensorBody(bodyNumber=self.gauge_element, localPosition=[self.gauge_local, 0.0, 0.0],
                                               outputVariableType=exu.OutputVariableType.CurvatureLocal, storeInternal=True))

        self._dynamic = False

        def pre_step(mbs, t):
            # Exudyn passes the time the step is about to reach (measured: prescribing the angle at t + h
            # instead makes every resolution lag the move by its own step, and 8 and 32 elements per link then
            # differ by 12 % of the peak strain; at t they agree to 0.2 %). The static solver calls this too,
            # with its load-step time in [0, 1]: the crank stays at q(0) there.
            if self._dynamic:
                self._prescribe(math.tan(self.angle(t)))
            return True

        mbs.SetPreStepUserFunction(pre_step)
        mbs.Assemble()
        self.settings = s = exu.SimulationSettings()
        # one step beyond `seconds`, not compared: Exudyn 1.13.6 ends a run with a round-off-sized extra step
        # (its accumulated time falls short of endTime) that leaves a spurious last state
        self.steps = int(round(seconds / h))
        s.timeIntegration.numberOfSteps = self.steps + 1
        s.timeIntegration.endTime = (self.steps + 1) * h
        s.timeIntegration.verboseMode = 0
        s.timeIntegration.generalizedAlpha.spectralRadius = DEFAULT_RHO_INF
        # fixed steps: the crank angle is prescribed per step, so a reduced step would get the wrong angle;
        # a Newton failure then stops the run instead (none occurs at the settings used here)
        s.timeIntegration.adaptiveStep = False
        s.timeIntegration.automaticStepSize = False
        s.timeIntegration.newton.relativeTolerance = tolerance
        if absolute_tolerance is not None:   # without gravity the residual has no load to be relative to
            s.timeIntegration.newton.absoluteTolerance = absolute_tolerance
        s.solution.file.write = False
        s.solution.sensors.writePeriod = h
        s.show.computationTime = False
        s.show.statistics = False
        s.linearSolver.solverType = exu.LinearSolverType.EigenSparse if sparse else exu.LinearSolverType.EXUdense
        # static equilibrium at q = 0 (gravity, root clamped at 0 rad): the initial state, as the plant's
        static = exu.SimulationSettings()
        static.staticSolver.verboseMode = 0
        static.solution.file.write = False
        self.static_settings = static

    def _prescribe(self, tangent: float) -> None:
        self.mbs.SetObjectParameter(self.slope_object, "factor1", tangent)
        self.mbs.SetObjectParameter(self.slope_object, "offset", -tangent)

    def half_thickness_strain(self, curvature: np.ndarray) -> np.ndarray:
        return -PARAMS.half_thickness * curvature

    def _initial(self):
        exu, mbs = self.exu, self.mbs
        self._prescribe(math.tan(self.angle(0.0)))
        mbs.systemData.SetODE2Coordinates(mbs.systemData.GetODE2Coordinates(exu.ConfigurationType.Reference) * 0.0,
                                          configuration=exu.ConfigurationType.Initial)
        mbs.systemData.SetODE2Coordinates_t(mbs.systemData.GetODE2Coordinates_t(exu.ConfigurationType.Initial) * 0.0,
                                            configuration=exu.ConfigurationType.Initial)
        if not self.loaded:   # the unloaded reference configuration is the rest state
            return
        if not exu.SolveStatic(mbs, self.static_settings):
            raise RuntimeError("Exudyn's static solve failed")
        current = mbs.systemData.GetSystemState(exu.ConfigurationType.Current)
        mbs.systemData.SetSystemState(current, configuration=exu.ConfigurationType.Initial)

    def run(self) -> tuple[np.ndarray, float]:
        """Crank strain at the step instants and CPU seconds per step of Exudyn's time integration."""
        exu, mbs = self.exu, self.mbs
        self._dynamic = False
        self._initial()
        self._dynamic = True
        start = time.process_time()
        done = exu.SolveDynamic(mbs, self.settings, solverType=exu.DynamicSolverType.GeneralizedAlpha)
        elapsed = time.process_time() - start
        self._dynamic = False
        if not done:
            raise RuntimeError("Exudyn's dynamic solve failed")
        data = mbs.GetSensorStoredData(self.sensor)
        times, curvature = data[:, 0], data[:, 1]
        return times, self.half_thickness_strain(curvature), elapsed / self.settings.timeIntegration.numberOfSteps


def crank_angle_of(reference: dict):
    """The reference's crank angle as a function of t: cubic Hermite through its 1 ms samples (q, qd)."""
    t, q, qd = reference["t"], reference["q"], reference["qd"]

    def angle(time_: float) -> float:
        if time_ <= t[0]:
            return float(q[0])
        if time_ >= t[-1]:
            return float(q[-1])
        k = min(int(time_ / STEP), len(t) - 2)
        s = (time_ - t[k]) / STEP
        if s <= 1e-12:
            return float(q[k])
        if s >= 1.0 - 1e-12:
            return float(q[k + 1])
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        return float(h00 * q[k] + h10 * STEP * qd[k] + h01 * q[k + 1] + h11 * STEP * qd[k + 1])

    return angle


def exudyn_run(elements: int, angle, h: float, seconds: float, repeat: int, sparse: bool, tolerance: float = 1e-8,
               **model_options):
    """Crank strain at the 1 ms instants and CPU seconds per step of Exudyn at `elements` per link, step `h`
    (Newton relative `tolerance`: Exudyn's default 1e-8; the fine meshes stall at rounding there and use 1e-7)."""
    model = ExudynFourBar(elements, angle, h, seconds, sparse, tolerance, **model_options)
    best, strain = math.inf, None
    for _ in range(repeat):
        times, values, cost = model.run()
        if cost < best:
            best, strain = cost, values
    # the samples at the 1 ms instants (the sensor writes every step)
    index = np.rint(times / STEP)
    keep = np.isclose(times, index * STEP, rtol=0.0, atol=1e-3 * h)
    return np.array([strain[keep][index[keep] == k][-1] for k in range(int(round(seconds / STEP)) + 1)]), best, model


def first_modes(elements: int = 16, n: int = 2) -> dict:
    """Lowest natural frequencies [rad/s] at q = 0, crank clamped: Exudyn about its gravity-loaded static
    state and about the unloaded one, and the ERLS model at (6, 8, 21) (`FourBar.clamped_crank_frequencies`).

    They tell a difference of mass or stiffness (all would differ) from the geometric stiffness of the
    links' axial forces, which the geometrically exact cable has and the ERLS model has with
    ``geometric_stiffness`` (its figures are then about its own loaded static state) and lacks without; and
    the slope's share of the curvature (``curvature_stiffening``), ~0.02 % of the loaded first mode. The
    ``without_geometric_stiffness`` figures are the model of earlier releases (both terms off).
    """
    import dataclasses

    def exudyn_modes(params, loaded: bool) -> list:
        model = ExudynFourBar(elements, lambda t: 0.0, STEP, STEP, True, 1e-7, params)
        model._prescribe(0.0)
        if loaded:
            model._initial()
        values = model.mbs.ComputeODE2Eigenvalues(useAbsoluteValues=True)[0]
        return [round(float(w), 5) for w in np.sort(np.sqrt(np.abs(np.asarray(values))))[:n]]

    def erls(mesh, geometric, curvature=True):
        model = FourBar(params=FourBarParams(**{**PARAMS.__dict__, "elements": mesh, "geometric_stiffness": geometric,
                                                "curvature_stiffening": curvature}))
        return [round(float(w), 5) for w in model.clamped_crank_frequencies(0.0, n)]

    return {"exudyn_gravity_loaded": exudyn_modes(PARAMS, True),
            "exudyn_unloaded": exudyn_modes(dataclasses.replace(PARAMS, gravity=0.0), False),
            "erls_6_8_21": erls((6, 8, 21), True), "erls_1_2_7": erls(PROJECT_MESH, True),
            "erls_6_8_21_without_curvature_stiffening": erls((6, 8, 21), True, False),
            "erls_1_2_7_without_curvature_stiffening": erls(PROJECT_MESH, True, False),
            "erls_6_8_21_without_geometric_stiffness": erls((6, 8, 21), False, False),
            "erls_1_2_7_without_geometric_stiffness": erls(PROJECT_MESH, False, False),
            "exudyn_elements_per_link": elements}


def without_gravity(seconds: float, meshes, fine: int) -> dict:
    """The project's crank strain error against the converged Exudyn model with g = 0 on both sides: what
    is left of the gap when the links carry no gravity axial force (and no gravity prestress)."""
    import dataclasses

    params = dataclasses.replace(PARAMS, gravity=0.0)
    out = {"newton": "relative 1e-7, absolute 1e-6 N (no load to be relative to)"}
    for mesh in meshes:
        run, _ = run_project(seconds, 1, mesh, params)
        reference, _, _ = exudyn_run(fine, crank_angle_of(run), STEP / 4, seconds, 1, True, 1e-7, params=params,
                                     absolute_tolerance=1e-6)
        out[",".join(map(str, mesh))] = _errors(run["strain_crank"], reference)
    return out


def static_crank_strain_erls(mesh, params: FourBarParams = PARAMS) -> float:
    """The ERLS model's crank gauge strain in the static equilibrium at q = 0 (gravity, servo holding)."""
    model = FourBar(params=FourBarParams(**{**params.__dict__, "elements": mesh}))
    u, _ = model.static_equilibrium(0.0)
    return float(model.strains(0.0, u)[0])


def _errors(strain, reference) -> dict:
    return {k: round(v, 5) for k, v in strain_error(strain, reference).items()}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", type=int, default=8, help="Exudyn ANCF elements per link (the target's)")
    parser.add_argument("--exudyn-meshes", type=int, nargs="+", default=[2, 4, 8], help="elements per link to time")
    parser.add_argument("--project-meshes", nargs="+", default=["1,2,7", "2,4,14", "4,8,21"])
    parser.add_argument("--seconds", type=float, default=1.0, help="simulated time from the move's start [s]")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--json", type=Path, help="write the record here (docs/data/bench_exudyn.json)")
    args = parser.parse_args(argv)
    load_start = os.getloadavg()
    steps = int(round(args.seconds / STEP))
    print(f"crank move 0 -> {LAW.q_end} rad in {LAW.t_motion} s + rest, {steps} steps of 1 ms; load average "
          f"{load_start[0]:.1f} on {os.cpu_count()} cores")
    record = {"command": "python benchmarks/bench_exudyn.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "move": {"q_end_rad": LAW.q_end, "t_motion_s": LAW.t_motion, "seconds": args.seconds, "step_s": STEP},
              "params": "FourBarParams() with eta = 0, inertia_D = 0 (geometric_stiffness and curvature_stiffening "
                        "true unless said; 'without_geometric_stiffness': both false, the model of earlier releases)",
              "error": "max |strain - reference| / max |reference - reference at rest| (RMS likewise)"}
    meshes = [tuple(int(n) for n in text.split(",")) for text in args.project_meshes]
    if PROJECT_MESH not in meshes:
        meshes.insert(0, PROJECT_MESH)
    import dataclasses

    linear_params = dataclasses.replace(PARAMS, geometric_stiffness=False, curvature_stiffening=False)
    flat_params = dataclasses.replace(PARAMS, curvature_stiffening=False)
    runs, project, linear_runs, linear, flat_runs, flat = {}, {}, {}, {}, {}, {}
    for mesh in meshes:
        runs[mesh], cost = run_project(args.seconds, args.repeat, mesh)
        key = ",".join(map(str, mesh))
        project[key] = {"us_per_step": round(cost * 1e6, 2), "x_real_time": round(STEP / cost, 1),
                        "static_crank_strain": static_crank_strain_erls(mesh)}
        print(f"project {key:8s} servo-driven crank: {cost * 1e6:8.2f} us/step ({STEP / cost:.0f}x real time)")
        linear_runs[mesh], cost = run_project(args.seconds, args.repeat, mesh, linear_params)
        linear[key] = {"us_per_step": round(cost * 1e6, 2), "x_real_time": round(STEP / cost, 1),
                       "static_crank_strain": static_crank_strain_erls(mesh, linear_params)}
        print(f"project {key:8s} without geometric stiffness: {cost * 1e6:8.2f} us/step")
        flat_runs[mesh], cost = run_project(args.seconds, args.repeat, mesh, flat_params)
        flat[key] = {"us_per_step": round(cost * 1e6, 2), "x_real_time": round(STEP / cost, 1),
                     "static_crank_strain": static_crank_strain_erls(mesh, flat_params)}
        print(f"project {key:8s} without curvature stiffening: {cost * 1e6:8.2f} us/step")
    record["project"] = project
    record["project_without_curvature_stiffening"] = flat
    record["project_without_geometric_stiffness"] = linear
    try:
        import exudyn
    except ImportError:
        print("exudyn is not installed: only the project's side ran (pip install exudyn==1.13.6 to compare)")
        record["exudyn"] = None
        _write(args, record, load_start)
        return
    fine, factor = 4 * args.elements, 4
    # the reference of each project run: Exudyn converged under that run's own crank motion
    references = {}
    for mesh in meshes:
        angle = crank_angle_of(runs[mesh])
        references[mesh], _, _ = exudyn_run(fine, angle, STEP / factor, args.seconds, 1, True, 1e-7)
        key = ",".join(map(str, mesh))
        project[key].update(_errors(runs[mesh]["strain_crank"], references[mesh]))
        print(f"project {key:8s} crank strain error {project[key]['max_error_of_peak'] * 100:6.2f} % of peak "
              f"(RMS {project[key]['rms_error_of_rms'] * 100:.2f} %)")
        own, _, _ = exudyn_run(fine, crank_angle_of(linear_runs[mesh]), STEP / factor, args.seconds, 1, True, 1e-7)
        linear[key].update(_errors(linear_runs[mesh]["strain_crank"], own))
        print(f"project {key:8s} without geometric stiffness: {linear[key]['max_error_of_peak'] * 100:6.2f} % "
              f"of peak (RMS {linear[key]['rms_error_of_rms'] * 100:.2f} %)")
        own, _, _ = exudyn_run(fine, crank_angle_of(flat_runs[mesh]), STEP / factor, args.seconds, 1, True, 1e-7)
        flat[key].update(_errors(flat_runs[mesh]["strain_crank"], own))
        print(f"project {key:8s} without curvature stiffening: {flat[key]['max_error_of_peak'] * 100:6.2f} % "
              f"of peak (RMS {flat[key]['rms_error_of_rms'] * 100:.2f} %)")
    # the other reading: the project against its own finest mesh (its own model converged in space)
    finest = meshes[-1]
    for mesh in meshes[:-1]:
        key = ",".join(map(str, mesh))
        project[key]["vs_own_finest_mesh"] = _errors(runs[mesh]["strain_crank"], runs[finest]["strain_crank"])
        print(f"project {key:8s} against the project's {finest}: "
              f"{project[key]['vs_own_finest_mesh']['max_error_of_peak'] * 100:.2f} % of peak")
    ref_strain = references[PROJECT_MESH]
    angle = crank_angle_of(runs[PROJECT_MESH])
    half_strain, _, _ = exudyn_run(fine // 2, angle, STEP / 2, args.seconds, 1, True, 1e-7)
    ref_static = float(ref_strain[0])
    fine_static = static_crank_strain_erls((6, 8, 21))
    record["reference"] = {
        "what": "Exudyn ANCFCable2D converged, under each project run's own crank motion",
        "elements_per_link": fine, "step_s": STEP / factor, "newton_relative_tolerance": 1e-7,
        "peak_crank_strain": float(np.max(np.abs(ref_strain))),
        "peak_crank_strain_change": float(np.max(np.abs(ref_strain - ref_strain[0]))),
        "resolution_vs_half": _errors(half_strain, ref_strain)["max_error_of_peak"],
        "static_crank_strain": ref_static, "erls_6_8_21_static_crank_strain": fine_static,
        "model_form_static_difference": round(abs(fine_static - ref_static) / abs(ref_static), 5)}
    modes = record["reference"]["first_modes_rad_s"] = first_modes()
    print(f"first two modes at q = 0 [rad/s]: Exudyn gravity-loaded {modes['exudyn_gravity_loaded']}, unloaded "
          f"{modes['exudyn_unloaded']}; ERLS (6,8,21) {modes['erls_6_8_21']} (without geometric stiffness "
          f"{modes['erls_6_8_21_without_geometric_stiffness']}), (1,2,7) {modes['erls_1_2_7']}")
    record["reference"]["loaded_first_mode_difference"] = round(
        modes["erls_6_8_21"][0] / modes["exudyn_gravity_loaded"][0] - 1.0, 7)
    record["reference"]["loaded_first_mode_difference_without_curvature_stiffening"] = round(
        modes["erls_6_8_21_without_curvature_stiffening"][0] / modes["exudyn_gravity_loaded"][0] - 1.0, 7)
    free = record["reference"]["without_gravity"] = without_gravity(args.seconds, (PROJECT_MESH, meshes[-1]), fine)
    print("without gravity on both sides, project crank strain error: " + ", ".join(
        f"{key} {value['max_error_of_peak'] * 100:.2f} %" for key, value in free.items() if key != "newton"))
    r = record["reference"]
    print(f"reference: Exudyn {fine}/link at {STEP / factor * 1e3:g} ms (against {fine // 2}/link at "
          f"{STEP / 2 * 1e3:g} ms: {r['resolution_vs_half'] * 100:.3f} % of peak); peak crank strain "
          f"{r['peak_crank_strain'] * 1e6:.1f} microstrain, change from rest {r['peak_crank_strain_change'] * 1e6:.1f}; "
          f"static {ref_static * 1e6:.2f} vs ERLS (6,8,21) {fine_static * 1e6:.2f} microstrain")
    exudyn_record = {}
    for n in sorted(set(args.exudyn_meshes) | {args.elements}):
        costs = {}
        for sparse in (False, True):
            strain, costs["sparse" if sparse else "dense"], _ = exudyn_run(n, angle, STEP, args.seconds,
                                                                           args.repeat, sparse)
        fast = min(costs, key=costs.get)
        exudyn_record[str(n)] = ex = {
            "elements_per_link": n, "newton_relative_tolerance": 1e-8, "solver": fast,
            "us_per_step": round(costs[fast] * 1e6, 1), "us_per_step_dense": round(costs["dense"] * 1e6, 1),
            "us_per_step_sparse": round(costs["sparse"] * 1e6, 1), "x_real_time": round(STEP / costs[fast], 2),
            **_errors(strain, ref_strain)}
        print(f"exudyn {n:2d}/link ({fast:6s}): {costs[fast] * 1e6:8.1f} us/step (dense {costs['dense'] * 1e6:.1f}, "
              f"sparse {costs['sparse'] * 1e6:.1f}), crank strain error {ex['max_error_of_peak'] * 100:6.2f} % of "
              f"peak (RMS {ex['rms_error_of_rms'] * 100:.2f} %)")
    record["exudyn"] = {"version": exudyn.__version__, "element": "ANCFCable2D", "step_s": STEP,
                        "meshes": exudyn_record}
    # The step floor: at 1 ms both codes carry an O(h^2) integration error of ~0.26 % of the peak (the
    # gravity-free project runs above show it), which no mesh removes. The same readings at half the step,
    # both codes, tell a discretization in space from the step's share.
    floor_project = {}
    for mesh in meshes:
        key = ",".join(map(str, mesh))
        run, cost = run_project(args.seconds, args.repeat, mesh, h=STEP / 2)
        own, _, _ = exudyn_run(fine, crank_angle_of(run), STEP / factor, args.seconds, 1, True, 1e-7)
        floor_project[key] = {"us_per_step": round(cost * 1e6, 2), **_errors(run["strain_crank"], own)}
        print(f"project {key:8s} at 0.5 ms: {cost * 1e6:8.2f} us per 1 ms, crank strain error "
              f"{floor_project[key]['max_error_of_peak'] * 100:6.2f} % of peak")
    solver = exudyn_record[str(args.elements)]["solver"] == "sparse"
    strain, cost, _ = exudyn_run(args.elements, angle, STEP / 2, args.seconds, args.repeat, solver)
    floor_exudyn = {"elements_per_link": args.elements, "us_per_step": round(cost * 2e6, 1), **_errors(strain, ref_strain)}
    print(f"exudyn {args.elements:2d}/link at 0.5 ms: {cost * 2e6:8.1f} us per 1 ms, crank strain error "
          f"{floor_exudyn['max_error_of_peak'] * 100:6.2f} % of peak")
    record["half_step"] = {"what": "both codes at 0.5 ms (the project's internal step, Exudyn's step), same move, "
                                   "against the same converged reference; us_per_step per 1 ms of simulated time",
                           "step_s": STEP / 2, "project": floor_project, "exudyn": floor_exudyn}
    ours, theirs = project[",".join(map(str, PROJECT_MESH))], exudyn_record[str(args.elements)]
    speedup = theirs["us_per_step"] / ours["us_per_step"]
    no_worse = ours["max_error_of_peak"] <= theirs["max_error_of_peak"]
    record["target"] = {"what": f"project (1,2,7) against Exudyn {args.elements} elements per link: >= 10x faster at "
                                "no worse crank-strain accuracy", "speedup": round(speedup, 1), "target": 10,
                        "speed": "PASS" if speedup >= 10 else "FAIL",
                        "accuracy": "PASS" if no_worse else "FAIL",
                        "verdict": "PASS" if speedup >= 10 and no_worse else "FAIL"}
    # the fair reading when the accuracies differ: each side's cheapest run at the other's accuracy
    matched = [m for m, v in exudyn_record.items() if v["max_error_of_peak"] <= ours["max_error_of_peak"]]
    if matched:
        cheapest = min(matched, key=lambda m: exudyn_record[m]["us_per_step"])
        record["target"]["at_equal_accuracy"] = {
            "exudyn_elements_per_link": int(cheapest),
            "speedup": round(exudyn_record[cheapest]["us_per_step"] / ours["us_per_step"], 1)}
    # the coarsest project mesh at Exudyn's accuracy, and the speed ratio there
    met = [m for m in meshes if project[",".join(map(str, m))]["max_error_of_peak"] <= theirs["max_error_of_peak"]]
    if met:
        key = ",".join(map(str, met[0]))
        record["target"]["accuracy_met_at_mesh"] = {
            "mesh": key, "speedup": round(theirs["us_per_step"] / project[key]["us_per_step"], 1)}
    else:
        record["target"]["accuracy_met_at_mesh"] = None
    # the same question at half the step, where the step's own error is a quarter: the coarsest project mesh
    # at Exudyn's accuracy there and the speed ratio (both at 0.5 ms)
    half = record["half_step"]
    met = [m for m in meshes if half["project"][",".join(map(str, m))]["max_error_of_peak"]
           <= half["exudyn"]["max_error_of_peak"]]
    record["target"]["half_step_accuracy_met_at_mesh"] = None if not met else {
        "mesh": ",".join(map(str, met[0])),
        "speedup": round(half["exudyn"]["us_per_step"] / half["project"][",".join(map(str, met[0]))]["us_per_step"], 1)}
    t = record["target"]
    print(f"target: (1,2,7) {speedup:.1f}x faster than Exudyn {args.elements}/link (>= 10: {t['speed']}), error "
          f"{ours['max_error_of_peak'] * 100:.2f} % vs {theirs['max_error_of_peak'] * 100:.2f} % ({t['accuracy']}): "
          f"{t['verdict']}")
    if "at_equal_accuracy" in t:
        e = t["at_equal_accuracy"]
        print(f"at equal accuracy: Exudyn needs {e['exudyn_elements_per_link']}/link for the (1,2,7) error: "
              f"(1,2,7) is {e['speedup']:.1f}x faster")
    if t["accuracy_met_at_mesh"]:
        print(f"Exudyn {args.elements}/link's accuracy met from mesh {t['accuracy_met_at_mesh']['mesh']}, "
              f"{t['accuracy_met_at_mesh']['speedup']:.1f}x faster there")
    else:
        print(f"no project mesh reaches Exudyn {args.elements}/link's accuracy")
    if t["half_step_accuracy_met_at_mesh"]:
        print(f"at 0.5 ms: Exudyn {args.elements}/link's accuracy met from mesh "
              f"{t['half_step_accuracy_met_at_mesh']['mesh']}, {t['half_step_accuracy_met_at_mesh']['speedup']:.1f}x "
              "faster there")
    else:
        print(f"at 0.5 ms: no project mesh reaches Exudyn {args.elements}/link's accuracy")
    _write(args, record, load_start)


def _write(args, record: dict, load_start) -> None:
    load_end = os.getloadavg()
    record["machine"] = {"cores": os.cpu_count(), "load_average_start": [round(x, 2) for x in load_start],
                         "load_average_end": [round(x, 2) for x in load_end]}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(record, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
