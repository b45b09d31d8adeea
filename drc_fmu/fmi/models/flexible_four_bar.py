"""FMI 2.0 co-simulation FMU of the flexible four-bar plant (thin adapter over `drc_fmu.plant.model`)."""

import math

from ...mechanics.fourbar import AssemblyError, FourBarParams
from ...params import declared, from_scalars
from ...plant.model import INPUT_SIGNALS, OUTPUT_SIGNALS, Plant, PlantOptions
from ...plant.servo import ServoGains
from ..glue import WARNING, FmuModel, Var
from ..variables import parameter_vars

ADDED_PARAMETERS = ("curvature_stiffening",)
"""Parameters declared after the first release, in the order they were added. The FMU numbers them after
every released variable, whatever their place in their dataclass (declared where they belong, beside their
kin): a tool that wired the FMU by valueReference (an SSP, a libcosim configuration, a C host) keeps
working (tests/data/fmu_value_references.json)."""


def _parameters():
    declared_order = parameter_vars(FourBarParams, ServoGains, PlantOptions)
    added = {var.name: var for var in declared_order if var.name in ADDED_PARAMETERS}
    return (*(var for var in declared_order if var.name not in added),
            *(added[name] for name in ADDED_PARAMETERS if name in added))


# the link lengths, named in the message of a linkage that does not assemble
_GEOMETRY = tuple(p.name for p in declared(FourBarParams) if p.unit == "m")

MAX_INTERNAL_STEPS = 1_000_000
"""Internal steps one fmi2DoStep may span: a step of 1e300 s (or one of 1 ms with an integration_step
of 1e-300 s, which the declared range admits) would run for ages; this one is refused at once."""


class FlexibleFourBar(FmuModel):
    """Flexible four-bar linkage driven at the crank by a P-PI servo (paper Table 1, Fig. 3).

    All three moving links are flexible (ERLS finite-element model; the mesh is a parameter);
    a position P loop (sampled every integration_step) with velocity feed-forward
    commands the drive's speed PI and current loop, which drive the crank root. Strain gauges on
    crank, follower and coupler. model = "nonlinear" (default) integrates the nonlinear ERLS
    equations by generalized-alpha with Newton iterations; model = "linear" uses the model
    linearized at q_e, discretized exactly. The plant starts at rest in static equilibrium at q0
    with the servo holding the gravity torque, so q_ref = q0 keeps it still (q_ref is an input
    like any other: its value, start 0 rad, is what the servo follows). Any doStep length
    works: it is split into ceil(h / integration_step) equal internal steps, inputs held (at most
    a million per doStep).
    encoder_lines = 0 (default) is an ideal encoder; the paper's has 20000 lines (80000 counts/rev).
    """

    description = __doc__.strip().splitlines()[0]   # modelDescription: the documentation page's first line

    # Every variable comes from its declaration (docs/design.md §4): the plant block's signals
    # (drc_fmu.plant.model.INPUT_SIGNALS / OUTPUT_SIGNALS) and the parameters of FourBarParams,
    # ServoGains and PlantOptions (those added since the first release last: `ADDED_PARAMETERS`).
    VARIABLES = (
        *(Var.from_param(p, "input") for p in INPUT_SIGNALS),
        *(Var.from_param(p, "output") for p in OUTPUT_SIGNALS),
        *_parameters(),
    )

    # The paper's maneuver with its settling, at the paper's 1 kHz communication step. FMPy reads
    # stepSize as its output interval and doubles it while a run would exceed 1000 rows, so
    # `fmpy simulate` over these 2.5 s writes a row every 4 ms unless --output-interval 0.001 is given.
    DEFAULT_EXPERIMENT = (0.0, 2.5, 1e-3)

    def setup(self):
        v = self.v
        if v["q_ref"] != v["q0"]:
            self.log(f"q_ref = {v['q_ref']:g} rad differs from q0 = {v['q0']:g} rad: the servo starts moving "
                     "the crank towards q_ref at once (set q_ref = q0 to start at rest)", WARNING)
        params = from_scalars(FourBarParams, v)
        gains = from_scalars(ServoGains, v)
        options = from_scalars(PlantOptions, v)
        try:
            self.plant = Plant.from_options(options, params, gains)
        except AssemblyError as exc:
            lengths = ", ".join(f"{name} = {v[name]:g} m" for name in _GEOMETRY)
            return [f"the linkage does not assemble ({lengths}; q0 = {v['q0']:g} rad, "
                    f"q_e = {v['q_e']:g} rad): {exc}"]
        self.write_outputs(self.plant.output())
        # bound once: the per-step path is one Python call into the plant
        self._step_vector = getattr(self.plant, "step_vector", None)
        self._h_max = MAX_INTERNAL_STEPS * self.plant.h
        return []

    def step(self, t, h):
        if h > self._h_max:
            raise ValueError(f"communicationStepSize = {h:.17g} s rejected: it spans "
                             f"{math.ceil(h / self.plant.h):.3g} internal steps of integration_step = "
                             f"{self.plant.h:.17g} s; at most {MAX_INTERNAL_STEPS} per fmi2DoStep (split the "
                             f"step, or raise integration_step)")
        q_ref, disturbance = self.inputs.tolist()   # the core's values, in place
        if self._step_vector is not None:
            return self._step_vector(t, h, q_ref, disturbance)
        values = self.plant.step(t, h, {"q_ref": q_ref, "torque_disturbance": disturbance})
        return [values[name] for name in self._outputs]

    def internal_state(self):
        return self.plant.get_state()

    def restore_internal_state(self, state):
        self.plant.set_state(state)
